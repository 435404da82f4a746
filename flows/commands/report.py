"""``imengine report OUT``: the HTML report of a build."""

from __future__ import annotations

from pathlib import Path

import typer

from .common import die, user_errors


def register(app: typer.Typer) -> None:
    @app.command("report")
    def report(out: Path = typer.Argument(..., help="Output folder of a build (holds manifest.parquet).")):
        """Writes OUT/report.html: per scene original / edited / estimate / validated, tables and plots."""
        from imengine_core.dataset.report import write_report
        from imengine_core.dataset.run_manifest import manifest_path

        if not manifest_path(out).exists():
            die(f"{out}: no manifest.parquet here; run `imengine build --out {out}` first")
        with user_errors():
            path = write_report(out)
        typer.echo(f"report: {path}")
        typer.echo(f"open it with:  xdg-open {path}   (or copy {out} to a machine with a browser)")
