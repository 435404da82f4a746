"""Human-hand keypoints to ShadowHand wrist pose and joints (kinematic retargeting).

Solves (paper, Appendix A "Grasp-pose estimation")

    (T_wr*, q*) = argmin_{T_wr, q} Σ_k ρ_k || T_wr · FK_k(q) − J_k ||²

over the 21 keypoints (wrist, then thumb, index, middle, ring, little; base, PIP,
DIP, tip each) with MuJoCo forward kinematics (``ShadowHand.keypoints_r``) and
``scipy.optimize.least_squares`` with the joint limits as box bounds. ``T_wr`` is
parametrised by a rotation vector and a translation. Weights ρ_k: thumb and index
keypoints 2, their tips 4, other fingertips 2, everything else 1.

The tendon-coupled distal joints are not free variables: they follow their middle
joint (``ShadowHand.couple``), as on the real hand. A small pull towards the open
hand (``reg`` [m/rad]) keeps joints the keypoints cannot see (e.g. the little
finger's metacarpal) determined; when predicted fingertip contacts are given, they
are added as extra fingertip targets with the tip weights.

The initial wrist pose is the Kabsch fit of the robot's palm points (wrist and the
five finger bases) to the human ones, or the given wrist rotation ``wrist_R_w``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from ..geometry.kabsch import kabsch
from ..geometry.se3 import make_T
from .shadow_hand import ShadowHand

TIP_IDX = np.array([4, 8, 12, 16, 20])
PALM_IDX = np.array([0, 1, 5, 9, 13, 17])


@dataclass(frozen=True)
class HandKeypoints:
    """Human-hand input to retargeting, all in the world frame.

    Attributes:
        joints_w: ``(21, 3)`` joints [m] (wrist, thumb, index, middle, ring, little).
        fingertip_contacts_w: optional ``(5, 3)`` predicted contact points [m], thumb..little.
        wrist_R_w: optional ``(3, 3)`` wrist rotation of the human hand in the world.
    """

    joints_w: np.ndarray
    fingertip_contacts_w: np.ndarray | None = None
    wrist_R_w: np.ndarray | None = None

    def __post_init__(self):
        if np.asarray(self.joints_w).shape != (21, 3):
            raise ValueError(f"HandKeypoints.joints_w must be (21, 3), got {np.asarray(self.joints_w).shape}")
        if self.fingertip_contacts_w is not None and np.asarray(self.fingertip_contacts_w).shape != (5, 3):
            raise ValueError("HandKeypoints.fingertip_contacts_w must be (5, 3), got "
                             f"{np.asarray(self.fingertip_contacts_w).shape}")
        if self.wrist_R_w is not None and np.asarray(self.wrist_R_w).shape != (3, 3):
            raise ValueError(f"HandKeypoints.wrist_R_w must be (3, 3), got {np.asarray(self.wrist_R_w).shape}")


@dataclass(frozen=True)
class RetargetResult:
    """Retargeted robot hand.

    Attributes:
        T_wr: ``(4, 4)`` wrist (palm) frame in the world.
        q: ``(nq,)`` hand joints [rad] within limits.
        keypoints_w: ``(21, 3)`` robot keypoints [m] at the solution.
        errors: ``(21,)`` per-keypoint distances to the human joints [m].
        tip_errors: ``(5,)`` fingertip distances [m], thumb..little.
        cost: final weighted least-squares cost.
    """

    T_wr: np.ndarray
    q: np.ndarray
    keypoints_w: np.ndarray
    errors: np.ndarray
    tip_errors: np.ndarray
    cost: float


def keypoint_weights() -> np.ndarray:
    """ρ_k ``(21,)``: thumb and index weighted more, fingertips more than other joints."""
    w = np.ones(21)
    w[1:9] = 2.0  # thumb and index
    w[TIP_IDX] = 2.0
    w[TIP_IDX[:2]] = 4.0
    return w


def retarget(hand: ShadowHand, kp: HandKeypoints, reg: float = 1e-3, q0: np.ndarray | None = None) -> RetargetResult:
    """Fits the robot wrist pose and joints to human keypoints.

    Args:
        hand: the loaded robot hand.
        kp: human keypoints (world frame).
        reg: weight [m/rad] of the pull towards the open hand (0 to disable).
        q0: optional initial joints ``(nq,)``; default mid-flexion.

    Returns:
        ``RetargetResult``.
    """
    J = np.asarray(kp.joints_w, dtype=float)
    free = ~hand.coupled
    q_init = hand.couple(0.3 * hand.q_upper if q0 is None else q0)

    # Initial wrist from the palm points (rigid in the robot at any q).
    P_r = hand.keypoints_r(q_init)[PALM_IDX]
    fit = kabsch(P_r, J[PALM_IDX])
    R0, t0 = fit.R, fit.t
    if kp.wrist_R_w is not None:
        R0 = np.asarray(kp.wrist_R_w, dtype=float)
        t0 = J[PALM_IDX].mean(0) - R0 @ P_r.mean(0)

    rho = np.sqrt(keypoint_weights())[:, None]
    targets = [J]
    weights = [rho]
    if kp.fingertip_contacts_w is not None:
        targets.append(np.asarray(kp.fingertip_contacts_w, dtype=float))
        weights.append(rho[TIP_IDX] * 0.5)
    tgt = np.concatenate(targets)
    wts = np.concatenate(weights)
    sel = np.concatenate([np.arange(21)] + ([TIP_IDX] if kp.fingertip_contacts_w is not None else []))

    def unpack(x):
        q = np.zeros(hand.nq)
        q[free] = x[6:]
        return Rotation.from_rotvec(x[:3]).as_matrix(), x[3:6], hand.couple(q)

    def residual(x):
        R, t, q = unpack(x)
        pw = hand.keypoints_r(q)[sel] @ R.T + t
        return np.concatenate([((pw - tgt) * wts).ravel(), reg * q[free]])

    x0 = np.concatenate([Rotation.from_matrix(R0).as_rotvec(), t0, q_init[free]])
    lo = np.concatenate([np.full(6, -np.inf), hand.q_lower[free]])
    hi = np.concatenate([np.full(6, np.inf), hand.q_upper[free]])
    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
    sol = least_squares(residual, x0, bounds=(lo, hi), x_scale="jac", max_nfev=400)
    R, t, q = unpack(sol.x)
    T_wr = make_T(R, t)
    kw = hand.keypoints_w(T_wr, q)
    err = np.linalg.norm(kw - J, axis=1)
    return RetargetResult(T_wr=T_wr, q=q, keypoints_w=kw, errors=err, tip_errors=err[TIP_IDX], cost=float(sol.cost))


def fingertip_ik(hand: ShadowHand, T_wr: np.ndarray, tips_w: np.ndarray, q0: np.ndarray,
                 movable: np.ndarray | None = None, tip_weights: np.ndarray | None = None,
                 reg: float = 2e-3) -> np.ndarray:
    """Joints that put the five fingertips on targets with the wrist held at ``T_wr``.

    ``scipy.optimize.least_squares`` over the movable, non-coupled joints (box bounds =
    joint limits) on the weighted fingertip errors, with a small pull (``reg`` [m/rad])
    towards ``q0``; the fingers are independent kinematic chains, so one solve places
    every finger.

    Args:
        hand: the robot hand.
        T_wr: ``(4, 4)`` wrist (palm) pose in the world.
        tips_w: ``(5, 3)`` fingertip targets [m], thumb..little.
        q0: ``(nq,)`` initial joints [rad]; joints not movable keep their value.
        movable: ``(nq,)`` bool, the joints the solve may change (default: all).
        tip_weights: ``(5,)`` weights of the fingertip errors (default 1).

    Returns:
        ``(nq,)`` joints [rad] within limits, tendon-coupled joints following their source.
    """
    tips_w = np.asarray(tips_w, dtype=float)
    if tips_w.shape != (5, 3):
        raise ValueError(f"tips_w must be (5, 3), got {tips_w.shape}")
    q0 = hand.couple(q0)
    free = ~hand.coupled & (np.ones(hand.nq, bool) if movable is None else np.asarray(movable, bool))
    w = np.sqrt(np.ones(5) if tip_weights is None else np.asarray(tip_weights, float))[:, None]
    tips_r = (tips_w - T_wr[:3, 3]) @ T_wr[:3, :3]

    def full(x):
        q = q0.copy()
        q[free] = x
        return hand.couple(q)

    def residual(x):
        q = full(x)
        return np.concatenate([((hand.keypoints_r(q)[TIP_IDX] - tips_r) * w).ravel(), reg * (q[free] - q0[free])])

    lo, hi = hand.q_lower[free], hand.q_upper[free]
    # Start inside the box: from a joint at its limit (a straight finger) the bounded solver
    # stalls.
    margin = 0.05 * (hi - lo)
    x0 = np.clip(q0[free], lo + margin, hi - margin)
    sol = least_squares(residual, x0, bounds=(lo, hi), x_scale=1.0, max_nfev=200)
    return full(sol.x)
