"""Command modules of the ``imengine`` CLI; each exposes ``register(app: typer.Typer)``."""
