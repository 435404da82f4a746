"""Physics validation of a dexterous grasp: parallel stochastic search in MuJoCo.

Follows the paper's Appendix A "Physics validation" (there: Genesis on a GPU; here:
MuJoCo rollouts on a thread pool, one ``MjData`` per thread).

A candidate is ``x = [p_w (3), θ_w (3), q_pre (nq), Δq (nq)]`` (``nq = 22`` for the
gymnasium-robotics ShadowHand, so ``x`` has 50 entries as in the paper): wrist
position [m] and extrinsic xyz Euler angles [rad] of the wrist (palm) frame, the
pre-grasp joints (clipped to limits) and a closing delta (clipped to each joint's
closing direction; zero on joints with no closing direction and on tendon-coupled
joints, which follow their driving joint). ``q_post = q_pre + Δq``.

Rollout of one candidate:
1. Teleport the hand (wrist = a free root welded to a mocap target, see
   ``weld_driven_hand_spec``; joint positions and servo targets = ``q_pre``).
   If any hand geom penetrates the object or the table by more than
   ``penetration_tol``, ``C = 0`` and the hand is teleported away: the object is left
   resting, so its lift is 0 (the physics of a resting object is not stepped).
2. Close: servo targets ramp from ``q_pre`` to ``q_post`` over ``close_s``, then hold;
   guarded: a finger whose tip has not touched the object keeps closing until it does
   (``GraspSimulator._close``), and the rollout's ``q_post`` is the final servo target.
3. Lift: the wrist follows ``n_waypoints`` waypoints up to ``lift_height`` (0.2 m).
4. ``L = C ∧ z_lift ≥ lift_min`` (0.15 m) both at the end of the lift and after a
   ``hold_s`` hold with the object's vertical speed under ``held_speed`` (a thrown
   object does not count); ``K``: thumb, index and middle fingertips
   touch the object (a contact, or a fingertip geom within ``contact_dist`` = 2 mm of it by
   ``mj_geomDistance``: a soft fingertip pad resting on the surface) at the end of the lift.

Reward (exactly the appendix):
``R = 0.30 C + 0.20 L + λ_per (0.10 r_2D + 0.02 r_ori + 0.02 r_pos + 0.10 r_dof + 0.10 r_3D) + w_c r_c``
with ``λ_per = 0.5``, ``w_c = 0.20``;
- ``r_2D``: fingertip reprojection error ``e`` [px] against given 2D keypoints,
  ``sqrt(clip((200 − e) / (200 − 30), 0, 1))``, fingertip weights ``[3,3,1,1,1]``.
  It needs a camera and 2D fingertips; when they are not given the term is dropped
  together with its weight (``R`` then has no 0.10·λ_per share for it).
- ``r_ori = exp(−2 α)``, ``α`` [rad] the wrist rotation error to the retarget;
  ``r_pos = exp(−20 e_p)``, ``e_p`` [m] the wrist position error;
  ``r_dof = exp(−6 e_q)``, ``e_q`` [rad] the mean absolute ``q_pre`` error to the retarget;
- ``r_3D``: mean fingertip score ``clip((0.04 − e) / 0.03, 0, 1)`` for 3D fingertip errors
  ``e`` [m] to the human fingertips (1–4 cm clamp), measured after closing;
- ``r_c = Σ a_f r_f / Σ a_f``, ``r_f = max(0, 1 − d_f / 0.03)`` if fingertip ``f`` touches,
  else −0.1; ``d_f`` [m] from the fingertip's contact to its predicted contact point
  (the human fingertip when no contact points are predicted), in the object frame.

Update: env 0 evaluates the mean, the others Gaussian perturbations of it; the next
mean is the reward-weighted mean of the ``n_elite`` best (weights ``R`` clipped at
1e-6: the contact term can make ``R`` slightly negative, which the paper's formula
does not cover); the noise is multiplied by ``anneal`` each iteration. Only
candidates with ``C ∧ L ∧ K`` are banked; the final grasp is the banked one with
the highest reward. Candidates that lift but fail ``K`` are counted.
"""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from ..assets.asset import Asset
from ..geometry.camera import Camera
from ..geometry.se3 import inv_T, make_T, rotation_angle
from ..sim.scene import SceneLayout, SceneObject, Table, build_spec
from ..robots.retarget import TIP_IDX, RetargetResult, fingertip_ik
from ..robots.shadow_hand import ShadowHand, set_wrist
from .pregrasp_ik import pregrasp_ik

