"""The build report ``OUT/report.html``: pictures first, then tables and plots.

Per goal scene, the paper's four-column figure (original render, edited image, estimated
pose drawn over the edit, validated goal) and the goal cloud on the anchor; per grasp
scene, the original render, the edited hand, the hand mask and the validated ShadowHand
grasp from the scene's camera and from a close view. Then the run manifest as a table,
success per task, error histograms and stage timings. Pictures are thumbnails written
next to the report (``OUT/report_files/``) so the page opens quickly and works offline;
``scene_markdown`` gives the same figure with the pictures inline, for the Prefect UI.
"""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np
import pandas as pd

from ..atomic import atomic_save_png, atomic_write_text
from .run_manifest import cell_list, read_run_manifest

# A scene's figure, by task: (caption, file in the scene folder), in the order of its columns.
GOAL_FIGURE = (
    ("original", "s0.png"),
    ("edited", "edited.png"),
    ("estimate", "estimate.png"),
    ("validated", "validated.png"),
    ("cloud on anchor", "cloud_on_anchor.png"),
)
GRASP_FIGURE = (
    ("original", "s0.png"),
    ("edited (human hand)", "edited.png"),
    ("hand mask", "hand_mask.png"),
    ("validated robot hand", "grasp.png"),
    ("robot hand, close", "grasp_close.png"),
)
REPORT_NAME = "report.html"
FILES_DIR = "report_files"
THUMB_WIDTH = 280

_CSS = """
body{font-family:system-ui,sans-serif;margin:24px;color:#222;max-width:1600px}
h1{margin-bottom:4px} .sub{color:#666;margin-top:0}
table{border-collapse:collapse;font-size:13px;margin:8px 0 24px}
td,th{border:1px solid #ddd;padding:4px 8px;text-align:left;vertical-align:top}
th{background:#f3f3f3} .ok{color:#17803d;font-weight:600} .bad{color:#b42318;font-weight:600}
.pending{color:#8a6d00} .scene{border:1px solid #ddd;border-radius:8px;padding:12px;margin:16px 0}
.fig{display:flex;gap:8px;flex-wrap:wrap} .fig figure{margin:0} .fig img{width:%dpx;border-radius:4px}
figcaption{font-size:12px;color:#555;text-align:center} .missing{width:%dpx;height:120px;background:#f6f6f6;
display:flex;align-items:center;justify-content:center;color:#999;font-size:12px;border-radius:4px}
.plots img{max-width:520px;margin-right:12px}
""" % (THUMB_WIDTH, THUMB_WIDTH)


def figure_columns(task: str) -> tuple[tuple[str, str], ...]:
    """The ``(caption, file)`` columns of a scene's figure for its task (``goal`` | ``grasp``)."""
    return GRASP_FIGURE if task == "grasp" else GOAL_FIGURE


def scene_markdown(scene_id: str, task: str, folder: str | Path, status: str = "", failed_stage: str = "",
                   reason: str = "", width: int = 240) -> str:
    """A scene's figure as Markdown with the pictures inline (JPEG data URIs ``width`` px wide), for
    a viewer that cannot read the scene folder (the Prefect UI's artifacts)."""
    import base64

    import cv2

    folder = Path(folder)
    lines = [f"## {scene_id}: {status or 'pending'}"]
    if failed_stage:
        lines.append(f"failed at **{failed_stage}**: {reason}")
    heads, cells = [], []
    for label, name in figure_columns(task):
        small = _resized_bgr(folder / name, width)
        if small is None:
            continue
        ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 85])
        if ok:
            heads.append(label)
            cells.append(f"![{label}](data:image/jpeg;base64,{base64.b64encode(buf.tobytes()).decode()})")
    if cells:
        lines += ["", "| " + " | ".join(heads) + " |", "|" + " --- |" * len(heads), "| " + " | ".join(cells) + " |"]
    else:
        lines += ["", "no pictures yet"]
    lines += ["", f"scene folder: `{folder}`"]
    return "\n".join(lines)


