"""Hand–object interaction metrics (the paper's Table 3 layout).

* ``PDM_max`` [cm]: maximum penetration depth, the deepest hand vertex inside the object;
* ``PV`` [cm³]: penetration volume, the volume of hand ∩ object, counted on a voxel grid
  (the hand as the union of its capsules, the object as ``φ_o < 0``);
* ``DD`` [cm]: disjoint distance, the mean distance to the object surface of the hand
  vertices outside the object;
* ``CR`` [%]: contact ratio, the share of hand vertices within ``contact_threshold`` of the surface.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..assets.hand import capsule_signed_distance
from ..perception.hand_refine import ObjectSDF


@dataclass(frozen=True)
class HOIMetrics:
    """Table 3 metrics of one hand against one object (units as the paper reports them)."""

    pdm_max_cm: float
    pv_cm3: float
    dd_cm: float
    cr_percent: float

    def to_dict(self) -> dict:
        return asdict(self)


def penetration_volume(sdf: ObjectSDF, capsules: tuple[np.ndarray, np.ndarray, np.ndarray],
                       voxel: float = 0.001) -> float:
    """Volume [m³] of the capsules' union inside the object, on a ``voxel`` [m] grid over the capsules' bounds."""
    a, b, r = capsules
    lo = np.minimum(a, b).min(axis=0) - r.max()
    hi = np.maximum(a, b).max(axis=0) + r.max()
    axes = [np.arange(lo[i] + voxel / 2, hi[i], voxel) for i in range(3)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    # Cheap first cut with the plane bound (exact inside), then the hand test on the few candidates.
    g = g[sdf.inside_depth(g) < 0]
    if len(g) == 0:
        return 0.0
    inside = np.zeros(len(g), dtype=bool)
    for s in range(0, len(g), 20000):
        inside[s:s + 20000] = capsule_signed_distance(g[s:s + 20000], a, b, r) < 0
    return float(inside.sum()) * voxel**3


def hoi_metrics(
    vertices_w: np.ndarray,
    capsules_w: tuple[np.ndarray, np.ndarray, np.ndarray],
    sdf: ObjectSDF,
    contact_threshold: float = 0.005,
    voxel: float = 0.001,
) -> HOIMetrics:
    """Table 3 metrics of a hand (vertices and capsules in the world) against the object ``sdf``."""
    phi = sdf.query(np.asarray(vertices_w, dtype=float))
    pdm = float(max(0.0, -phi.min()))
    pv = penetration_volume(sdf, capsules_w, voxel)
    out = phi[phi > 0]
    dd = float(out.mean()) if len(out) else 0.0
    cr = float(np.mean(np.abs(phi) <= contact_threshold))
    return HOIMetrics(pdm * 100.0, pv * 1e6, dd * 100.0, cr * 100.0)