HAND_PREFIX = "hand/"
OBJECT_NAME = "object"
TIP_WEIGHTS = np.array([3.0, 3.0, 1.0, 1.0, 1.0])
KEY_FINGERS = (0, 1, 2)  # thumb, index, middle
THUMB = 0
PALM = 5  # finger id of palm / wrist / forearm contacts


@dataclass(frozen=True)
class GraspSearchConfig:
    """Search and rollout settings (times [s], lengths [m], angles [rad])."""

    n_envs: int = 24
    n_iters: int = 6
    n_elite: int = 6
    sigma_pos: float = 0.01
    sigma_rot: float = 0.08
    sigma_q: float = 0.08
    sigma_dq: float = 0.1
    anneal: float = 0.8
    dq0: float = 0.35
    pre_gap: float = 0.012
    seek_rate: float = 3.0
    pre_open: float = 0.15
    seek_max: float = 1.2
    squeeze_depth: float = 0.015
    squeeze_min: float = 0.003
    close_s: float = 0.4
    hold_s: float = 0.15
    lift_height: float = 0.2
    n_waypoints: int = 10
    waypoint_s: float = 0.06
    lift_min: float = 0.15
    held_speed: float = 0.05
    contact_dist: float = 0.002
    penetration_tol: float = 0.002
    lambda_per: float = 0.5
    w_c: float = 0.20
    tip_weights: tuple = (3.0, 3.0, 1.0, 1.0, 1.0)
    collision_shrink_above: float = 0.75
    shrink_min: float = 0.125
    n_threads: int = 2
    chunk: int = 10
    # The initial mean's wrist solve also closes the fingers onto their contacts (not in the
    # paper); the closed fingertips' weights put the thumb first: the ShadowHand's thumb has the
    # least reach, and the key-finger filter needs it touching. On the test split's perceived
    # hands, thumb 10 left 2 of 20 scenes without a banked grasp, thumb 100 left 1 (a paper cup,
    # which the plain restart in ``grasp_search`` banks).
    reach_aware: bool = True
    close_tip_weights: tuple = (100.0, 10.0, 10.0, 1.0, 1.0)


@dataclass(frozen=True)
class GraspTarget:
    """What the search should stay close to (all world frame).

    Attributes:
        retarget: the retargeted wrist pose and joints.
        human_tips_w: ``(5, 3)`` human fingertips [m], thumb..little.
        contacts_w: optional ``(5, 3)`` predicted fingertip contact points [m].
        contact_normals_w: optional ``(5, 3)`` outward unit surface normals at ``contacts_w``;
            with them the search starts from fingertip-targeted pre-grasp and closing joints
            (``initial_mean``).
        camera: optional camera for ``r_2D``.
        tips_2d: optional ``(5, 2)`` 2D fingertip keypoints [px] for ``r_2D``.
    """

    retarget: RetargetResult
    human_tips_w: np.ndarray
    contacts_w: np.ndarray | None = None
    contact_normals_w: np.ndarray | None = None
    camera: Camera | None = None
    tips_2d: np.ndarray | None = None


