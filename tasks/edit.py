"""Edit stage: the image editor's goal (or grasp) image of the rendered scene."""

from __future__ import annotations

import numpy as np

from imengine_core.backends import make_editor
from imengine_core.edit.config import parse_editor_config
from imengine_core.edit.prompts import goal_prompt
from imengine_core.simulated.goal_editor import scene_key

from .common import StageResult, Timer, evaluation_dir, stage_task
from .scene_state import layout_of, s0_of, save_edit


def editor_settings(editor: str | None, editor_config: dict | None):
    """The editor config with the backend chosen on the command line."""
    cfg = parse_editor_config(editor_config)
    return cfg.model_copy(update={"backend": editor}) if editor else cfg


def edit_seed(scene: dict, attempt: int = 0) -> list[int]:
    """Seed of the ``attempt``-th editor call of a scene (the first keeps ``[seed, 1]``)."""
    return [int(scene["seed"]), 1] + ([int(attempt)] if attempt else [])


@stage_task("edit", remote=True)
def edit(scene: dict, scene_dir: str, upstream: dict, editor: str | None = None,
         editor_config: dict | None = None, attempt: int = 0) -> StageResult:
    """Edits ``s0.png`` with the scene's prompt; writes ``edited.png`` and ``edit.json``.

    ``attempt`` counts the editor calls of the scene: a re-edit after a rejection asks again
    with the same prompt and a new seed. The simulated editor's ground truth and sidecar go
    to ``OUT/evaluation/<id>/`` only.
    """
    with Timer() as t:
        cfg = editor_settings(editor, editor_config)
        s0 = s0_of(scene_dir)
        prompt = goal_prompt(scene["description"])
        ed = make_editor(cfg, layout=layout_of(scene), relation=scene.get("relation"),
                         record_dir=evaluation_dir(scene_dir), fault_key=scene_key(scene["id"]))
        out = ed.edit(s0, prompt, np.random.default_rng(edit_seed(scene, attempt)))
        arts = save_edit(scene_dir, out, prompt)
    return StageResult("edit", artifacts=arts, metrics={"attempt": float(attempt)}, seconds=t.seconds)
