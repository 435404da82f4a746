"""A two-stage pipeline for orchestration tests: fast, deterministic, and able to fail on demand.

``toy_render`` writes ``s0.txt`` and a picture ``s0.png`` from the scene seed; ``toy_edit``
writes ``edited.txt`` and ``edited.png`` from them. A scene fails in ``toy_edit`` while the file
``<scene_dir>/../../poison-<id>`` exists (the "cause" a test removes); ``toy_render`` raises a transient
``ConnectionError`` once while ``flaky-<id>`` exists; and each stage sleeps ``TOY_SLEEP`` seconds
when that environment variable is set (so a test can kill a build mid-run).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from imengine_core.atomic import atomic_write_text
from imengine_core.dataset.scene_files import save_image
from imengine_core.errors import ImEngineError
from tasks.common import Stage, StageResult, register_pipeline, stage_task


def _picture(seed: int, edited: bool) -> np.ndarray:
    """A 160x120 picture: a colour ramp from the seed, with a white square when edited."""
    img = np.zeros((120, 160, 3), np.uint8)
    img[..., 0] = np.linspace(0, 255, 160, dtype=np.uint8)[None]
    img[..., 1] = (40 * seed) % 256
    img[..., 2] = np.linspace(255, 0, 120, dtype=np.uint8)[:, None]
    if edited:
        img[40:80, 60:100] = 255
    return img


def _nap() -> None:
    time.sleep(float(os.environ.get("TOY_SLEEP", "0")))


@stage_task("toy_render")
def toy_render(scene: dict, scene_dir: str, upstream: dict) -> StageResult:
    _nap()
    flaky = Path(scene_dir).parents[1] / f"flaky-{scene['id']}"
    if flaky.exists():
        flaky.unlink()
        raise ConnectionError("connection reset (the first attempt fails)")
    atomic_write_text(Path(scene_dir) / "s0.txt", f"{scene['id']} seed={scene['seed']}\n")
    save_image(scene_dir, "s0.png", _picture(int(scene["seed"]), edited=False))
    return StageResult("toy_render", {"rgb": "s0.txt", "s0": "s0.png"}, {"seed": float(scene["seed"])}, 0.001)


@stage_task("toy_edit", remote=True, retries=1)
def toy_edit(scene: dict, scene_dir: str, upstream: dict, editor: str) -> StageResult:
    _nap()
    root = Path(scene_dir).parents[1]
    if (root / f"poison-{scene['id']}").exists():
        raise ImEngineError(f"the editor refused scene {scene['id']}")
    src = Path(scene_dir) / upstream["toy_render"].artifacts["rgb"]
    atomic_write_text(Path(scene_dir) / "edited.txt", src.read_text() + f"edited by {editor}\n")
    save_image(scene_dir, "edited.png", _picture(int(scene["seed"]), edited=True))
    return StageResult("toy_edit", {"edited": "edited.txt", "edited_image": "edited.png"}, {"score": 0.5}, 0.002)


STAGES = [Stage("toy_render", toy_render), Stage("toy_edit", toy_edit, config_keys=("editor",))]
PIPELINE = __name__
register_pipeline(PIPELINE, goal=STAGES, grasp=STAGES)


# A pipeline with re-editing: ``toy_reedit`` is the re-edit stage (it writes ``edited.txt`` with
# its attempt), ``toy_judge`` rejects the edit (``EditRejected``) while the attempt is below the
# number in ``<out>/accept-at-<id>`` (no file: the first edit stands).
@stage_task("toy_reedit")
def toy_reedit(scene: dict, scene_dir: str, upstream: dict, attempt: int = 0) -> StageResult:
    atomic_write_text(Path(scene_dir) / "edited.txt", f"attempt {attempt}\n")
    return StageResult("toy_reedit", {"edited": "edited.txt"}, {"attempt": float(attempt)}, 0.001)


@stage_task("toy_judge")
def toy_judge(scene: dict, scene_dir: str, upstream: dict) -> StageResult:
    from imengine_core.errors import EditRejected

    attempt = int((Path(scene_dir) / "edited.txt").read_text().split()[1])
    gate = Path(scene_dir).parents[1] / f"accept-at-{scene['id']}"
    if attempt < (int(gate.read_text()) if gate.exists() else 0):
        atomic_write_text(Path(scene_dir) / "judged.txt", f"rejected {attempt}\n")
        raise EditRejected(f"attempt {attempt} does not hold")
    atomic_write_text(Path(scene_dir) / "judged.txt", f"accepted {attempt}\n")
    return StageResult("toy_judge", {"judged": "judged.txt"}, {"accepted_attempt": float(attempt)}, 0.001)


REEDIT_STAGES = [Stage("toy_render", toy_render), Stage("toy_reedit", toy_reedit, reedit=True),
                 Stage("toy_judge", toy_judge)]
REEDIT_PIPELINE = __name__ + ".reedit"
register_pipeline(REEDIT_PIPELINE, goal=REEDIT_STAGES, grasp=STAGES)