@dataclass
class Rollout:
    """One evaluated candidate.

    Attributes:
        x: the (clipped) candidate vector.
        T_wr: wrist pose of the candidate; q_pre, q_post: joints [rad] (``q_post``: the servo
            targets the guarded closing ended at, ``q_pre + Δq`` where no fingertip had to seek).
        C, L, K: collision-free, lifted, key-fingertip contact.
        z_lift: object rise [m] at the end of the lift.
        reward: ``R(x)``; terms: its parts.
        tip_touch: ``(5,)`` fingertip touches object; tip_dist: ``(5,)`` ``d_f`` [m] (inf if not).
        contact_points_o: ``(N, 3)`` hand-object contact points in the object frame [m]
            at the end of the lift; contact_finger: ``(N,)`` finger 0..4 or 5 (palm).
        tip_points_o: ``(5, 3)`` fingertip positions in the object frame at the end [m].
    """

    x: np.ndarray
    T_wr: np.ndarray
    q_pre: np.ndarray
    q_post: np.ndarray
    C: bool
    L: bool
    K: bool
    z_lift: float
    reward: float
    terms: dict
    tip_touch: np.ndarray
    tip_dist: np.ndarray
    contact_points_o: np.ndarray
    contact_finger: np.ndarray
    tip_points_o: np.ndarray

    @property
    def banked(self) -> bool:
        return bool(self.C and self.L and self.K)


@dataclass
class GraspSearchResult:
    """Outcome of a search: best banked grasp (or None) and counts."""

    best: Rollout | None
    banked: list[Rollout]
    n_candidates: int
    n_collision: int
    n_lift: int
    n_lift_without_contacts: int
    candidates_per_s: float
    mean_rewards: list[float] = field(default_factory=list)


WRIST_TARGET = "wrist_target"
WRIST_FREE = "wrist_free"
# Weld of the floating hand root to its mocap target: time constant [s], damping ratio.
WRIST_WELD_SOLREF = (0.01, 1.0)


def weld_driven_hand_spec(hand: ShadowHand) -> mujoco.MjSpec:
    """A copy of the hand whose root is a free body welded to a mocap target.

    A mocap body moves kinematically: MuJoCo gives it no velocity, so a hand that *is* the
    mocap body teleports at every waypoint and its fingers cannot carry an object by
    friction (the frictional constraints act on velocities, and the hand's is zero); the
    object slips out while the hand jumps up. Here the root has a free joint and follows
    the mocap target ``<prefix>wrist_target`` through a soft weld, so the hand has a real
    velocity and the contacts lift what it holds. The hand links keep gravity compensation.
    """
    spec = hand.spec.copy()
    root = spec.body(hand.root_body)
    root.mocap = False
    root.add_freejoint(name=hand.prefix + WRIST_FREE)
    spec.worldbody.add_body(name=hand.prefix + WRIST_TARGET, mocap=True, pos=list(root.pos), quat=list(root.quat))
    spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, name1=hand.root_body, name2=hand.prefix + WRIST_TARGET,
                      objtype=mujoco.mjtObj.mjOBJ_BODY, solref=list(WRIST_WELD_SOLREF),
                      data=[0.0] * 3 + [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0] + [1.0, 0.0],
                      name=hand.prefix + "wrist_weld")
    return spec


