"""Kinematic escape path from a validated goal (paper: "Trajectory generation").

MPC in object-pose space with predictive sampling: each step proposes a batch
of short action sequences (small translation + rotation increments), rolls them
out kinematically with MuJoCo collision queries against everything else in the
scene (anchor, table, wall), executes the first action of the best
collision-free sequence, and replans, until the target is clear of the anchor by
a margin. Reversing the path gives an insertion reference from free space into
the goal relation.
"""

from __future__ import annotations

import copy
import itertools
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry.se3 import quat_wxyz_from_R
from ..sim.scene import SceneLayout, SimScene, build_spec, compile_scene


@dataclass(frozen=True)
class EscapeSettings:
    """Knobs of the escape MPC.

    Attributes:
        n_samples: action sequences proposed per MPC step.
        horizon: actions per sequence.
        step_translation: std of a translation increment [m].
        step_rotation_deg: std of a rotation increment [deg].
        clearance: the target is clear when its distance to the anchor exceeds this [m].
        max_penetration: a pose deeper in contact than this collides [m].
        max_steps: MPC steps before giving up.
        w_up: reward per metre of height gained (prefers lifting out of a slot over sliding along the table).
        w_length: cost per metre travelled along a sequence: of two sequences ending equally far from the
            goal the straighter one wins, so the path leaves along one direction instead of wandering.
        w_rotation: cost per radian the pose turns away from the goal orientation [m/rad] (the arm has to
            follow every turn of the object). Off by default: at 0.05 the peg-in-socket escape (seed 1) gave
            a path the warm insertion MPC stalled on 1.3 cm short of the goal.
        max_action_scale: each action's translation and rotation stay within this many standard deviations
            (the warm-started sequence otherwise keeps growing, up to 1 cm per step on the benchmark).
        path_clearance: the path keeps this far from the anchor, table and wall [m] once it is that far
            (from the goal, in contact, the gap may only open): a path that grazes them kinematically
            jams once the contacts push back in simulation.
        direction: optional world direction (unit vector) the path is drawn towards ...
        w_direction: ... with this reward per metre of displacement along it (``held_gripper_path`` sends a
            held gripper away from the anchor: undirected, the search may slide a bottle out of the back of
            its cell until the gripper on its neck meets the rack's front).
        max_check_step: each action is checked at intermediate poses this far apart [m] (and
            ``max_check_rot_deg`` apart): with only its end pose checked, a 2 cm action (the clipped
            warm-started size) can carry a thin part through a thinner bar, a path that no real motion
            can follow.
        max_check_rot_deg: the same for rotation [deg].
        seed: sampling seed.
    """

    n_samples: int = 48
    horizon: int = 4
    step_translation: float = 0.006
    step_rotation_deg: float = 2.0
    clearance: float = 0.04
    max_penetration: float = 0.001
    max_steps: int = 250
    w_up: float = 0.5
    w_length: float = 0.6
    w_rotation: float = 0.0
    max_action_scale: float = 4.0
    path_clearance: float = 0.0
    direction: tuple[float, float, float] | None = None
    w_direction: float = 0.0
    max_check_step: float = 0.003
    max_check_rot_deg: float = 3.0
    seed: int = 0


@dataclass
class EscapePath:
    """Result of ``plan_escape``.

    Attributes:
        ok: the target reached clearance without collision.
        poses: ``(K, 4, 4)`` target poses from the goal outwards (``poses[0]`` is the goal).
        clearance: final distance to the anchor [m].
        steps: MPC steps taken.
    """

    ok: bool
    poses: np.ndarray
    clearance: float
    steps: int

    def insertion(self) -> np.ndarray:
        """The reversed path: ``(K, 4, 4)`` from free space into the goal."""
        return self.poses[::-1].copy()


