"""The grasp search's simulator: the object on the table with the floating ShadowHand, rollouts, reward.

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
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from ..assets.asset import Asset
from ..assets.primitives import concatenate
from ..geometry.se3 import inv_T, make_T, rotation_angle
from ..robots.retarget import TIP_IDX
from ..robots.shadow_hand import ShadowHand, set_wrist
from ..sim.scene import SceneLayout, SceneObject, Table, build_spec
from .grasp_types import KEY_FINGERS, PALM, GraspSearchConfig, GraspTarget, Rollout

HAND_PREFIX = "hand/"
OBJECT_NAME = "object"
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
            self._mesh = concatenate([p.mesh for p in self.asset.visual])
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
        pts, fing = [], []
        tip_pts: dict[int, list[np.ndarray]] = {}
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
