"""Loading what earlier stages left in a scene folder (IO only)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from imengine_core.dataset.scene_files import load_image, load_rendered_scene
from imengine_core.dataset.scene_manifest import Scene
from imengine_core.sim.layout import scene_layout
from imengine_core.sim.render import RenderedScene
from imengine_core.sim.scene import SceneLayout

EDITED = "edited.png"
SIDECAR = "edit_sidecar.npz"
POSE = "pose.json"


def layout_of(scene: dict) -> SceneLayout:
    """The scene's layout (deterministic in the manifest entry)."""
    return scene_layout(Scene.model_validate(scene))


def s0_of(scene_dir: str | Path) -> RenderedScene:
    return load_rendered_scene(scene_dir)


def edited_of(scene_dir: str | Path) -> tuple[np.ndarray, dict]:
    """The edited image and the editor's backend-private sidecar (``{}`` when there is none)."""
    folder = Path(scene_dir)
    image = load_image(folder / EDITED)
    sidecar = {}
    if (folder / SIDECAR).exists():
        with np.load(folder / SIDECAR) as z:
            sidecar = {k: z[k] for k in z.files}
    return image, sidecar


def pose_hypotheses_of(scene_dir: str | Path) -> list[np.ndarray]:
    d = json.loads((Path(scene_dir) / POSE).read_text())
    return [np.asarray(h["T_wo"], float) for h in d["hypotheses"]]
