"""Collision-aware pre-grasp: wrist pose and finger joints that put the fingertips on their
targets without the hand's links inside the object, the table or each other.

The retargeted human grasp gives a wrist pose and fingertip targets, but the ShadowHand is
larger than the hand it is retargeted from: with the fingertips on their targets, a base link
often sits inside the object (the thumb's proximal phalanx under a drill's motor housing, the
palm in a wine glass's stem). Fingertip IK at a fixed wrist cannot fix that, and opening the
finger that penetrates throws its tip far from its contact. Here the wrist moves too:
``scipy.optimize.least_squares`` over ``[δp (3), δr (3), q_free]`` on

- the weighted fingertip errors to the targets (``tip_scale`` [m] per unit residual),
- per hand body, the deepest intrusion inside its clearance (``clearance`` [m] for the
  fingertips, ``link_clearance`` for the other links) to the object, the table or another
  finger: MuJoCo's contacts on a copy of the model whose hand geoms have their margin raised so
  that near pairs are listed; ``pen_scale`` [m] per unit residual, so 1 mm of intrusion costs
  as much as ``tip_scale / pen_scale`` mm of fingertip error,
- a weak pull towards the initial wrist pose and joints,
- optionally (``close_tips_w``), the weighted errors of the *closed* hand's fingertips to where
  the closing is to put them, with a second set of closing joints at the same wrist pose. A
  pre-grasp that fits round the object can still place the wrist where a finger cannot close
  onto its contact (the ShadowHand's thumb, at the end of its opposition, sweeps past a trigger
  sprayer's neck 2 cm from its target); solving both shapes at once moves the wrist to where
  each finger reaches its contact. The closed shape is kinematic only (its fingertips are meant
  to squeeze into the surface); its residuals are evaluated without a MuJoCo collision pass.

Penetration depth is piecewise smooth in the variables; the Jacobian is by finite differences
(``diff_step``) over one ``mj_forward`` per evaluation.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from ..robots.retarget import TIP_IDX

if TYPE_CHECKING:  # pregrasp.initial_mean builds the search's initial mean with this solve
    from .grasp_sim import GraspSimulator


@dataclass(frozen=True)
class PregraspIKSettings:
    """Scales [m, rad] and limits of the solve."""

    clearance: float = 0.001
    link_clearance: float = 0.005
    tip_scale: float = 0.01
    pen_scale: float = 0.0005
    reg_pos: float = 0.05
    reg_rot: float = 0.5
    reg_q: float = 2.0
    max_shift: float = 0.04
    max_turn: float = 0.5
    diff_step: float = 1e-3
    max_nfev: int = 40


@dataclass
class PregraspIKResult:
    """Solved wrist pose ``T_wr``, joints ``q`` [rad], fingertip errors [m] and deepest intrusion [m].

    With closing targets, ``q_close`` is the closed shape at ``T_wr`` and ``close_tip_errors``
    its fingertip errors [m]; otherwise both are ``None``.
    """

    T_wr: np.ndarray
    q: np.ndarray
    tip_errors: np.ndarray
    max_penetration: float
    nfev: int
    q_close: np.ndarray | None = None
    close_tip_errors: np.ndarray | None = None


def _compose(T0: np.ndarray, x6: np.ndarray) -> np.ndarray:
    T = T0.copy()
    T[:3, :3] = Rotation.from_rotvec(x6[3:6]).as_matrix() @ T0[:3, :3]
    T[:3, 3] = T0[:3, 3] + x6[:3]
    return T


def pregrasp_ik(sim: "GraspSimulator", T_wr0: np.ndarray, q0: np.ndarray, tips_w: np.ndarray,
                tip_weights: np.ndarray, settings: PregraspIKSettings = PregraspIKSettings(),
                close_tips_w: np.ndarray | None = None, close_joints: np.ndarray | None = None,
                q_close0: np.ndarray | None = None, close_tip_weights: ArrayLike | None = None) -> PregraspIKResult:
    """Wrist pose and joints with the fingertips at ``tips_w (5, 3)`` [m] and the hand clear.

    Args:
        sim: the simulator (object, table and hand); its model is not changed.
        T_wr0: ``(4, 4)`` initial wrist (palm) pose.
        q0: ``(nq,)`` initial joints [rad].
        tips_w: fingertip targets, thumb..little.
        tip_weights: ``(5,)`` weights of the fingertip errors.
        settings: scales and limits.
        close_tips_w: optional ``(5, 3)`` fingertip targets of the closed hand [m].
        close_joints: ``(nq,)`` bool, the joints the closing moves (default: all); the others
            keep their pre-grasp values in the closed shape.
        q_close0: initial closed shape ``(nq,)`` [rad] (default ``q0``).
        close_tip_weights: ``(5,)`` weights of the closed fingertips' errors (default
            ``tip_weights``).

    Returns:
        ``PregraspIKResult`` (tendon-coupled joints follow their source).
    """
    h, st = sim.hand, settings
    m = copy.copy(sim.model)  # a private copy: margins widened so that near pairs are listed
    g = sim.geom_hand & ((m.geom_contype != 0) | (m.geom_conaffinity != 0))
    m.geom_margin[g] = np.maximum(m.geom_margin[g], max(st.clearance, st.link_clearance))
    d = mujoco.MjData(m)
    free = ~h.coupled
    nf = int(free.sum())
    q0 = h.couple(q0)
    w = np.sqrt(np.asarray(tip_weights, float))[:, None]
    hand_body = np.unique(m.geom_bodyid[sim.geom_hand])
    body_slot = -np.ones(m.nbody, int)
    body_slot[hand_body] = np.arange(len(hand_body))
    tip_bodies = {int(m.geom_bodyid[g]) for g in np.flatnonzero(sim.geom_tip >= 0)}
    # Fingertips may come close (they are to touch); the other links keep a wider berth, so that
    # the search's perturbations of the pre-grasp do not start in collision.
    need = np.array([st.clearance if b in tip_bodies else st.link_clearance for b in hand_body])
    tips_w = np.asarray(tips_w, float)
    closing = close_tips_w is not None
    # Joints of the closed shape (none without closing targets).
    cfree = free & (np.ones(h.nq, bool) if close_joints is None else np.asarray(close_joints, bool)) & closing
    nc = int(cfree.sum())
    qc0 = h.couple(q0 if q_close0 is None else q_close0)

    def state(x):
        T = _compose(T_wr0, x[:6])
        q = q0.copy()
        q[free] = x[6:6 + nf]
        return T, h.couple(q)

    def closed(x, q):
        qc = q.copy()
        qc[cfree] = x[6 + nf:]
        return h.couple(qc)

    cache: dict[bytes, np.ndarray] = {}

    def residual(x):
        if not closing:
            return pre_residual(x)
        key = x[:6 + nf].tobytes()
        r_pre = cache.get(key)
        if r_pre is None:  # finite differences in the closed shape's joints reuse the collision pass
            r_pre = pre_residual(x)
            if len(cache) < 4096:
                cache[key] = r_pre
        T, q = state(x)
        qc = closed(x, q)
        tips_c = h.keypoints_w(T, qc)[TIP_IDX]
        return np.concatenate([r_pre, ((tips_c - close_w) * wc).ravel() / st.tip_scale,
                               (x[6 + nf:] - qc0[cfree]) / st.reg_q])

    def pre_residual(x):
        T, q = state(x)
        mujoco.mj_resetData(m, d)
        sim.teleport(d, h.T_w_root(T))
        d.qpos[sim.q_adr] = q
        mujoco.mj_forward(m, d)
        intr = np.zeros(len(hand_body))
        for c in d.contact[:d.ncon]:
            for g in (c.geom1, c.geom2):
                if sim.geom_hand[g]:
                    k = body_slot[m.geom_bodyid[g]]
                    intr[k] = max(intr[k], need[k] - c.dist)
        tips = d.site_xpos[sim.tip_site]
        return np.concatenate([((tips - tips_w) * w).ravel() / st.tip_scale, intr / st.pen_scale,
                               x[:3] / st.reg_pos, x[3:6] / st.reg_rot, (x[6:6 + nf] - q0[free]) / st.reg_q])

    close_w = np.asarray(close_tips_w, float) if closing else None
    wc = w if close_tip_weights is None else np.sqrt(np.asarray(close_tip_weights, float))[:, None]
    lo = np.concatenate([np.full(3, -st.max_shift), np.full(3, -st.max_turn), h.q_lower[free], h.q_lower[cfree]])
    hi = np.concatenate([np.full(3, st.max_shift), np.full(3, st.max_turn), h.q_upper[free], h.q_upper[cfree]])
    span = hi - lo
    q_start = np.concatenate([q0[free], qc0[cfree]])
    x0 = np.concatenate([np.zeros(6), np.clip(q_start, lo[6:] + 0.02 * span[6:], hi[6:] - 0.02 * span[6:])])
    sol = least_squares(residual, x0, bounds=(lo, hi), diff_step=st.diff_step, max_nfev=st.max_nfev,
                        x_scale=np.concatenate([np.full(3, 0.01), np.full(3, 0.1), np.full(nf + nc, 0.1)]))
    T, q = state(sol.x)
    r = residual(sol.x)
    tip_err = np.linalg.norm((r[:15].reshape(5, 3) / w) * st.tip_scale, axis=1)
    pen = float(max(0.0, (r[15:15 + len(hand_body)] * st.pen_scale - need).max(initial=0.0)))
    if not closing:
        return PregraspIKResult(T, q, tip_err, pen, int(sol.nfev))
    qc = closed(sol.x, q)
    close_err = np.linalg.norm(h.keypoints_w(T, qc)[TIP_IDX] - close_w, axis=1)
    return PregraspIKResult(T, q, tip_err, pen, int(sol.nfev), q_close=qc, close_tip_errors=close_err)
