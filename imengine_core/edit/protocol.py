"""The editor contract: a rendered scene and a prompt in, an edited image out.

``Editor.edit(rendered, prompt, rng) -> EditedImage``. The edited image always has
the render's resolution, so masks and depth on the unchanged anchor compare pixel
for pixel with ``s0``; a backend whose model returns another size resizes it back
and says so in ``provenance`` (or raises ``EditError`` when configured to reject).

Types only: the backends (``edit/gemini.py``, ``imengine_core/simulated``) implement
it, and ``imengine_core/backends.py`` builds them from an ``EditorConfig``.

``sidecar`` is opaque, backend-private data. Only the *simulated* backends read it
(the simulated monocular depth model needs the edited scene's true depth, which no
real editor could give). Perception code that is not a simulated backend must
never look inside it, and what an editor depicted (goal pose, scale, masks) is not
in it: that goes to the sealed evaluation record (``sealed/record.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import cv2
import numpy as np

from ..errors import ImEngineError


class EditError(ImEngineError, RuntimeError):
    """The editor produced no usable image (blocked, no image part, missing key, bad size)."""


@dataclass(frozen=True)
class EditedImage:
    """An edited observation.

    Attributes:
        image: ``(H, W, 3) uint8`` RGB at the render's resolution.
        provenance: JSON-serialisable facts about how the image was made (backend,
            model id, prompt, attempts, whether it was resized and from what size).
        sidecar: backend-private data; only the matching simulated backends read it.
            The simulated editors store ``{"depth": (H, W) float32 [m]}``, the edited
            scene's z-depth aligned with ``image`` (0 where there is no geometry), and write
            the same sealed to their record folder (``sealed/sidecar.py``).
    """

    image: np.ndarray
    provenance: dict = field(default_factory=dict)
    sidecar: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Editor(Protocol):
    """An image editor backend."""

    def edit(self, rendered, prompt: str, rng: np.random.Generator) -> EditedImage:
        """Edits ``rendered.rgb`` as ``prompt`` asks.

        Args:
            rendered: the ``RenderedScene`` of ``s0`` (rgb, depth, seg, camera, object_ids).
            prompt: the editing instruction (see ``edit/prompts.py``).
            rng: the only source of randomness of the edit.
        """
        ...


def fit_to_resolution(image: np.ndarray, width: int, height: int, policy: str = "resize") -> tuple[np.ndarray, dict]:
    """Brings an editor's output to the render's resolution.

    Args:
        image: ``(h, w, 3)`` or ``(h, w, 4)`` uint8 RGB(A) from the editor.
        width: render width [px].
        height: render height [px].
        policy: ``"resize"`` (area/cubic resampling to ``width x height``) or ``"reject"``.

    Returns:
        The ``(height, width, 3) uint8`` image and a provenance dict
        ``{"resized": bool, "returned_size": [w, h]}``.

    Raises:
        EditError: the image is not an RGB image, or its size differs and ``policy`` is ``"reject"``.
    """
    img = np.asarray(image)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] not in (3, 4) or img.dtype != np.uint8:
        raise EditError(f"editor returned an image of shape {img.shape} and dtype {img.dtype}; "
                        "expected (H, W, 3) uint8")
    img = img[..., :3]
    h, w = img.shape[:2]
    info = {"resized": False, "returned_size": [int(w), int(h)]}
    if (w, h) == (width, height):
        return np.ascontiguousarray(img), info
    if policy == "reject":
        raise EditError(f"editor returned {w}x{h}, the render is {width}x{height} (on_size_mismatch=reject)")
    if policy != "resize":
        raise EditError(f"unknown size-mismatch policy '{policy}'; expected 'resize' or 'reject'")
    interp = cv2.INTER_AREA if w * h > width * height else cv2.INTER_CUBIC
    out = cv2.resize(img, (width, height), interpolation=interp)
    info["resized"] = True
    return out, info

