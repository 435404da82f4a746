"""The search's start: the retargeted grasp made collision-free, and the initial mean from it.

The retarget reproduces a closed human grasp with a larger robot hand, so it usually
intersects the object; ``collision_free_pregrasp`` opens it until it does not, and
``initial_mean`` places and closes each finger onto its predicted contact.
"""

from __future__ import annotations

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from ..robots.retarget import fingertip_ik
from ..robots.shadow_hand import ShadowHand
from .grasp_sim import GraspSimulator
from .grasp_types import PALM, THUMB, GraspSearchConfig, GraspTarget
from .pregrasp_ik import pregrasp_ik


def pregrasp_penetration(sim: GraspSimulator, T_wr: np.ndarray, q: np.ndarray) -> float:
    """Deepest hand penetration [m] (object or table) with the hand teleported to ``(T_wr, q)``."""
    m, d = sim.model, sim._data()
    mujoco.mj_resetData(m, d)
    sim.teleport(d, sim.hand.T_w_root(T_wr))
    d.qpos[sim.q_adr] = sim.hand.couple(q)
    mujoco.mj_forward(m, d)
    return sim._penetration(d)


def _penetrating_fingers(sim: GraspSimulator, d: mujoco.MjData, tol: float,
                         thumb_in_fingers: bool = True, fingers_in_table: bool = False) -> tuple[set[int], bool]:
    """Fingers (0 thumb .. 4 little, 5 palm) deeper than ``tol`` [m] in the object (or, for the
    thumb, in another finger; with ``fingers_in_table``, a finger in the table too), and whether
    any (other) hand geom is deeper than ``tol`` in the table."""
    out, table = set(), False
    for c in d.contact[:d.ncon]:
        h1, h2 = sim.geom_hand[c.geom1], sim.geom_hand[c.geom2]
        if h1 and h2 and -c.dist > tol:
            # The thumb inside another finger (a human thumb meeting the fingers round a thin
            # handle): it would close onto that finger, not the object; open it too.
            f1, f2 = sim.geom_finger[c.geom1], sim.geom_finger[c.geom2]
            if thumb_in_fingers and THUMB in (f1, f2) and f1 != f2:
                out.add(THUMB)
            continue
        if h1 != h2 and -c.dist > tol:
            other = c.geom2 if h1 else c.geom1
            f = int(sim.geom_finger[c.geom1 if h1 else c.geom2])
            if sim.geom_object[other] or (fingers_in_table and f != PALM):
                out.add(f)
            else:
                table = True
    return out, table


def _thumb_curl_joints(hand: ShadowHand) -> np.ndarray:
    """``(nq,)`` bool: the thumb's two outer flexion joints (``THJ1``, ``THJ0``)."""
    return np.array([n.endswith(("THJ1", "THJ0")) for n in hand.finger_joints])


# Point of the palm frame the hand pivots about when its forearm is tilted off the table [m]:
# in front of the palm centre, where the fingers close.
PALM_PIVOT_R = np.array([0.0, -0.02, 0.08])


def tilt_up(T_wr: np.ndarray, angle: float) -> np.ndarray:
    """``T_wr`` rotated by ``angle`` [rad] about ``PALM_PIVOT_R`` so that the wrist (forearm) rises."""
    pivot = T_wr[:3, :3] @ PALM_PIVOT_R + T_wr[:3, 3]
    fwd = T_wr[:3, 2]  # wrist -> fingers
    axis = np.cross(fwd, [0.0, 0.0, 1.0])
    if np.linalg.norm(axis) < 1e-6:  # fingers vertical: nothing to tilt
        return T_wr
    R = Rotation.from_rotvec(-angle * axis / np.linalg.norm(axis)).as_matrix()
    out = T_wr.copy()
    out[:3, :3] = R @ T_wr[:3, :3]
    out[:3, 3] = R @ (T_wr[:3, 3] - pivot) + pivot
    if out[2, 3] < T_wr[2, 3]:  # the other way round raises the wrist
        R = R.T
        out[:3, :3] = R @ T_wr[:3, :3]
        out[:3, 3] = R @ (T_wr[:3, 3] - pivot) + pivot
    return out


