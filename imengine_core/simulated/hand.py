"""The simulated hand estimator: the benchmark's stand-in for HaMeR, built to be hard.

It reads the hand the simulated grasp editor drew (the sealed grasp record,
``sealed/grasp_record.py``) ONLY as the "network output" it then corrupts:

* articulation noise: every joint angle, and the wrist's global orientation, gets
  N(0, σ = 5°) (angles clipped to the joint limits);
* a weak-perspective camera: the hand's root keeps its pixel, but its metric
  depth is off by a scale error of ±(10–20) % plus an offset of ±(2–6) cm, the whole
  hand moving along the root's viewing ray (the 2D projection stays about right,
  the metric placement does not).

Nothing downstream may read the record; the refinement (``perception/hand_refine``) must
recover the placement from the aligned depth and the object.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..assets import hand as H
from ..geometry.camera import Camera
from ..geometry.se3 import make_T
from ..perception.hand import HandEstimate
from ..sealed.grasp_record import read_grasp_record


class SimulatedHandEstimator:
    """The benchmark's hand estimator (stand-in for HaMeR; see the module docstring).

    Args:
        record_dir: folder of the sealed grasp record (the "network output" to corrupt).
        articulation_sigma_deg: per-joint angle noise [deg].
        depth_scale_range: range of |scale error| of the root depth.
        depth_offset_range_m: range of |depth offset| [m].
    """

    name = "simulated"

    def __init__(self, record_dir: str | Path, articulation_sigma_deg: float = 5.0,
                 depth_scale_range: tuple[float, float] = (0.10, 0.20),
                 depth_offset_range_m: tuple[float, float] = (0.02, 0.06)):
        self.record_dir = Path(record_dir)
        self.sigma = np.radians(articulation_sigma_deg)
        self.depth_scale_range, self.depth_offset_range = depth_scale_range, depth_offset_range_m

    def estimate(self, image: np.ndarray, hand_mask: np.ndarray, camera: Camera,
                 rng: np.random.Generator | None = None) -> HandEstimate:
        rng = rng if rng is not None else np.random.default_rng()
        rec = read_grasp_record(self.record_dir)
        theta = H.clamp_to_limits(rec.theta + rng.normal(0.0, self.sigma, size=H.N_DOF))
        T_ch = camera.T_cw @ rec.T_wh
        R_err = Rotation.from_rotvec(rng.normal(0.0, self.sigma, size=3)).as_matrix()
        root = H.forward_kinematics(theta, T_ch).joints.mean(axis=0)
        T_ch = make_T(R_err, root - R_err @ root) @ T_ch
        sign = rng.choice([-1.0, 1.0], size=2)
        k = 1.0 + sign[0] * rng.uniform(*self.depth_scale_range)
        z_new = root[2] * k + sign[1] * rng.uniform(*self.depth_offset_range)
        T_ch[:3, 3] += root * (z_new / root[2] - 1.0)  # slide along the root's viewing ray
        model = H.HandModel(theta, T_ch)
        s = model.surface
        return HandEstimate(model.joints, s.mesh.vertices.copy(), s.labels, theta, T_ch)

