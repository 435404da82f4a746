"""Loading what earlier stages left in a scene folder (IO only)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from imengine_core.dataset.scene_files import load_image, load_rendered_scene
from imengine_core.manifest.scene_manifest import Scene
from imengine_core.sim.layout import scene_layout
from imengine_core.sim.render import RenderedScene
from imengine_core.sim.scene import SceneLayout

EDITED = "edited.png"
POSE = "pose.json"


def layout_of(scene: dict) -> SceneLayout:
    """The scene's layout (deterministic in the manifest entry)."""
    return scene_layout(Scene.model_validate(scene))


def s0_of(scene_dir: str | Path) -> RenderedScene:
    return load_rendered_scene(scene_dir)


def edited_of(scene_dir: str | Path) -> np.ndarray:
    """The edited image (a simulated editor's sidecar is sealed in ``OUT/evaluation/<id>/``, not here)."""
    return load_image(Path(scene_dir) / EDITED)


def pose_hypotheses_of(scene_dir: str | Path) -> list[np.ndarray]:
    d = json.loads((Path(scene_dir) / POSE).read_text())
    return [np.asarray(h["T_wo"], float) for h in d["hypotheses"]]


def save_edit(scene_dir: str | Path, edited, prompt: str) -> dict[str, str]:
    """Writes an ``EditedImage``'s ``edited.png`` and ``edit.json`` (its sidecar is the editor's to seal)."""
    from imengine_core.atomic import atomic_write_json
    from imengine_core.dataset.scene_files import save_image

    folder = Path(scene_dir)
    save_image(folder, EDITED, edited.image)
    arts = {"edited": EDITED}
    atomic_write_json(folder / "edit.json", {"prompt": prompt, "provenance": edited.provenance})
    arts["provenance"] = "edit.json"
    return arts
