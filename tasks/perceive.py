"""Perceive stage: the target's world pose from the edited goal image."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from imengine_core.atomic import atomic_save_npy, atomic_write_json
from imengine_core.backends import make_depth_estimator
from imengine_core.dataset.scene_files import save_image
from imengine_core.perception.depth import DepthConfig
from imengine_core.perception.goal import perceive_goal
from imengine_core.sim.preview import cloud_on_anchor, pose_overlay

from .common import StageResult, Timer, evaluation_dir, stage_task
from .scene_state import POSE, edited_of, layout_of, s0_of


@stage_task("perceive")
def perceive(scene: dict, scene_dir: str, upstream: dict, depth_config: dict | None = None) -> StageResult:
    """Segments, estimates and aligns depth, estimates the pose; writes masks, depth, cloud, ``pose.json``.

    A changed anchor fails the stage with reason ``anchor_changed``.
    """
    folder = Path(scene_dir)
    with Timer() as t:
        layout = layout_of(scene)
        target = next(o.asset for o in layout.objects if o.name == "target")
        s0 = s0_of(folder)
        image = edited_of(folder)
        # The simulated depth reads the editor's sealed sidecar itself; perception gets none.
        depth = make_depth_estimator(DepthConfig.model_validate(depth_config or {}), record_dir=evaluation_dir(folder))
        p = perceive_goal(image, None, s0, target, depth, seed=int(scene["seed"]))
        save_image(folder, "mask_target.png", p.mask.astype(np.uint8) * 255)
        atomic_save_npy(folder / "depth_aligned.npy", p.depth_aligned)
        atomic_save_npy(folder / "goal_cloud.npy", p.cloud_w.astype(np.float32))
        atomic_write_json(folder / POSE, {
            "T_wo": p.T_wo, "provider": p.pose.provider,
            "hypotheses": [h.to_dict() for h in p.pose.hypotheses],
            "alignment": p.alignment.to_dict(), "timings": p.timings,
        })
        save_image(folder, "estimate.png", pose_overlay(image, layout, "target", p.T_wo, s0.camera))
        save_image(folder, "cloud_on_anchor.png", cloud_on_anchor(layout, p.cloud_w))
    metrics = {"alignment_inlier_ratio": p.alignment.inlier_ratio,
               "alignment_residual_mm": p.alignment.residual_rms * 1000.0,
               "hypotheses": float(len(p.pose.hypotheses))}
    arts = {"mask": "mask_target.png", "depth_aligned": "depth_aligned.npy", "cloud": "goal_cloud.npy",
            "pose": POSE, "estimate": "estimate.png", "cloud_view": "cloud_on_anchor.png"}
    return StageResult("perceive", artifacts=arts, metrics=metrics, seconds=t.seconds)
