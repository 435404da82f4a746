"""How the mounted ShadowHand reaches a validated pre-grasp without touching the object first.

The grasp search validates a pre-grasp as a *state*: the hand is put at ``T_wr`` with joints
``q_pre`` clear of the object, then closes. A robot has to get there. The collision-aware
pre-grasp (``physics.pregrasp_ik``) leaves the fingertips about 1 mm from the surface with the
fingers already wrapped around it, so a fixed approach (straight in along the palm normal with
every finger opened by 0.3 rad, then the fingers to ``q_pre``) sweeps the thumb's distal phalanx
through the object on trigger sprayers and drills, knocking it before the close.

Here the approach is chosen by kinematic sweeps of the floating hand against the object and
the table (MuJoCo's collision detection on a copy of the model whose hand geoms have a wide
margin, so every pair closer than ``detect`` is listed with its distance): for each candidate
back-off direction (the palm normal first, then tilted about the palm's axes, then straight
down from above) and finger opening (chosen per finger from ``DEFAULT_OPENINGS``),

1. the translation from the stand-off to the pre-grasp with the fingers at the opened shape
   must keep ``approach_clearance`` from the object and the table (the arm tracks its path to a
   few millimetres), or what the opened shape keeps at the pre-grasp, whichever is smaller;
2. the fingers' sweep from the opened shape to ``q_pre`` at the pre-grasp must come no closer
   than ``sweep_clearance`` or the pre-grasp's own clearance, whichever is smaller;
3. the hand at the stand-off keeps ``free_clearance`` (else a farther stand-off is taken).

The first direction in preference order that passes all three is returned first; the others
follow, the passing ones before the failing ones (by their worst shortfall), so a planner can
fall back when the arm cannot follow a direction. Known limit: a thumb hooked round a drill's
pistol grip, with the palm within millimetres of it, has no straight way in (its pre-grasp
can only be reached on a curved path); the planner then returns the smallest shortfall. The paper
hands this to cuRobo's collision-aware motion generation (CUDA only); this is the deliberate CPU
substitute for the last 12 cm.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from ..assets.asset import Asset
from ..geometry.se3 import quat_wxyz_from_R
from ..robots.shadow_hand import ShadowHand
from ..sim.scene import SceneLayout, SceneObject, Table, build_spec

_PREFIX = "approach/"
_OBJECT = "object"

# Per-finger opening moves, in preference order: curled open against each joint's closing
# direction by 0.3 rad (the former fixed pre-shape); pushed away from the object up the
# gradient of the finger's distance until it keeps 8 mm (a thumb hooked round a handle opens
# *into* the object when curled open: its rotation and abduction joints have to swing it out);
# curled open by 0.6 rad; moved a fraction of the way to the flat hand (q = 0); unchanged. A
# finger takes the first that keeps its clearance.
DEFAULT_OPENINGS = (("open", 0.3), ("away", 0.008), ("open", 0.6), ("flat", 0.4), ("away", 0.02), ("flat", 0.8),
                    ("none", 0.0))
GROUPS = ("thumb", "index", "middle", "ring", "little", "palm")


@dataclass(frozen=True)
class ApproachSettings:
    """Knobs of the approach search (lengths [m], angles [deg]).

    Attributes:
        standoffs: stand-off distances from the pre-grasp along the back-off direction, tried in
            order: the first where the whole hand keeps ``free_clearance`` is taken (the arm's
            free motion to it rotates the hand, and its fingers reach 0.1 m past the palm).
        free_clearance: least distance of the hand at the stand-off.
        step: spacing of the checked poses along the approach.
        sweep_steps: checked finger shapes between the opened shape and ``q_pre``.
        detect: distances beyond this are not resolved (the margin of the private model).
        approach_clearance: least distance to object and table while translating.
        sweep_clearance: least distance while the fingers go to ``q_pre`` (or the pre-grasp's own).
        tilts_deg: tilts of the back-off direction from the palm normal tried about the palm's
            x and z axes (both signs).
        from_above: also try coming straight down (back-off = world up).
        openings: per-finger opening moves ``(kind, amount)`` in preference order (``open``: [rad]
            against the closing direction; ``away``: up the distance gradient to this clearance [m];
            ``flat``: fraction of the way to ``q = 0``; ``none``).
    """

    standoffs: tuple = (0.12, 0.18, 0.24)
    free_clearance: float = 0.015
    step: float = 0.005
    sweep_steps: int = 10
    detect: float = 0.02
    approach_clearance: float = 0.004
    sweep_clearance: float = 0.001
    tilts_deg: tuple = (30.0, 60.0)
    from_above: bool = True
    openings: tuple = DEFAULT_OPENINGS


@dataclass(frozen=True)
class HandApproach:
    """One way in.

    Attributes:
        direction: ``(3,)`` unit back-off direction in the world (pre-grasp -> stand-off).
        q_approach: ``(nq,)`` the fingers' shape while translating [rad].
        standoff: distance of the stand-off along ``direction`` [m].
        label: which candidate (``palm normal``, ``tilt x +30``…, ``from above``; opening).
        approach_clearance: least distance to object/table while translating [m] (``detect`` = clear).
        sweep_clearance: least distance during the sweep to ``q_pre`` [m].
        pregrasp_clearance: the pre-grasp state's own distance [m].
        clear: the translation, sweep and stand-off clearances all met.
        shortfall: the largest of their shortfalls [m] (0 when clear).
    """

    direction: np.ndarray
    q_approach: np.ndarray
    standoff: float
    label: str
    approach_clearance: float
    sweep_clearance: float
    pregrasp_clearance: float
    clear: bool
    shortfall: float


def standoff_direction(T_wr: np.ndarray) -> np.ndarray:
    """The palm normal's back-off (palm frame +y; the fingers close towards -y), with a downward
    part dropped so the stand-off is not lower than the pre-grasp."""
    back = np.asarray(T_wr, float)[:3, 1].copy()
    if back[2] < 0:
        back[2] = 0.0
    n = np.linalg.norm(back)
    return back / n if n > 1e-9 else np.array([0.0, 0.0, 1.0])


class HandClearance:
    """The floating hand (a mocap body), the object at ``T_wo`` and the table, for distance queries."""

    def __init__(self, hand: ShadowHand, asset: Asset, T_wo: np.ndarray, detect: float = 0.02):
        self.hand = hand
        layout = SceneLayout(objects=[SceneObject(_OBJECT, asset, np.asarray(T_wo, float))], table=Table())
        spec = build_spec(layout, offscreen=(64, 48))
        spec.attach(hand.spec.copy(), prefix=_PREFIX, frame=spec.worldbody.add_frame())
        m = spec.compile()
        names = [m.body(m.geom_bodyid[g]).name for g in range(m.ngeom)]
        collides = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        hp = _PREFIX + hand.prefix
        fmap = {"th": 0, "ff": 1, "mf": 2, "rf": 3, "lf": 4}
        # Geom -> group (GROUPS: the fingers thumb..little, then palm/wrist/forearm), -1 off the hand.
        self.geom_group = np.array([fmap.get(n[len(hp):len(hp) + 2], 5) if n.startswith(_PREFIX) and c else -1
                                    for n, c in zip(names, collides, strict=True)])
        self.geom_env = np.array([n == _OBJECT or m.geom(g).name == "table" for g, n in enumerate(names)]) & collides
        m = copy.copy(m)
        hand_g = self.geom_group >= 0
        m.geom_margin[hand_g] = np.maximum(m.geom_margin[hand_g], detect)
        self.model, self.data, self.detect = m, mujoco.MjData(m), detect
        self.mocap = int(m.body_mocapid[m.body(_PREFIX + hand.root_body).id])
        self.q_adr = m.jnt_qposadr[[m.joint(_PREFIX + j).id for j in hand.finger_joints]]
        obj_qadr = int(m.jnt_qposadr[m.body_jntadr[m.body(_OBJECT).id]])
        self.data.qpos[obj_qadr:obj_qadr + 3] = np.asarray(T_wo)[:3, 3]
        self.data.qpos[obj_qadr + 3:obj_qadr + 7] = quat_wxyz_from_R(np.asarray(T_wo)[:3, :3])
        self.T_r_root = np.linalg.inv(hand.T_root_r)

    def distances(self, T_wr: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Least distance ``(6,)`` [m] of each group (``GROUPS``) of the hand at ``T_wr`` with joints
        ``q`` to the object or the table (``detect`` when nothing is nearer; negative = penetration)."""
        m, d = self.model, self.data
        T_root = np.asarray(T_wr, float) @ self.T_r_root
        d.mocap_pos[self.mocap] = T_root[:3, 3]
        d.mocap_quat[self.mocap] = quat_wxyz_from_R(T_root[:3, :3])
        d.qpos[self.q_adr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        out = np.full(len(GROUPS), self.detect)
        gg, env = self.geom_group, self.geom_env
        for c in d.contact[:d.ncon]:
            g1, g2 = c.geom1, c.geom2
            k = gg[g1] if env[g2] else gg[g2] if env[g1] else -1
            if k >= 0:
                out[k] = min(out[k], float(c.dist))
        return out


def _directions(T_wr: np.ndarray, st: ApproachSettings) -> list[tuple[str, np.ndarray]]:
    n0 = standoff_direction(T_wr)
    out = [("palm normal", n0)]
    for axis, col in (("x", 0), ("z", 2)):
        for a in st.tilts_deg:
            for sgn in (1, -1):
                v = Rotation.from_rotvec(np.radians(sgn * a) * T_wr[:3, col]).apply(n0)
                if v[2] < -0.2:  # never back off downwards (into the table)
                    continue
                out.append((f"tilt {axis} {sgn * a:+.0f}", v / np.linalg.norm(v)))
    if st.from_above and n0[2] < 0.95:
        out.append(("from above", np.array([0.0, 0.0, 1.0])))
    return out


def _opened(clearance: HandClearance, T_wr: np.ndarray, q_pre: np.ndarray, kind: str, amount: float,
            away_step: float = 0.1, away_iters: int = 12) -> np.ndarray:
    """``q_pre`` with every finger moved by one opening move (see ``DEFAULT_OPENINGS``)."""
    h = clearance.hand
    if kind == "open":
        return h.couple(q_pre - amount * h.closing_dir)
    if kind == "flat":
        return h.couple((1.0 - amount) * q_pre)
    if kind == "none":
        return q_pre.copy()
    if kind != "away":
        raise ValueError(f"opening kind must be open, away, flat or none, got {kind!r}")
    # Each finger climbs its own distance gradient (finite differences over its driving joints);
    # the fingers do not affect each other's distances, so all climb at once.
    q = q_pre.copy()
    free = ~h.coupled
    eps = 0.02
    for _ in range(away_iters):
        d0 = clearance.distances(T_wr, q)
        todo = d0[:5] < amount
        if not todo.any():
            break
        grad = np.zeros(h.nq)
        for j in np.flatnonzero(free & todo[h.finger_of_joint]):
            qj = q.copy()
            qj[j] += eps
            grad[j] = (clearance.distances(T_wr, h.couple(qj))[h.finger_of_joint[j]] - d0[h.finger_of_joint[j]]) / eps
        for f in np.flatnonzero(todo):
            js = h.finger_of_joint == f
            n = np.linalg.norm(grad[js])
            if n > 1e-9:
                q[js] += away_step * grad[js] / n
        q = h.couple(q)
    return q


def plan_hand_approach(clearance: HandClearance, T_wr: np.ndarray, q_pre: np.ndarray,
                       settings: ApproachSettings = ApproachSettings()) -> list[HandApproach]:
    """Candidate approaches to the pre-grasp ``(T_wr, q_pre)``, the best first (see the module docstring).

    Each finger's opening is chosen on its own (the fingers' distances to the object are
    independent of one another): per direction, the first opening move in preference order
    whose sweep and translation keep that finger's clearance, else the one with the smallest
    shortfall. The combined shape is checked once more as a whole.

    Args:
        clearance: the floating hand with the object (``HandClearance``).
        T_wr: ``(4, 4)`` the pre-grasp palm pose.
        q_pre: ``(nq,)`` pre-grasp joints [rad].
        settings: knobs.

    Returns:
        One approach per direction: the clear ones in preference order, then the others by shortfall.
    """
    st, h = settings, clearance.hand
    T_wr = np.asarray(T_wr, float)
    q_pre = h.couple(q_pre)
    d_pre = clearance.distances(T_wr, q_pre)
    need_sweep = np.minimum(st.sweep_clearance, d_pre)
    s_max = max(st.standoffs)
    s_app = np.linspace(0.0, s_max, max(1, int(np.ceil(s_max / st.step))) + 1)
    taus = np.linspace(0.0, 1.0, st.sweep_steps + 2)[:-1]  # from the opened shape (0) towards q_pre
    shapes = [_opened(clearance, T_wr, q_pre, *o) for o in st.openings]

    def sweep_of(q_app):
        return np.min([clearance.distances(T_wr, q_app + t * (q_pre - q_app)) for t in taus], axis=0)

    def translation_of(q_app, v, upto=s_max):  # (n, 6) over s_app[s_app <= upto]
        out = []
        for s in s_app[s_app <= upto + 1e-9]:
            T = T_wr.copy()
            T[:3, 3] += s * v
            out.append(clearance.distances(T, q_app))
        return np.array(out)

    def need_app(end):
        # A group needs its clearance along the translation, or what it keeps where the
        # translation ends (the pre-grasp with the opened shape), whichever is smaller.
        return np.minimum(st.approach_clearance, end)

    sweeps = [sweep_of(q) for q in shapes]
    ends = [clearance.distances(T_wr, q) for q in shapes]
    fingers = h.finger_of_joint

    def candidate(k, label, v):
        trans = [translation_of(q, v, st.standoffs[0]).min(axis=0) for q in shapes]
        short = np.stack([np.maximum(np.maximum(need_sweep - sw, 0.0), np.maximum(need_app(end) - tr, 0.0))
                          for sw, tr, end in zip(sweeps, trans, ends, strict=True)])  # (n_openings, 6)
        pick = [int(np.flatnonzero(short[:, f] <= 0)[0]) if np.any(short[:, f] <= 0) else int(np.argmin(short[:, f]))
                for f in range(5)]
        q_app = q_pre.copy()
        for f in range(5):
            q_app[fingers == f] = shapes[pick[f]][fingers == f]
        q_app = h.couple(q_app)
        sw, rows, end = sweep_of(q_app), translation_of(q_app, v), clearance.distances(T_wr, q_app)
        at = {S: rows[int(np.argmin(np.abs(s_app - S)))].min() for S in st.standoffs}
        S = next((S for S in st.standoffs if at[S] >= st.free_clearance), max(st.standoffs, key=at.get))
        tr = rows[s_app <= S + 1e-9].min(axis=0)
        shortfall = float(max(np.max(need_sweep - sw), np.max(need_app(end) - tr), st.free_clearance - at[S], 0.0))
        desc = ", ".join(f"{GROUPS[f]} {st.openings[pick[f]][0]} {st.openings[pick[f]][1]:g}" for f in range(5))
        return k, HandApproach(v, q_app, float(S), f"{label} at {S:g} m; {desc}", float(tr.min()),
                               float(sw.min()), float(d_pre.min()), shortfall <= 0.0, shortfall)

    preferred = _directions(T_wr, st)
    results = [candidate(k, label, v) for k, (label, v) in enumerate(preferred)]
    results.sort(key=lambda e: (not e[1].clear, e[1].shortfall, e[0]))
    return [a for _, a in results]