def collision_free_pregrasp(sim: GraspSimulator, T_wr: np.ndarray, q: np.ndarray, tol: float,
                            step_q: float = 0.1, step_back: float = 0.003, max_steps: int = 40,
                            step_tilt: float = np.radians(2.0), max_tilt: float = np.radians(30.0),
                            thumb_in_fingers: bool = True, fingers_in_table: bool = False
                            ) -> tuple[np.ndarray, np.ndarray]:
    """The retargeted grasp opened finger by finger until it no longer penetrates.

    The retarget reproduces a closed human grasp with a larger robot hand, so it
    usually intersects the object. Greedily, while any hand geom is deeper than
    ``tol`` in the object or the table: each penetrating finger opens by ``step_q``
    [rad] against its joints' closing directions, a penetrating palm (or a finger
    that cannot open further) moves the wrist back by ``step_back`` [m] along the palm
    normal (the palm frame's +y; the fingers close towards -y), and a hand geom in the
    table (the forearm, under a low grasp) tilts the hand by ``step_tilt`` [rad] about a
    point in front of the palm so the forearm rises (the fingers stay where they grasp), up
    to ``max_tilt``, then raises the wrist by ``step_back``. Fingers that do not
    penetrate keep their retargeted angles, so they still close onto their contacts.

    Returns:
        ``(T_wr_pre, q_pre)``: the first collision-free pre-grasp, or the last one tried.
    """
    h = sim.hand
    d = sim._data()
    T = np.array(T_wr, dtype=float)
    q = h.couple(q)
    THUMB_CURL = _thumb_curl_joints(h)
    tilted = 0.0
    for _ in range(max_steps):
        pregrasp_penetration(sim, T, q)
        bad, table = _penetrating_fingers(sim, d, tol, thumb_in_fingers, fingers_in_table)
        if not bad and not table:
            break
        if table:
            T = tilt_up(T, step_tilt) if tilted < max_tilt else T
            if tilted >= max_tilt:
                T[2, 3] += step_back
            tilted += step_tilt
        back = PALM in bad
        for f in bad - {PALM}:
            js = (h.finger_of_joint == f) & (h.closing_dir != 0) & ~h.coupled
            q_new = h.couple(np.where(js, q - step_q * h.closing_dir, q))
            if f == THUMB and not thumb_in_fingers:
                # The thumb opens its curl first, keeping its opposition; its base only then.
                q_curl = h.couple(np.where(js & THUMB_CURL, q - step_q * h.closing_dir, q))
                q_new = q_new if np.allclose(q_curl, q) else q_curl
            if np.allclose(q_new, q):
                back = True
            q = q_new
        if back:
            T[:3, 3] += step_back * T[:3, 1]
    return T, q


def inward_thickness(sim: GraspSimulator, points_w: np.ndarray, normals_w: np.ndarray) -> np.ndarray:
    """``(N,)`` thickness [m] of the object behind each surface point, along its inward normal.

    A ray from just inside the surface along ``-normal`` to where it leaves the object's visual
    mesh (``inf`` where it never does, an open mesh).
    """
    mesh = sim._visual_mesh()
    R, t = sim.T_wo0[:3, :3], sim.T_wo0[:3, 3]
    p_o = (np.asarray(points_w, float) - t) @ R
    d_o = -np.asarray(normals_w, float) @ R
    out = np.full(len(p_o), np.inf)
    locs, rays, _ = mesh.ray.intersects_location(p_o + 1e-4 * d_o, d_o, multiple_hits=False)
    for k, loc in zip(rays, locs, strict=True):
        out[k] = np.linalg.norm(loc - p_o[k])
    return out


