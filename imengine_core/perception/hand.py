"""Hand estimation: the ``HandEstimator`` protocol, its output, and the HaMeR adapter.

An estimator returns 21 joints and the hand surface in the camera frame. ``simulated``
(``simulated/hand.py``) stands in for HaMeR on machines without its weights, the way the
simulated depth stands in for Depth Anything; ``HamerHandEstimator`` is the adapter for
users with HaMeR installed. The refinement (``hand_refine``) recovers the metric placement
from the aligned depth and the object.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from ..assets import hand as H
from ..errors import ImEngineError
from ..geometry.camera import Camera


@dataclass(frozen=True)
class HandEstimate:
    """A hand estimate in the camera frame (OpenCV axes).

    Attributes:
        joints_c: ``(21, 3)`` joints [m].
        vertices_c: ``(V, 3)`` surface vertices [m].
        labels: ``(V,)`` per-vertex part (0 palm, 1 thumb … 5 pinky).
        theta: ``(20,)`` joint angles [rad].
        T_ch: ``(4, 4)`` hand frame in the camera frame.
    """

    joints_c: np.ndarray
    vertices_c: np.ndarray
    labels: np.ndarray
    theta: np.ndarray
    T_ch: np.ndarray

    def model(self) -> H.HandModel:
        """The estimate as a hand model in the camera frame (capsules for metrics)."""
        return H.HandModel(self.theta, self.T_ch)


@runtime_checkable
class HandEstimator(Protocol):
    """A single-image hand estimator."""

    def estimate(self, image: np.ndarray, hand_mask: np.ndarray, camera: Camera,
                 rng: np.random.Generator | None = None) -> HandEstimate: ...


class HamerHandEstimator:
    """Adapter for HaMeR (``pip install hamer`` from github.com/geopavlakos/hamer, with its MANO files).

    Args:
        checkpoint: path to a HaMeR checkpoint.
        device: torch device.
    """

    name = "hamer"

    def __init__(self, checkpoint: str | Path, device: str = "cpu"):
        try:
            from hamer.models import load_hamer
        except ImportError:
            raise ImEngineError(
                "hand estimator 'hamer' needs the hamer package and the MANO model files: install HaMeR "
                "(github.com/geopavlakos/hamer) and its data, or use the 'simulated' estimator"
            ) from None
        self.model, self.model_cfg = load_hamer(str(checkpoint))
        self.model = self.model.to(device).eval()
        self.device = device

    def estimate(self, image: np.ndarray, hand_mask: np.ndarray, camera: Camera,
                 rng: np.random.Generator | None = None) -> HandEstimate:
        raise ImEngineError(
            "HaMeR's MANO output has 778 vertices and no per-capsule skin: map it with a MANO layer "
            "(mano_layer) before grounding; the capsule-skinned grounding needs the 'simulated' estimator"
        )