def _resized_bgr(src: Path, width: int) -> np.ndarray | None:
    """The picture at ``src`` (BGR) resized to ``width`` px wide, or ``None`` when it is not readable."""
    import cv2

    img = cv2.imread(str(src), cv2.IMREAD_COLOR) if src.is_file() else None
    if img is None:
        return None
    h, w = img.shape[:2]
    return cv2.resize(img, (width, max(1, round(h * width / w))), interpolation=cv2.INTER_AREA)


def _thumb(src: Path, dst: Path) -> bool:
    import cv2

    small = _resized_bgr(src, THUMB_WIDTH)
    if small is None:
        return False
    atomic_save_png(dst, cv2.cvtColor(small, cv2.COLOR_BGR2RGB))
    return True


def _status_html(status: str) -> str:
    cls = {"succeeded": "ok", "failed": "bad"}.get(status, "pending")
    return f'<span class="{cls}">{html.escape(status)}</span>'


def _plots(df: pd.DataFrame, files: Path) -> list[str]:
    """PNG plots (matplotlib, headless): success per task, error histograms, stage timings."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = []
    if len(df):
        group = df["id"].str.rsplit("-", n=1).str[0]
        counts = pd.crosstab(group, df["status"]).reindex(columns=["succeeded", "failed", "pending"], fill_value=0)
        fig, ax = plt.subplots(figsize=(6, 3.2))
        counts.plot.bar(stacked=True, ax=ax, color=["#2e9e5b", "#d64545", "#d9b13b"], width=0.7)
        ax.set_ylabel("scenes")
        ax.set_xlabel("")
        ax.set_title("Outcome per task")
        fig.tight_layout()
        fig.savefig(files / "plot_status.png", dpi=110)
        plt.close(fig)
        out.append("plot_status.png")
    errs = [(c, lab) for c, lab in (
        ("evaluate_rotation_error_deg", "rotation error [deg]"),
        ("evaluate_translation_error_mm", "translation error [mm]"),
        ("evaluate_mask_iou", "mask IoU"),
    ) if c in df.columns and df[c].notna().any()]
    if errs:
        fig, axes = plt.subplots(1, len(errs), figsize=(3.4 * len(errs), 3.0))
        for ax, (c, lab) in zip(np.atleast_1d(axes), errs, strict=True):
            ax.hist(pd.to_numeric(df[c], errors="coerce").dropna(), bins=20, color="#4a78c2")
            ax.set_xlabel(lab)
        fig.suptitle("Perception against the depicted goal")
        fig.tight_layout()
        fig.savefig(files / "plot_errors.png", dpi=110)
        plt.close(fig)
        out.append("plot_errors.png")
    tcols = [c for c in df.columns if c.endswith("_seconds")]
    if tcols and len(df):
        t = df.set_index("id")[tcols].apply(pd.to_numeric, errors="coerce").fillna(0.0)
        t.columns = [c.removesuffix("_seconds") for c in tcols]
        fig, ax = plt.subplots(figsize=(max(6, 0.28 * len(t)), 3.4))
        t.plot.bar(stacked=True, ax=ax, width=0.8)
        ax.set_ylabel("seconds")
        ax.set_xlabel("")
        ax.set_title("Stage timings")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(files / "plot_timings.png", dpi=110)
        plt.close(fig)
        out.append("plot_timings.png")
    return out


def write_report(out: str | Path) -> Path:
    """Writes ``OUT/report.html`` (and its thumbnails and plots) from ``OUT/manifest.parquet``."""
    out = Path(out)
    df = read_run_manifest(out).sort_values("id")
    files = out / FILES_DIR
    files.mkdir(parents=True, exist_ok=True)
    n = len(df)
    counts = {s: int((df["status"] == s).sum()) for s in ("succeeded", "failed", "pending")}
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>IM-ENGINE report</title>"
             f"<style>{_CSS}</style></head><body>",
             "<h1>IM-ENGINE build report</h1>",
             f"<p class='sub'>{html.escape(str(out.resolve()))} — {n} scenes: "
             + ", ".join(f"{v} {k}" for k, v in counts.items()) + "</p>"]

    plots = _plots(df, files)
    if plots:
        parts.append("<h2>Summary</h2><div class='plots'>" + "".join(
            f"<img src='{FILES_DIR}/{p}' alt='{p}'>" for p in plots) + "</div>")

    show = [c for c in df.columns if c not in ("spec", "artifacts", "scene_dir", "scene_hash", "code_version")]
    parts.append("<h2>Scenes</h2><table><tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in show) + "</tr>")
    for rec in df[show].to_dict("records"):
        cells = []
        for c in show:
            v = rec[c]
            if c == "status":
                cells.append(f"<td>{_status_html(str(v))}</td>")
            elif c == "id":
                cells.append(f"<td><a href='#scene-{html.escape(str(v))}'>{html.escape(str(v))}</a></td>")
            elif isinstance(v, float):
                cells.append(f"<td>{'' if np.isnan(v) else f'{v:.3g}'}</td>")
            else:
                text = "" if v is None or (isinstance(v, float) and np.isnan(v)) else str(v)
                cells.append(f"<td>{html.escape(text)}</td>")
        parts.append("<tr>" + "".join(cells) + "</tr>")
    parts.append("</table>")

    for rec in df.to_dict("records"):
        sid = str(rec["id"])
        folder = Path(str(rec.get("scene_dir") or out / "scenes" / sid))
        if not folder.is_absolute():
            folder = out / folder
        parts.append(f"<div class='scene' id='scene-{html.escape(sid)}'><h3>{html.escape(sid)} "
                     f"{_status_html(str(rec['status']))}</h3>")
        if rec.get("failed_stage"):
            parts.append(f"<p>failed at <b>{html.escape(str(rec['failed_stage']))}</b>: "
                         f"{html.escape(str(rec.get('reason', '')))}</p>")
        rejected = [e for e in cell_list(rec.get("edits")) if e.get("reason") != "accepted" and e.get("stage")
                    and (folder / "attempts" / str(e.get("attempt"))).is_dir()]
        if rejected:
            figs = []
            for e in rejected:
                src = folder / "attempts" / str(e["attempt"]) / "edited.png"
                dst = files / f"{sid}__attempt{e['attempt']}__edited.png"
                cap = f"edit {int(e['attempt']) + 1} rejected at {e['stage']}"
                img = (f"<img src='{FILES_DIR}/{dst.name}' alt='{html.escape(cap)}'>"
                       if src.exists() and _thumb(src, dst) else "<div class='missing'>no picture</div>")
                figs.append(f"<figure title='{html.escape(str(e['reason']))}'>{img}<figcaption>{html.escape(cap)}: "
                            f"{html.escape(str(e['reason'])[:120])}</figcaption></figure>")
            parts.append("<div class='fig'>" + "".join(figs) + "</div>")
        figs = []
        for label, name in figure_columns(str(rec.get("task", "goal"))):
            src = folder / name
            dst = files / f"{sid}__{src.name}"
            if src.exists() and _thumb(src, dst):
                figs.append(f"<figure><a href='{html.escape(str(src.resolve()))}'><img src='{FILES_DIR}/{dst.name}' "
                            f"alt='{label}'></a><figcaption>{label}</figcaption></figure>")
            else:
                figs.append(f"<figure><div class='missing'>no {label} image</div>"
                            f"<figcaption>{label}</figcaption></figure>")
        parts.append("<div class='fig'>" + "".join(figs) + "</div></div>")
    parts.append("</body></html>")
    return atomic_write_text(out / REPORT_NAME, "\n".join(parts))
