"""Render stage: the scene's start state from the default view, into ``s0.png``,
``depth0.npy``, ``seg0.png`` and ``camera.json``."""

from __future__ import annotations

from pathlib import Path

from imengine_core.dataset.scene_files import save_rendered_scene
from imengine_core.manifest.scene_manifest import Scene
from imengine_core.sim.layout import scene_layout
from imengine_core.sim.render import render_scene
from imengine_core.sim.scene import compile_scene
from imengine_core.sim.view import objects_aabb, select_view

from .common import StageResult, Timer, stage_task


@stage_task("render")
def render(scene: dict, scene_dir: str, upstream: dict) -> StageResult:
    """Lays out, compiles and renders the scene; writes the four view files.

    Args:
        scene: the scene's manifest entry (validated).
        scene_dir: the scene folder ``OUT/scenes/<id>``.
        upstream: results of earlier stages (none for this one).
    """
    with Timer() as t:
        layout = scene_layout(Scene.model_validate(scene))
        rendered = render_scene(compile_scene(layout), select_view(objects_aabb(layout)))
        paths = save_rendered_scene(rendered, scene_dir)
    return StageResult(
        stage="render",
        artifacts={k: Path(p).name for k, p in paths.items()},
        seconds=t.seconds,
    )
