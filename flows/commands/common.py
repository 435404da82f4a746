"""Helpers shared by the command modules: clear one-line errors and exit codes."""

from __future__ import annotations

import contextlib
import sys

import typer

from imengine_core.errors import ImEngineError


@contextlib.contextmanager
def user_errors():
    """Turns library errors (bad manifest, bad asset, bad config) into one line on stderr and exit 2."""
    try:
        yield
    except ImEngineError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None
    except FileNotFoundError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None


def die(message: str, code: int = 2) -> None:
    print(f"error: {message}", file=sys.stderr)
    raise typer.Exit(code)