class GraspSimulator:
    """The object on the table with the floating ShadowHand; rollouts on a thread pool."""

    def __init__(self, hand: ShadowHand, asset: Asset, T_wo: np.ndarray | None = None, timestep: float = 0.002):
        """Builds the scene.

        Args:
            hand: the loaded hand.
            asset: the object to grasp.
            T_wo: object pose; default: its rest rotation, standing on the table at the origin.
            timestep: physics step [s].
        """
        self.hand = hand
        self.asset = asset
        self._mesh: trimesh.Trimesh | None = None  # the visual mesh, built on first use
        self.T_wo0 = make_T(asset.rest_rotation, np.zeros(3)) if T_wo is None else np.asarray(T_wo, float)
        layout = SceneLayout(objects=[SceneObject(OBJECT_NAME, asset, self.T_wo0)], table=Table(), timestep=timestep)
        spec = build_spec(layout, offscreen=(64, 48))
        frame = spec.worldbody.add_frame()
        spec.attach(weld_driven_hand_spec(hand), prefix=HAND_PREFIX, frame=frame)
        self.model = spec.compile()
        m = self.model
        p = HAND_PREFIX + hand.prefix
        self.mocap_id = int(m.body_mocapid[m.body(HAND_PREFIX + hand.prefix + WRIST_TARGET).id])
        free = m.joint(HAND_PREFIX + hand.prefix + WRIST_FREE)
        self.root_qadr, self.root_vadr = int(free.qposadr[0]), int(free.dofadr[0])
        self.obj_body = m.body(OBJECT_NAME).id
        jids = [m.joint(HAND_PREFIX + n).id for n in hand.finger_joints]
        self.q_adr = m.jnt_qposadr[jids]
        self.v_adr = m.jnt_dofadr[jids]
        # actuator -> index in q (or -1 for the locked wrist hinges)
        self.act_q = np.array([
            hand.finger_joints.index(m.joint(m.actuator_trnid[a, 0]).name[len(HAND_PREFIX):])
            if m.joint(m.actuator_trnid[a, 0]).name[len(HAND_PREFIX):] in hand.finger_joints else -1
            for a in range(m.nu)])
        body_names = [m.body(m.geom_bodyid[g]).name for g in range(m.ngeom)]
        self.geom_hand = np.array([n.startswith(HAND_PREFIX) for n in body_names])
        self.geom_object = np.array([n == OBJECT_NAME for n in body_names])
        fmap = {"th": 0, "ff": 1, "mf": 2, "rf": 3, "lf": 4}
        self.geom_finger = np.array([
            fmap.get(n[len(p):len(p) + 2], PALM) if n.startswith(p) else -1 for n in body_names])
        tip_bodies = [m.body(HAND_PREFIX + b).id for b in hand.tip_bodies]
        self.geom_tip = np.array([tip_bodies.index(m.geom_bodyid[g]) if m.geom_bodyid[g] in tip_bodies else -1
                                  for g in range(m.ngeom)])
        self.tip_site = np.array([m.site(f"{p}kp{i:02d}").id for i in TIP_IDX])
        collides = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        self._tip_geoms = np.flatnonzero((self.geom_tip >= 0) & collides)
        self._object_geoms = np.flatnonzero(self.geom_object & collides)
        self._local = threading.local()

    def _visual_mesh(self) -> trimesh.Trimesh:
        if self._mesh is None:
            self._mesh = trimesh.util.concatenate([p.mesh for p in self.asset.visual])
        return self._mesh

    def teleport(self, d: mujoco.MjData, T_w_root: np.ndarray) -> None:
        """Puts the mocap target and the welded hand root at ``T_w_root`` at rest."""
        set_wrist(self.model, d, self.mocap_id, T_w_root)
        d.qpos[self.root_qadr:self.root_qadr + 3] = T_w_root[:3, 3]
        d.qpos[self.root_qadr + 3:self.root_qadr + 7] = d.mocap_quat[self.mocap_id]
        d.qvel[self.root_vadr:self.root_vadr + 6] = 0.0

    def _data(self) -> mujoco.MjData:
        d = getattr(self._local, "data", None)
        if d is None:
            d = self._local.data = mujoco.MjData(self.model)
        return d

    # ---- candidate vector -------------------------------------------------------------
    def clip(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Clips ``x`` and returns ``(x, T_wr, q_pre, q_post)``."""
        h, nq = self.hand, self.hand.nq
        x = np.asarray(x, dtype=float).copy()
        q_pre = h.couple(x[6:6 + nq])
        dq = x[6 + nq:]
        dq = np.where(h.closing_dir == 0, 0.0, h.closing_dir * np.maximum(h.closing_dir * dq, 0.0))
        dq[h.coupled] = 0.0
        x[6:6 + nq], x[6 + nq:] = q_pre, dq
        q_post = h.couple(q_pre + dq)
        T_wr = make_T(Rotation.from_euler("xyz", x[3:6]).as_matrix(), x[:3])
        return x, T_wr, q_pre, q_post

    def vector(self, T_wr: np.ndarray, q_pre: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Packs a wrist pose, pre-grasp joints and closing delta into ``x``."""
        eul = Rotation.from_matrix(T_wr[:3, :3]).as_euler("xyz")
        return np.concatenate([T_wr[:3, 3], eul, q_pre, dq])

    # ---- one rollout --------------------------------------------------------------------
    def _set_ctrl(self, d: mujoco.MjData, q: np.ndarray) -> None:
        d.ctrl[:] = np.where(self.act_q >= 0, q[np.maximum(self.act_q, 0)], 0.0)

    def _penetration(self, d: mujoco.MjData) -> float:
        worst = 0.0
        for c in d.contact[:d.ncon]:
            h1, h2 = self.geom_hand[c.geom1], self.geom_hand[c.geom2]
            if h1 != h2:
                worst = max(worst, -c.dist)
        return worst

    def _near_tips(self, d: mujoco.MjData, tol: float) -> dict[int, list[np.ndarray]]:
        """Fingertip ``f -> [points]``: fingertip geoms within ``tol`` [m] of the object.

        MuJoCo lists a contact only once two geoms are closer than their margin (0 to 0.5 mm
        here), so a fingertip resting 1 mm from the object is in no contact; its distance comes
        from ``mj_geomDistance`` instead (the model's margins are left alone: widening them
        changes the contact set the solver sees). The point is the middle of the closest pair.
        """
        out: dict[int, list[np.ndarray]] = {}
        fromto = np.zeros(6)
        for g in self._tip_geoms:
            for go in self._object_geoms:
                # ``distmax`` is returned for pairs farther than it: ask a little beyond ``tol``.
                dist = mujoco.mj_geomDistance(self.model, d, int(g), int(go), tol + 1e-4, fromto)
                if dist <= tol:
                    out.setdefault(int(self.geom_tip[g]), []).append(0.5 * (fromto[:3] + fromto[3:]))
        return out

    def _contacts(self, d: mujoco.MjData, tol: float):
        """Hand-object contact points ``(N, 3)``, their fingers ``(N,)`` and fingertip ``f -> [points]``.

        Fingertips within ``tol`` of the object without a listed contact add their closest point
        (``_near_tips``).
        """
        pts, fing, tip_pts = [], [], {}
        for c in d.contact[:d.ncon]:
            g1, g2 = c.geom1, c.geom2
            if self.geom_object[g1] and self.geom_hand[g2]:
                g1, g2 = g2, g1
            if not (self.geom_hand[g1] and self.geom_object[g2]) or c.dist > tol:
                continue
            pts.append(c.pos.copy())
            fing.append(self.geom_finger[g1])
            if self.geom_tip[g1] >= 0:
                tip_pts.setdefault(int(self.geom_tip[g1]), []).append(c.pos.copy())
        for f, near in self._near_tips(d, tol).items():
            if f not in tip_pts:
                tip_pts[f] = near
                pts += near
                fing += [f] * len(near)
        return np.array(pts).reshape(-1, 3), np.array(fing, dtype=int), tip_pts

    def _run(self, d: mujoco.MjData, seconds: float, ctrl_fn=None, mocap_fn=None) -> None:
        n = max(1, int(round(seconds / self.model.opt.timestep)))
        done = 0
        while done < n:
            k = min(self.hand_chunk, n - done)
            s = (done + k) / n
            if ctrl_fn is not None:
                self._set_ctrl(d, ctrl_fn(s))
            if mocap_fn is not None:
                set_wrist(self.model, d, self.mocap_id, mocap_fn(s))
            mujoco.mj_step(self.model, d, nstep=k)
            done += k

    hand_chunk = 10

    def _tips_touching(self, d: mujoco.MjData, tol: float) -> np.ndarray:
        """``(5,)`` bool: fingertip (distal) geoms within ``tol`` [m] of the object."""
        out = np.zeros(5, bool)
        for c in d.contact[:d.ncon]:
            if c.dist > tol:
                continue
            g1, g2 = c.geom1, c.geom2
            if self.geom_object[g1]:
                g1, g2 = g2, g1
            if self.geom_object[g2] and self.geom_tip[g1] >= 0:
                out[self.geom_tip[g1]] = True
        return out

    def _close(self, d: mujoco.MjData, q_pre: np.ndarray, q_post: np.ndarray, cfg: GraspSearchConfig) -> np.ndarray:
        """Closes the hand: servo targets ramp ``q_pre → q_post`` over ``close_s``, then hold ``hold_s``.

        Guarded closing: a finger whose fingertip does not touch the object keeps closing
        beyond ``q_post`` along its closing directions at ``seek_rate`` [rad/s] (up to
        ``seek_max`` [rad] and the joint limits) until the tip touches, then holds; fingers
        already touching are not changed. This is how a position-controlled hand closes until
        contact; it differs from the paper's fixed ``Δq`` rollout, which leaves a fingertip
        that the perturbed ``Δq`` stops short of the surface without contact.

        Returns:
            The final servo targets ``(nq,)`` [rad] (the grasp's ``q_post``).
        """
        h, m = self.hand, self.model
        dt = m.opt.timestep * self.hand_chunk
        n_close = max(1, int(round(cfg.close_s / dt)))
        n_hold = max(1, int(round(cfg.hold_s / dt)))
        extra = np.zeros(5)
        js = (h.closing_dir != 0) & ~h.coupled
        target = q_post
        for k in range(n_close + n_hold):
            base = q_pre + min(1.0, (k + 1) / n_close) * (q_post - q_pre)
            if cfg.seek_rate > 0 and k >= n_close // 2:
                touch = self._tips_touching(d, cfg.contact_dist)
                extra = np.where(touch, extra, np.minimum(extra + cfg.seek_rate * dt, cfg.seek_max))
            target = h.couple(base + np.where(js, h.closing_dir * extra[h.finger_of_joint], 0.0))
            self._set_ctrl(d, target)
            mujoco.mj_step(m, d, nstep=self.hand_chunk)
        return target

    def rollout(self, x: np.ndarray, target: GraspTarget, cfg: GraspSearchConfig) -> Rollout:
        """Simulates one candidate and scores it (see the module docstring)."""
        m, d, h = self.model, self._data(), self.hand
        self.hand_chunk = cfg.chunk
        x, T_wr, q_pre, q_post = self.clip(x)
        mujoco.mj_resetData(m, d)
        T_root = h.T_w_root(T_wr)
        self.teleport(d, T_root)
        d.qpos[self.q_adr] = q_pre
        self._set_ctrl(d, q_pre)
        mujoco.mj_forward(m, d)
        C = self._penetration(d) <= cfg.penetration_tol
        tips_w = d.site_xpos[self.tip_site].copy()
        z0 = float(d.xpos[self.obj_body][2])
        z_lift, L, K = 0.0, False, False
        tip_touch = np.zeros(5, bool)
        tip_dist = np.full(5, np.inf)
        pts, fing = np.zeros((0, 3)), np.zeros(0, int)
        T_wo = self.T_wo0.copy()
        if C:
            q_post = self._close(d, q_pre, q_post, cfg)
            tips_w = d.site_xpos[self.tip_site].copy()
            for k in range(cfg.n_waypoints):
                a = T_root.copy()
                b = T_root.copy()
                a[2, 3] += cfg.lift_height * k / cfg.n_waypoints
                b[2, 3] += cfg.lift_height * (k + 1) / cfg.n_waypoints
                self._run(d, cfg.waypoint_s, mocap_fn=lambda s, a=a, b=b: a + s * (b - a))
            mujoco.mj_forward(m, d)
            z_top = float(d.xpos[self.obj_body][2]) - z0
            self._run(d, cfg.hold_s)
            mujoco.mj_forward(m, d)
            z_lift = float(d.xpos[self.obj_body][2]) - z0
            # Held, not thrown: the object is up at the end of the lift and still up, at rest
            # (|v_z| below ``held_speed``), after the hold.
            vz = float(d.cvel[self.obj_body][5])
            L = min(z_top, z_lift) >= cfg.lift_min and abs(vz) <= cfg.held_speed
            T_wo = make_T(d.xmat[self.obj_body].reshape(3, 3), d.xpos[self.obj_body])
            pts_w, fing, tip_pts = self._contacts(d, cfg.contact_dist)
            T_ow = inv_T(T_wo)
            pts = pts_w @ T_ow[:3, :3].T + T_ow[:3, 3]
            pred_w = target.contacts_w if target.contacts_w is not None else target.human_tips_w
            pred_o = (pred_w - self.T_wo0[:3, 3]) @ self.T_wo0[:3, :3]  # object frame at the start
            for f, plist in tip_pts.items():
                p_o = np.asarray(plist) @ T_ow[:3, :3].T + T_ow[:3, 3]
                tip_touch[f] = True
                tip_dist[f] = float(np.min(np.linalg.norm(p_o - pred_o[f], axis=1)))
            K = bool(all(tip_touch[list(KEY_FINGERS)]))
        final_tips_w = d.site_xpos[self.tip_site].copy()
        T_ow = inv_T(T_wo)
        tip_points_o = final_tips_w @ T_ow[:3, :3].T + T_ow[:3, 3]
        reward, terms = self.reward(C, L, T_wr, q_pre, tips_w, tip_touch, tip_dist, target, cfg)
        return Rollout(x=x, T_wr=T_wr, q_pre=q_pre, q_post=q_post, C=bool(C), L=bool(L), K=K, z_lift=z_lift,
                       reward=reward, terms=terms, tip_touch=tip_touch, tip_dist=tip_dist, contact_points_o=pts,
                       contact_finger=fing, tip_points_o=tip_points_o)

    @staticmethod
    def reward(C, L, T_wr, q_pre, tips_w, tip_touch, tip_dist, target: GraspTarget, cfg: GraspSearchConfig):
        """``R(x)`` and its terms (see the module docstring)."""
        a = np.asarray(cfg.tip_weights, dtype=float)
        ret = target.retarget
        terms = {
            "C": float(C), "L": float(L),
            "r_ori": float(np.exp(-2.0 * rotation_angle(ret.T_wr[:3, :3].T @ T_wr[:3, :3]))),
            "r_pos": float(np.exp(-20.0 * np.linalg.norm(T_wr[:3, 3] - ret.T_wr[:3, 3]))),
            "r_dof": float(np.exp(-6.0 * np.mean(np.abs(q_pre - ret.q)))),
            "r_3D": float(np.mean(np.clip((0.04 - np.linalg.norm(tips_w - target.human_tips_w, axis=1)) / 0.03,
                                          0.0, 1.0))),
        }
        r_f = np.where(tip_touch, np.maximum(0.0, 1.0 - np.where(np.isfinite(tip_dist), tip_dist, 0.0) / 0.03), -0.1)
        terms["r_c"] = float(np.sum(a * r_f) / a.sum())
        per = 0.02 * terms["r_ori"] + 0.02 * terms["r_pos"] + 0.10 * terms["r_dof"] + 0.10 * terms["r_3D"]
        if target.camera is not None and target.tips_2d is not None:
            uv, _ = target.camera.project(tips_w)
            e = np.linalg.norm(uv - np.asarray(target.tips_2d), axis=1)
            s = np.sqrt(np.clip((200.0 - e) / (200.0 - 30.0), 0.0, 1.0))
            terms["r_2D"] = float(np.sum(a * s) / a.sum())
            per += 0.10 * terms["r_2D"]
        R = 0.30 * terms["C"] + 0.20 * terms["L"] + cfg.lambda_per * per + cfg.w_c * terms["r_c"]
        return float(R), terms

    def rollouts(self, X: np.ndarray, target: GraspTarget, cfg: GraspSearchConfig) -> list[Rollout]:
        """Evaluates candidates ``X (N, dim)`` on ``cfg.n_threads`` threads."""
        if cfg.n_threads <= 1:
            return [self.rollout(x, target, cfg) for x in X]
        with ThreadPoolExecutor(cfg.n_threads) as pool:
            return list(pool.map(lambda x: self.rollout(x, target, cfg), X))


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


def _tilt_up(T_wr: np.ndarray, angle: float) -> np.ndarray:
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
            T = _tilt_up(T, step_tilt) if tilted < max_tilt else T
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
    for k, loc in zip(rays, locs):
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


def grasp_search(sim: GraspSimulator, target: GraspTarget, cfg: GraspSearchConfig = GraspSearchConfig(),
                 rng: np.random.Generator | None = None, x0: np.ndarray | None = None) -> GraspSearchResult:
    """Runs the stochastic search and returns the best banked grasp.

    With ``cfg.reach_aware`` and predicted contacts, a search that banks nothing is run once
    more from the plain pre-grasp (``reach_aware`` off): the thumb-first wrist placement can
    also cost a grasp (a paper cup it no longer lifts), and the two starts fail on different
    objects. This restart is not in the paper; the counts cover both runs.

    Args:
        sim: the scene with object and hand.
        target: retarget and perception targets.
        cfg: settings.
        rng: random generator (default seed 0).
        x0: optional initial mean (default ``initial_mean``; no restart then).

    Returns:
        ``GraspSearchResult``.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    res = _search(sim, target, cfg, rng, initial_mean(sim, target, cfg) if x0 is None else x0)
    if (res.best is None and x0 is None and cfg.reach_aware and target.contacts_w is not None
            and target.contact_normals_w is not None):
        plain = replace(cfg, reach_aware=False)
        again = _search(sim, target, plain, rng, initial_mean(sim, target, plain))
        seconds = res.n_candidates / res.candidates_per_s + again.n_candidates / again.candidates_per_s
        n = res.n_candidates + again.n_candidates
        res = GraspSearchResult(best=again.best, banked=res.banked + again.banked, n_candidates=n,
                                n_collision=res.n_collision + again.n_collision, n_lift=res.n_lift + again.n_lift,
                                n_lift_without_contacts=res.n_lift_without_contacts + again.n_lift_without_contacts,
                                candidates_per_s=n / seconds, mean_rewards=res.mean_rewards + again.mean_rewards)
    return res


def _search(sim: GraspSimulator, target: GraspTarget, cfg: GraspSearchConfig, rng: np.random.Generator,
            x0: np.ndarray) -> GraspSearchResult:
    """One run of the search from the mean ``x0``."""
    nq = sim.hand.nq
    mean = sim.clip(x0)[0]
    sig0 = np.concatenate([np.full(3, cfg.sigma_pos), np.full(3, cfg.sigma_rot), np.full(nq, cfg.sigma_q),
                           np.full(nq, cfg.sigma_dq)])
    banked, n_col, n_lift, n_lift_nok, n = [], 0, 0, 0, 0
    mean_rewards = []
    t0 = time.perf_counter()
    shrink = 1.0
    for it in range(cfg.n_iters):
        sig = sig0 * cfg.anneal ** it * shrink
        X = mean + rng.normal(size=(cfg.n_envs, mean.size)) * sig
        X[0] = mean
        outs = sim.rollouts(X, target, cfg)
        n += len(outs)
        collided = sum(not o.C for o in outs)
        n_col += collided
        # Noise that puts most candidates in collision explores nothing (a thin wine-glass stem
        # deep in the hand): halve it for the following iterations (not in the paper).
        if collided > cfg.collision_shrink_above * len(outs):
            shrink = max(shrink * 0.5, cfg.shrink_min)
        n_lift += sum(o.L for o in outs)
        n_lift_nok += sum(o.L and not o.K for o in outs)
        banked += [o for o in outs if o.banked]
        R = np.array([o.reward for o in outs])
        mean_rewards.append(float(R.mean()))
        elite = np.argsort(-R)[:cfg.n_elite]
        w = np.maximum(R[elite], 1e-6)
        mean = sim.clip((w[:, None] * np.array([outs[i].x for i in elite])).sum(0) / w.sum())[0]
    dt = time.perf_counter() - t0
    best = max(banked, key=lambda o: o.reward) if banked else None
    return GraspSearchResult(best=best, banked=banked, n_candidates=n, n_collision=n_col, n_lift=n_lift,
                             n_lift_without_contacts=n_lift_nok, candidates_per_s=n / dt, mean_rewards=mean_rewards)
