"""The HTML report: pictures per scene, tables and plots from the run manifest."""

import numpy as np

from imengine_core.atomic import atomic_save_png
from imengine_core.dataset.report import write_report
from imengine_core.dataset.run_manifest import upsert_rows


def test_report_has_every_scene_its_pictures_and_plots(tmp_path):
    out = tmp_path / "OUT"
    img = np.zeros((90, 120, 3), np.uint8)
    img[20:60, 30:90] = (200, 40, 40)
    for sid in ("mug-0", "tube-1"):
        for name in ("s0.png", "edited.png", "estimate.png"):
            atomic_save_png(out / "scenes" / sid / name, img)
    upsert_rows(out, [
        {"id": "mug-0", "task": "goal", "status": "succeeded", "failed_stage": "", "reason": "",
         "scene_dir": str(out / "scenes" / "mug-0"), "render_seconds": 1.5, "perceive_seconds": 4.0,
         "evaluate_rotation_error_deg": 1.2, "evaluate_translation_error_mm": 2.5},
        {"id": "tube-1", "task": "goal", "status": "failed", "failed_stage": "validate",
         "reason": "PhysicsRejected: no candidate survived", "scene_dir": str(out / "scenes" / "tube-1"),
         "render_seconds": 1.4},
    ])
    html = write_report(out).read_text()
    for s in ("mug-0", "tube-1", "validate", "PhysicsRejected", "no validated image"):
        assert s in html
    files = {p.name for p in (out / "report_files").iterdir()}
    assert {"mug-0__s0.png", "mug-0__edited.png", "mug-0__estimate.png"} <= files
    assert {"plot_status.png", "plot_errors.png", "plot_timings.png"} <= files


def test_report_shows_each_rejected_edit_with_its_stage_and_reason(tmp_path):
    out = tmp_path / "OUT"
    img = np.full((90, 120, 3), 120, np.uint8)
    folder = out / "scenes" / "tube-0"
    for name in ("s0.png", "edited.png"):
        atomic_save_png(folder / name, img)
    atomic_save_png(folder / "attempts" / "0" / "edited.png", img)
    upsert_rows(out, [{"id": "tube-0", "task": "goal", "status": "succeeded", "failed_stage": "", "reason": "",
                       "scene_dir": str(folder), "edit_calls": 2, "edits": [
                           {"attempt": 0, "stage": "validate", "reason": "RelationRejected: tube tilted 8.7 deg"},
                           {"attempt": 1, "stage": "", "reason": "accepted"}]}])
    html = write_report(out).read_text()
    assert "edit 1 rejected at validate" in html and "tube tilted 8.7 deg" in html
    assert (out / "report_files" / "tube-0__attempt0__edited.png").exists()
    assert "edit 2 rejected" not in html
