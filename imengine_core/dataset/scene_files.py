"""A rendered scene on disk: colour PNG, depth ``.npy``, segmentation PNG and camera JSON.

Default names are the first render's: ``s0.png``, ``depth0.npy`` (float32 [m], 0 =
no geometry), ``seg0.png`` (uint16 ids) and ``camera.json`` (``K``, ``T_cw``,
``width``, ``height``, ``object_ids``). Later stages pick other names with
``SceneFileNames.tagged("edited")`` (``edited.png``, ``depth_edited.npy``…) or write
a single image with ``save_image``. Every write is atomic.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..atomic import atomic_save_npy, atomic_save_png, atomic_write_json
from ..errors import ImEngineError
from ..geometry.camera import Camera
from ..sim.render import RenderedScene


@dataclass(frozen=True)
class SceneFileNames:
    """File names of one rendered view inside a scene folder."""

    rgb: str = "s0.png"
    depth: str = "depth0.npy"
    seg: str = "seg0.png"
    camera: str = "camera.json"

    @classmethod
    def tagged(cls, tag: str) -> "SceneFileNames":
        """Names for view ``tag``: ``<tag>.png``, ``depth_<tag>.npy``, ``seg_<tag>.png``, ``camera_<tag>.json``."""
        if not tag or any(c in tag for c in "/\\. "):
            raise ValueError(f"tag must be a plain name, got {tag!r}")
        return cls(rgb=f"{tag}.png", depth=f"depth_{tag}.npy", seg=f"seg_{tag}.png", camera=f"camera_{tag}.json")


def save_rendered_scene(
    rendered: RenderedScene, folder: str | Path, names: SceneFileNames = SceneFileNames()
) -> dict[str, Path]:
    """Writes the four files of ``rendered`` into ``folder``; returns their paths by kind."""
    folder = Path(folder)
    seg = np.asarray(rendered.seg)
    if seg.size and (seg.min() < 0 or seg.max() > np.iinfo(np.uint16).max):
        raise ImEngineError(f"seg ids must fit uint16, got range [{seg.min()}, {seg.max()}]")
    depth = np.asarray(rendered.depth, dtype=np.float32)
    cam = {**rendered.camera.to_dict(), "object_ids": {k: int(v) for k, v in rendered.object_ids.items()}}
    return {
        "rgb": atomic_save_png(folder / names.rgb, np.asarray(rendered.rgb, dtype=np.uint8)),
        "depth": atomic_save_npy(folder / names.depth, depth),
        "seg": atomic_save_png(folder / names.seg, seg.astype(np.uint16)),
        "camera": atomic_write_json(folder / names.camera, cam),
    }


def save_image(folder: str | Path, name: str, image: np.ndarray) -> Path:
    """Writes one ``(H, W, 3) uint8`` RGB (or ``(H, W)`` uint8/uint16) image as PNG ``folder/name``."""
    return atomic_save_png(Path(folder) / name, image)


def load_image(path: str | Path) -> np.ndarray:
    """Reads a PNG written by ``save_image``: RGB ``(H, W, 3) uint8`` or single-channel as stored."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(f"cannot read image {path}")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB) if img.ndim == 3 else img


def _load_camera_file(folder: Path, names: SceneFileNames) -> tuple[Camera, dict[str, int]]:
    cam_path = folder / names.camera
    if not cam_path.exists():
        raise FileNotFoundError(f"no camera file {cam_path}")
    d = json.loads(cam_path.read_text())
    try:
        return Camera.from_dict(d), {k: int(v) for k, v in d.get("object_ids", {}).items()}
    except (KeyError, TypeError, ValueError) as e:
        raise ImEngineError(f"{cam_path}: bad camera file: {e}") from None


def load_camera(folder: str | Path, names: SceneFileNames = SceneFileNames()) -> Camera:
    """The camera of a view written by ``save_rendered_scene`` (without reading its images)."""
    return _load_camera_file(Path(folder), names)[0]


def load_rendered_scene(folder: str | Path, names: SceneFileNames = SceneFileNames()) -> RenderedScene:
    """Reads a view written by ``save_rendered_scene``."""
    folder = Path(folder)
    camera, object_ids = _load_camera_file(folder, names)
    rgb = load_image(folder / names.rgb)
    depth = np.load(folder / names.depth)
    seg = load_image(folder / names.seg).astype(np.int32)
    for field, arr in (("rgb", rgb), ("depth", depth), ("seg", seg)):
        if arr.shape[:2] != (camera.height, camera.width):
            raise ImEngineError(
                f"{folder}: {field} has size {arr.shape[1]}x{arr.shape[0]}, camera says {camera.width}x{camera.height}"
            )
    return RenderedScene(rgb=rgb, depth=depth.astype(np.float32), seg=seg, camera=camera, object_ids=object_ids)
