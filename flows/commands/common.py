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


def command_group(app: typer.Typer, name: str, help: str) -> typer.Typer:
    """The sub-command group ``name`` of ``app``: the registered one, else a new one
    (several modules add to a group)."""
    for g in app.registered_groups:
        if g.name == name and g.typer_instance is not None:
            return g.typer_instance
    group = typer.Typer(help=help, no_args_is_help=True)
    app.add_typer(group, name=name)
    return group


def bench_group(app: typer.Typer) -> typer.Typer:
    """The ``bench`` group."""
    return command_group(app, "bench", "Benchmarks: commands that print figures.")


def check_difficulty(value: str | None) -> str | None:
    """``--difficulty``: a named difficulty of the simulated editor, or ``None``."""
    from imengine_core.edit.config import DIFFICULTIES

    if value is not None and value not in DIFFICULTIES:
        die(f"--difficulty: unknown '{value}'; choose {' or '.join(DIFFICULTIES)}")
    return value


SPLITS = ("train", "test", "all")


def select_scenes(manifest, task: str, scenes: str = "", split: str = "all") -> list:
    """The bench commands' scene selection: ``--scenes`` ids (comma-separated) if given, else the
    manifest's ``task`` scenes of ``--split``; exits with a clear error on an unknown split, a scene of
    another task or an empty selection."""
    from imengine_core.manifest.scene_manifest import load_manifest

    if split not in SPLITS:
        die(f"--split: unknown '{split}'; known: {', '.join(SPLITS)}")
    man = load_manifest(manifest)
    ids = [s.strip() for s in scenes.split(",") if s.strip()]
    if ids:
        sel = [man.scene(i) for i in ids]
        bad = [s.id for s in sel if s.task != task]
        if bad:
            die(f"--scenes: not {task} scenes: {bad}")
    else:
        sel = [s for s in man.scenes if s.task == task and (split == "all" or s.split == split)]
    if not sel:
        die(f"no {task} scenes selected from {manifest}" + (f" (split '{split}')" if split != "all" else ""))
    return sel
