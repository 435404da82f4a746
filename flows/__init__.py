"""Prefect flows and the ``imengine`` command line."""
