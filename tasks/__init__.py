"""Prefect tasks: one module per pipeline stage (IO, caching, retries; no math)."""