class _KinematicChecker:
    """Sets the free target's pose and asks MuJoCo for contacts and distances (no dynamics)."""

    def __init__(self, scene: SimScene, target: str, anchor: str, max_penetration: float, margin: float = 0.0):
        # A private copy of the model whose target geoms report contacts up to ``margin`` [m] apart.
        self.m = copy.copy(scene.model)
        self.d = mujoco.MjData(self.m)
        bid = scene.body_id(target)
        self.qadr = int(self.m.jnt_qposadr[self.m.body_jntadr[bid]])
        tid, aid = scene.object_ids[target], scene.object_ids[anchor]
        col = self.m.geom_contype | self.m.geom_conaffinity
        self.target_geoms = np.flatnonzero((scene.geom_object_id == tid) & (col > 0))
        self.anchor_geoms = np.flatnonzero((scene.geom_object_id == aid) & (col > 0))
        self.is_target = np.zeros(self.m.ngeom, bool)
        self.is_target[self.target_geoms] = True
        self.max_pen = max_penetration
        self.margin = margin
        self.m.geom_margin[self.target_geoms] = margin
        self.m.geom_gap[self.target_geoms] = 0.0

    def set_pose(self, T: np.ndarray) -> None:
        q = self.d.qpos
        q[self.qadr:self.qadr + 3] = T[:3, 3]
        xyzw = Rotation.from_matrix(T[:3, :3]).as_quat()
        q[self.qadr + 3:self.qadr + 7] = [xyzw[3], xyzw[0], xyzw[1], xyzw[2]]
        mujoco.mj_kinematics(self.m, self.d)
        mujoco.mj_collision(self.m, self.d)

    def min_distance(self, T: np.ndarray) -> float:
        """Smallest signed distance [m] between the target at ``T`` and anything else, capped at ``margin``."""
        self.set_pose(T)
        if self.d.ncon == 0:
            return self.margin
        con = self.d.contact[: self.d.ncon]
        mine = self.is_target[con.geom1] != self.is_target[con.geom2]
        return float(min(self.margin, con.dist[mine].min())) if mine.any() else self.margin

    def collides(self, T: np.ndarray, floor: float | None = None) -> bool:
        """Deeper than ``max_penetration``, or (with ``floor``) closer than ``floor`` [m]."""
        d = self.min_distance(T)
        return d < -self.max_pen or (floor is not None and d < floor)

    def anchor_distance(self, T: np.ndarray, cap: float) -> float:
        self.set_pose(T)
        best = cap
        for g in self.target_geoms:
            for a in self.anchor_geoms:
                best = min(best, mujoco.mj_geomDistance(self.m, self.d, int(g), int(a), cap, None))
                if best <= 0:
                    return best
        return best


def _apply(T: np.ndarray, dt: np.ndarray, drot: np.ndarray) -> np.ndarray:
    out = T.copy()
    out[:3, :3] = Rotation.from_rotvec(drot).as_matrix() @ T[:3, :3]
    out[:3, 3] = T[:3, 3] + dt
    return out


def _substeps(dt: np.ndarray, drot: np.ndarray, max_step: float, max_rot: float) -> np.ndarray:
    """``(n,)`` fractions in (0, 1] at which an action (``dt`` [m], ``drot`` [rad]) is checked, at most
    ``max_step`` [m] / ``max_rot`` [rad] apart; the last is 1 (the action's end pose)."""
    n = int(np.ceil(max(np.linalg.norm(dt) / max_step, np.linalg.norm(drot) / max_rot, 1.0)))
    return np.arange(1, n + 1) / n


def _between(T_a: np.ndarray, T_b: np.ndarray, s: float) -> np.ndarray:
    """The pose a fraction ``s`` of the way from ``T_a`` to ``T_b`` (straight translation, rotation about
    one fixed axis: the motion ``_apply`` makes)."""
    w = Rotation.from_matrix(T_b[:3, :3] @ T_a[:3, :3].T).as_rotvec()
    return _apply(T_a, s * (T_b[:3, 3] - T_a[:3, 3]), s * w)


