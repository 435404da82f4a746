"""The ``imengine`` command line.

Each module in ``flows/commands/`` defines ``register(app)`` and adds its
commands (``render``, ``goal …``, ``build``…); this file only collects them.
"""

from __future__ import annotations

import importlib
import pkgutil

import typer

import imengine_core  # noqa: F401  (sets MUJOCO_GL before anything imports mujoco)

app = typer.Typer(
    name="imengine",
    help="Generate robot-learning data by editing images of simulated scenes.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)


def _register_commands() -> None:
    from . import commands

    for mod in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{commands.__name__}.{mod.name}")
        if hasattr(module, "register"):
            module.register(app)


_register_commands()

if __name__ == "__main__":
    app()