def initial_mean(sim: GraspSimulator, target: GraspTarget, cfg: GraspSearchConfig) -> np.ndarray:
    """Search mean from the retarget.

    With predicted contacts and their normals (``GraspTarget.contact_normals_w``), each
    finger is placed and closed onto its own contact point: the wrist pose and pre-grasp joints
    put the fingertips ``pre_gap`` [m] outside their contacts along the surface normals while
    keeping every hand link out of the object, the table and the other fingers
    (``pregrasp_ik``: the wrist moves away from the retarget where the larger robot hand does
    not fit; with ``reach_aware``, the same solve also closes the fingers onto their squeeze
    targets below, so the wrist sits where every finger, the thumb above all, can reach its
    contact by closing), then whatever still penetrates is opened (``collision_free_pregrasp``;
    a penetrating thumb opens its two curl joints before its base, so it keeps its opposition,
    a thumb touching another finger is left as it is; a finger in the table opens rather than
    tilting the hand) and opened by ``pre_open`` [rad]
    for clearance; the closing joints put the fingertips ``squeeze_depth`` [m] inside
    the surface (the squeeze that holds the object once the pads meet it) with the
    sideways joints (abduction, thumb rotation) held, so closing moves each fingertip to
    its own contact rather than towards the palm.

    Without contacts: the retargeted grasp made collision-free, closing every closing
    joint back to its retargeted angle and ``dq0`` [rad] beyond it.
    """
    ret, h = target.retarget, sim.hand
    if target.contacts_w is not None and target.contact_normals_w is not None:
        c = np.asarray(target.contacts_w, float)
        n = np.asarray(target.contact_normals_w, float)
        w = np.asarray(cfg.tip_weights, float)
        depth = np.minimum(cfg.squeeze_depth, np.maximum(0.5 * inward_thickness(sim, c, n), cfg.squeeze_min))
        close_w = c - depth[:, None] * n
        closing = h.closing_dir != 0
        if cfg.reach_aware:
            pre = pregrasp_ik(sim, ret.T_wr, ret.q, c + cfg.pre_gap * n, w, close_tips_w=close_w,
                              close_joints=closing, q_close0=ret.q, close_tip_weights=cfg.close_tip_weights)
        else:
            pre = pregrasp_ik(sim, ret.T_wr, ret.q, c + cfg.pre_gap * n, w)
        T_pre, q_pre = collision_free_pregrasp(sim, pre.T_wr, pre.q, cfg.penetration_tol,
                                               thumb_in_fingers=False, fingers_in_table=True)
        # Clearance: open the flexion joints by ``pre_open`` more (the thumb's outer two only), so
        # that the search's perturbations of the mean do not start in collision; the guarded
        # closing closes them again until the tips touch.
        js = (h.closing_dir != 0) & ~h.coupled & ((h.finger_of_joint != THUMB) | _thumb_curl_joints(h))
        q_wide = h.couple(np.where(js, q_pre - cfg.pre_open * h.closing_dir, q_pre))
        if pregrasp_penetration(sim, T_pre, q_wide) <= cfg.penetration_tol:
            q_pre = q_wide
        q_start = np.where(closing, ret.q if pre.q_close is None else pre.q_close, q_pre)
        q_close = fingertip_ik(h, T_pre, close_w, q_start, movable=closing, tip_weights=w)
        dq = np.where(closing, q_close - q_pre, 0.0)
        dq[h.coupled] = 0.0
        return sim.vector(T_pre, q_pre, dq)
    T_pre, q_pre = collision_free_pregrasp(sim, ret.T_wr, ret.q, cfg.penetration_tol)
    dq = np.where(h.closing_dir != 0, h.closing_dir * cfg.dq0 + (ret.q - q_pre), 0.0)
    dq[h.coupled] = 0.0
    return sim.vector(T_pre, q_pre, dq)