def _clip_norm(v: np.ndarray, cap: float) -> np.ndarray:
    """Scales the vectors along the last axis of ``v`` down to norm ``cap`` where they are longer."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v * np.minimum(1.0, cap / np.maximum(n, 1e-12))


def plan_escape(
    scene: SimScene, target: str, T_goal: np.ndarray, anchor: str = "anchor",
    settings: EscapeSettings = EscapeSettings(),
) -> EscapePath:
    """Predictive-sampling MPC that moves ``target`` from ``T_goal`` out of contact with ``anchor``."""
    st = settings
    rng = np.random.default_rng(st.seed)
    chk = _KinematicChecker(scene, target, anchor, st.max_penetration, st.path_clearance)
    path = [np.asarray(T_goal, float).copy()]
    T = path[0]
    nominal = np.zeros((st.horizon, 6))  # warm start: the rest of the last best sequence
    clear = chk.anchor_distance(T, st.clearance)
    u = np.zeros(3) if st.direction is None else np.asarray(st.direction, float) / np.linalg.norm(st.direction)
    for step in range(st.max_steps):
        if clear >= st.clearance:
            return EscapePath(True, np.stack(path), clear, step)
        # Step sizes are log-uniform over a decade per sequence, so narrow slots still see
        # small collision-free moves while open space is crossed quickly.
        scale = np.exp(rng.uniform(np.log(0.1), 0.0, (st.n_samples, 1, 1)))
        seqs = np.empty((st.n_samples, st.horizon, 6))
        seqs[:, :, :3] = rng.normal(0, st.step_translation, (st.n_samples, st.horizon, 3))
        seqs[:, :, 3:] = rng.normal(0, np.radians(st.step_rotation_deg), (st.n_samples, st.horizon, 3))
        d_now = chk.min_distance(T)
        seqs = seqs * scale + nominal[None]
        seqs[0] = nominal
        seqs[:, :, :3] = _clip_norm(seqs[:, :, :3], st.max_action_scale * st.step_translation)
        seqs[:, :, 3:] = _clip_norm(seqs[:, :, 3:], st.max_action_scale * np.radians(st.step_rotation_deg))
        best, best_score = None, -np.inf
        for k in range(st.n_samples):
            # Score the collision-free prefix of each sequence (at least its first action).
            Tk, n_free, dk = T, 0, d_now
            for h in range(st.horizon):
                # Never closer than ``path_clearance`` to anything, except that a pose already closer (the
                # goal, in contact) may only open the gap: the reversed path then keeps that clearance.
                # A start deeper than ``max_penetration`` (a held gripper's pads graze the anchor at the goal,
                # ``scene_with_held_gripper``) may only get shallower.
                a_t, a_r = seqs[k, h, :3], seqs[k, h, 3:]
                Tn = _apply(Tk, a_t, a_r)
                dn = chk.min_distance(Tn)
                if dn < min(st.path_clearance, dk) - 1e-4 or (dn < -st.max_penetration and dn < dk - 1e-4):
                    break
                # The motion in between must not pass through anything either (the clearance rule holds at
                # the path's poses; between them only penetration counts).
                fracs = _substeps(a_t, a_r, st.max_check_step, np.radians(st.max_check_rot_deg))[:-1]
                floor = min(-st.max_penetration, dk - 1e-4, dn - 1e-4)
                if any(chk.min_distance(_apply(Tk, s * a_t, s * a_r)) < floor for s in fracs):
                    break
                Tk, n_free, dk = Tn, n_free + 1, dn
            if n_free == 0:
                continue
            travelled = float(np.linalg.norm(seqs[k, :n_free, :3], axis=1).sum())
            turned = float(Rotation.from_matrix(T_goal[:3, :3].T @ Tk[:3, :3]).magnitude())
            score = np.linalg.norm(Tk[:3, 3] - T_goal[:3, 3]) + st.w_up * (Tk[2, 3] - T_goal[2, 3]) \
                - st.w_length * travelled - st.w_rotation * turned \
                + st.w_direction * float(u @ (Tk[:3, 3] - T_goal[:3, 3]))
            if score > best_score:
                best, best_score = k, score
        if best is None:
            nominal = np.zeros_like(nominal)  # every first action collides: resample around rest
            continue
        T = _apply(T, seqs[best, 0, :3], seqs[best, 0, 3:])
        nominal = np.vstack([seqs[best, 1:], seqs[best, -1:]])
        path.append(T)
        clear = chk.anchor_distance(T, st.clearance)
    return EscapePath(clear >= st.clearance, np.stack(path), clear, st.max_steps)


def path_collision_free(scene: SimScene, target: str, poses: np.ndarray, max_penetration: float = 0.001,
                        max_step: float | None = None, max_rot_deg: float = 3.0) -> bool:
    """Whether every pose of a path is free of collision (within ``max_penetration``).

    With ``max_step`` [m] the motion between consecutive poses is checked too, at poses at most
    ``max_step`` / ``max_rot_deg`` [deg] apart (straight translation, rotation about one axis).
    """
    chk = _KinematicChecker(scene, target, "anchor" if "anchor" in scene.object_ids else target, max_penetration)
    poses = np.asarray(poses, float)
    if chk.collides(poses[0]):
        return False
    for T_a, T_b in itertools.pairwise(poses):
        fracs: list[float] | np.ndarray = [1.0]
        if max_step is not None:
            w = Rotation.from_matrix(T_b[:3, :3] @ T_a[:3, :3].T).as_rotvec()
            fracs = _substeps(T_b[:3, 3] - T_a[:3, 3], w, max_step, np.radians(max_rot_deg))
        if any(chk.collides(_between(T_a, T_b, s)) for s in fracs):
            return False
    return True


def scene_with_held_gripper(layout: SceneLayout, T_og: np.ndarray, boxes: np.ndarray, target: str = "target",
                            wrist: tuple[float, float, float] | None = None) -> SimScene:
    """The scene with a gripper's collision boxes fixed to ``target`` at grasp ``T_og``.

    Planned in this scene, the escape path is collision-free for the object *and* the gripper that
    holds it. The plain escape path only keeps the object clear, and the arm may not be able to
    follow it: a palm that is a fraction of a millimetre from a bar at the goal would have to pass
    through the bar along it, and the wrist dips into the table where the object's path wobbles a
    centimetre or two in height.

    Args:
        layout: the scene.
        T_og: ``(4, 4)`` gripper TCP in the object frame.
        boxes: ``(B, 2, 3)`` centres and half extents of the gripper's boxes in the TCP frame [m]
            (``GripperProxy.boxes``).
        target: the held object.
        wrist: optional ``(radius, half_length, centre_z)`` [m] of a wrist cylinder along the TCP z axis.

    Returns:
        A compiled ``SimScene``; the added geoms belong to ``target`` (massless, colliding).
    """
    spec = build_spec(layout)
    body = spec.body(target)
    T_og = np.asarray(T_og, float)
    q = quat_wxyz_from_R(T_og[:3, :3]).tolist()
    for i, (c, h) in enumerate(np.asarray(boxes, float)):
        body.add_geom(name=f"{target}_held_gripper{i}", type=mujoco.mjtGeom.mjGEOM_BOX, size=h.tolist(),
                      pos=(T_og[:3, :3] @ c + T_og[:3, 3]).tolist(), quat=q, density=0.0)
    if wrist is not None:
        r, hl, z = wrist
        body.add_geom(name=f"{target}_held_wrist", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[r, hl, 0.0],
                      pos=(T_og[:3, :3] @ np.array([0.0, 0.0, z]) + T_og[:3, 3]).tolist(), quat=q, density=0.0)
    return compile_scene(layout, spec)
