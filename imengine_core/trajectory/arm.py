"""xArm7 pick-and-place along an insertion path: scene assembly and mink IK.

The robot is attached to the scene's ``MjSpec`` (names prefixed ``robot/``), its base
on the table beside the scene. ``plan_pick_and_place`` turns a relative grasp
``T_og`` and the object's insertion path into gripper (TCP) targets
``T_wg = T_wo @ T_og`` for pre-grasp -> grasp -> close -> lift -> carry -> insertion
-> release -> retreat, and solves each with differential IK (mink, QP solver daqp),
chain-seeded from the previous waypoint, under joint limits
(``mink.ConfigurationLimit``) and collision avoidance between the arm/gripper and the
anchor, table and wall (``mink.CollisionAvoidanceLimit``). The grasped object itself
is left out of the collision pairs; its own path is the collision-free escape path.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import mink
import mujoco
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ..errors import SimulationError
from ..geometry.se3 import make_T, quat_wxyz_from_R, rot_z, transform_points
from ..sim.scene import SceneLayout, SimScene, build_spec, compile_scene
from ..robots.xarm7 import RobotModel

PREFIX = "robot/"


@dataclass
class ArmScene:
    """A compiled scene with the robot in it and the indices the planner needs.

    Attributes:
        scene: the compiled scene (robot included).
        robot: the robot description.
        T_wb: ``(4, 4)`` robot base pose in the world.
        qadr: ``(7,)`` qpos addresses of the arm joints.
        dofadr: ``(7,)`` dof addresses of the arm joints.
        act: ``(7,)`` actuator ids of the arm joints.
        gripper_act: actuator id of the gripper.
        tcp: TCP site id.
        weld: id of the (initially inactive) gripper-object weld, or -1.
    """

    scene: SimScene
    robot: RobotModel
    T_wb: np.ndarray
    qadr: np.ndarray
    dofadr: np.ndarray
    act: np.ndarray
    gripper_act: int
    tcp: int
    weld: int

    @property
    def model(self) -> mujoco.MjModel:
        return self.scene.model

    @property
    def robot_joint_ids(self) -> np.ndarray:
        """``(7,)`` joint ids of the arm joints."""
        m = self.model
        return np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, PREFIX + j) for j in self.robot.arm_joints])

    def name(self, n: str) -> str:
        return PREFIX + n

    def tcp_pose(self, data: mujoco.MjData) -> np.ndarray:
        """``T_wg`` of the TCP site in ``data`` (after kinematics)."""
        return make_T(data.site_xmat[self.tcp].reshape(3, 3), data.site_xpos[self.tcp])

    def arm_geoms(self, fingers: bool = True) -> list[str]:
        """Names of the robot's collision geoms (without the finger bodies' when ``fingers`` is False)."""
        m = self.model
        skip = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, PREFIX + b) for b in self.robot.finger_bodies}
        out = []
        for g in range(m.ngeom):
            n = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
            if not fingers and m.geom_bodyid[g] in skip:
                continue
            if n.startswith(PREFIX) and (m.geom_contype[g] or m.geom_conaffinity[g]):
                out.append(n)
        return out

    def environment_geoms(self, exclude: str | None = "target") -> list[str]:
        """Collision geoms of the table, wall and objects other than ``exclude``."""
        m, sc = self.model, self.scene
        skip = sc.object_ids.get(exclude, -1) if exclude else -1
        out = []
        for g in range(m.ngeom):
            n = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
            sid = sc.geom_object_id[g]
            if n.startswith(PREFIX) or sid == 0 or sid == skip:
                continue
            if m.geom_contype[g] or m.geom_conaffinity[g]:
                out.append(n)
        return out


def default_base_pose(layout: SceneLayout, offset: float = 0.4) -> np.ndarray:
    """Robot base beside the scene at +y, facing -y (the camera at +x sees it side-on).

    The base stands ``offset`` [m] past the largest +y extent of the objects, at the
    mean x of the objects, on the table top.
    """
    ys, xs = [], []
    for o in layout.objects:
        c = (o.T_wo[:3, :3] @ o.asset.bounds.T).T + o.T_wo[:3, 3]
        ys.append(c[:, 1].max())
        xs.append(o.T_wo[0, 3])
    return make_T(rot_z(-np.pi / 2), [float(np.mean(xs)), max(ys) + offset, 0.0])


def _midpoint_bases(layout: SceneLayout, reach: np.ndarray, distance: float = 0.35,
                    keep_out: float = 0.12) -> list[np.ndarray]:
    """Bases ``distance`` [m] to either side of the midpoint of two points to reach, facing it,
    left out where they would stand within ``keep_out`` [m] of an object's footprint."""
    a, b = np.asarray(reach, float)[:2, :2]
    mid, u = (a + b) / 2, b - a
    n = np.array([-u[1], u[0]]) / max(np.linalg.norm(u), 1e-9)
    out = []
    for side in (1, -1):
        p = mid + side * distance * n
        blocked = False
        for o in layout.objects:
            c = transform_points(o.T_wo, o.asset.mesh.vertices)[:, :2]
            if np.all(p > c.min(axis=0) - keep_out) and np.all(p < c.max(axis=0) + keep_out):
                blocked = True
        if not blocked:
            yaw = np.arctan2(*(mid - p)[::-1])
            out.append(make_T(rot_z(yaw), [p[0], p[1], 0.0]))
    return out


def candidate_base_poses(layout: SceneLayout, offsets: tuple = (0.4, 0.25), shifts: tuple = (0.0, 0.15, -0.15),
                         sides: tuple = (1, -1), reach: np.ndarray | None = None) -> list[np.ndarray]:
    """Robot base placements to try, the default (``default_base_pose``) first, then alternating sides.

    With ``reach`` (``(2, 3)`` world points, e.g. the grasp at the start and the goal), bases
    beside their midpoint facing it come right after the default (``_midpoint_bases``).

    On each side (``+1``: +y facing -y, ``-1``: -y facing +y), ``offsets`` [m] past the
    objects' extent on that side and ``shifts`` [m] along x from their mean x.
    """
    ys_lo, ys_hi, xs = [], [], []
    for o in layout.objects:
        c = (o.T_wo[:3, :3] @ o.asset.bounds.T).T + o.T_wo[:3, 3]
        ys_lo.append(c[:, 1].min())
        ys_hi.append(c[:, 1].max())
        xs.append(o.T_wo[0, 3])
    x0 = float(np.mean(xs))
    out = []
    for off in offsets:
        for dx in shifts:
            for side in sides:
                y = max(ys_hi) + off if side > 0 else min(ys_lo) - off
                out.append(make_T(rot_z(-side * np.pi / 2), [x0 + dx, y, 0.0]))
    if reach is not None:
        out[1:1] = _midpoint_bases(layout, reach)
    return out


# Height of joint 2 (the shoulder) above the base [m] and the distance from the shoulder to the
# flange that the fallback xArm7 reaches comfortably (its published reach is 700 mm) [m].
SHOULDER_Z = 0.267
COMFORT_REACH = 0.6
TCP_OFFSET = 0.172  # TCP past the flange along the approach axis [m]


def grasp_base_poses(layout: SceneLayout, T_wg: np.ndarray, n: int = 3, radii: tuple = (0.3, 0.4, 0.5, 0.6),
                     n_bearings: int = 24, keep_out: float = 0.12) -> list[np.ndarray]:
    """Base placements for a grasp, best first, from the TCP poses it must reach.

    Candidates stand on circles around the midpoint of the flange points (TCP backed
    off along the approach axis), facing it. A candidate is kept when every flange
    point is within ``COMFORT_REACH`` of its shoulder, it is ``keep_out`` [m] clear of
    every object's footprint and in front of the wall; candidates are ranked by the
    farthest flange distance plus a penalty where the gripper approaches towards the
    base (the arm would have to reach around its own wrist).

    Args:
        layout: the scene.
        T_wg: ``(P, 4, 4)`` TCP poses to reach (the grasp at the start, the goal).
        n: how many to return.
        radii: circle radii [m].
        n_bearings: candidates per circle.
        keep_out: clearance from object footprints [m].
    """
    T_wg = np.asarray(T_wg, float)
    flange = T_wg[:, :3, 3] - TCP_OFFSET * T_wg[:, :3, 2]
    approach = T_wg[:, :2, 2]
    mid = flange[:, :2].mean(axis=0)
    boxes = []
    for o in layout.objects:
        c = transform_points(o.T_wo, o.asset.mesh.vertices)[:, :2]
        boxes.append((c.min(axis=0) - keep_out, c.max(axis=0) + keep_out))
    wall_x = layout.wall.x + keep_out if layout.wall is not None else -np.inf
    scored = []
    for r in radii:
        for th in np.linspace(0, 2 * np.pi, n_bearings, endpoint=False):
            p = mid + r * np.array([np.cos(th), np.sin(th)])
            if p[0] < wall_x or any(np.all(p > lo) and np.all(p < hi) for lo, hi in boxes):
                continue
            shoulder = np.array([p[0], p[1], SHOULDER_Z])
            dist = np.linalg.norm(flange - shoulder, axis=1)
            if dist.max() > COMFORT_REACH:
                continue
            u = flange[:, :2] - p
            u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-9)
            towards = np.maximum(0.0, -np.einsum("ij,ij->i", approach, u))
            scored.append((dist.max() + 0.3 * towards.sum(), p))
    scored.sort(key=lambda x: x[0])
    out = []
    for _, p in scored[:n]:
        yaw = np.arctan2(*(mid - p)[::-1])
        out.append(make_T(rot_z(yaw), [p[0], p[1], 0.0]))
    return out


# Time constant [s] and damping ratio of the grasp weld. MuJoCo's default (0.02 s) let a held
# 80 g clothes hanger sag 3 mm / 1 deg in the hand while carried and give way 18 mm / 7 deg when
# it brushed the hook and the wall on hanger-0, so that it was released beside the hook and fell;
# two physics steps (the stiffest MuJoCo keeps stable) hold it like a firm grasp.
WELD_SOLREF = (0.004, 1.0)


def build_arm_scene(
    layout: SceneLayout, robot: RobotModel, T_wb: np.ndarray | None = None, weld_target: str | None = "target",
    weld_solref: tuple[float, float] = WELD_SOLREF,
) -> ArmScene:
    """Compiles ``layout`` with ``robot`` attached at ``T_wb`` (default ``default_base_pose``).

    With ``weld_target`` an inactive weld (``weld_solref``: time constant [s], damping ratio)
    between the robot's last link and that object is added; ``replay`` activates it while the
    gripper holds the object.
    """
    T_wb = default_base_pose(layout) if T_wb is None else np.asarray(T_wb, float)
    spec = build_spec(layout)
    frame = spec.worldbody.add_frame(pos=T_wb[:3, 3].tolist(), quat=quat_wxyz_from_R(T_wb[:3, :3]).tolist())
    spec.attach(robot.spec(), prefix=PREFIX, frame=frame)
    weld = -1
    if weld_target is not None:
        spec.add_equality(
            name="grasp_weld", type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
            name1=PREFIX + "link7", name2=weld_target, active=False, solref=list(weld_solref),
        )
    sc = compile_scene(layout, spec)
    m = sc.model
    jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, PREFIX + j) for j in robot.arm_joints]
    aid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, PREFIX + a) for a in robot.arm_actuators]
    if min(jid) < 0 or min(aid) < 0:
        raise SimulationError(f"robot joints/actuators missing after attaching {robot.xml_path}")
    if weld_target is not None:
        weld = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, "grasp_weld")
    arm = ArmScene(
        sc, robot, T_wb, m.jnt_qposadr[jid].astype(int), m.jnt_dofadr[jid].astype(int), np.array(aid),
        mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, PREFIX + robot.gripper_actuator),
        mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, PREFIX + robot.tcp_site), weld,
    )
    set_arm(arm, sc.data, robot.home, robot.gripper_open)
    return arm


def set_arm(arm: ArmScene, data: mujoco.MjData, q: np.ndarray, gripper_ctrl: float | None = None) -> None:
    """Sets the arm joints (and their position targets) to ``q`` and runs ``mj_forward``."""
    data.qpos[arm.qadr] = q
    data.qvel[arm.dofadr] = 0.0
    data.ctrl[arm.act] = q
    if gripper_ctrl is not None:
        data.ctrl[arm.gripper_act] = gripper_ctrl
    mujoco.mj_forward(arm.model, data)


# ----------------------------------------------------------------------------- IK


@dataclass(frozen=True)
class IKSettings:
    """Differential-IK knobs.

    Attributes:
        pos_tol: position tolerance [m].
        rot_tol_deg: orientation tolerance [deg].
        max_iters: QP iterations per waypoint before reporting failure.
        dt: integration step of each QP velocity [s] (the tasks' errors are removed in one step at gain 1).
        damping: QP Levenberg-Marquardt damping.
        posture_cost: weight pulling the null space towards the seed posture.
        min_distance: closest allowed distance between arm links and environment [m] (the replayed arm lags
            its reference by a few mm: at 3 mm link4 rested on the mug tree while grasping on mug-0).
        detection_distance: distance at which collision avoidance becomes active [m].
        collision: use the collision-avoidance limit.
        finger_min_distance: closest allowed distance between the fingers and the environment [m]. The
            grasp sampler keeps the open fingers only 1 mm clear of the anchor at the goal, so with the
            arm's ``min_distance`` the insertion would stall short of its tolerance.
        finger_collision: include the fingers in the collision limit (``IKSolver.set_opening`` places them at
            the grasp width; left closed, they sat inside the held object next to the anchor and the
            insertion IK stalled 2-9 mm short of the path on the goal benchmark).
        solver: QP solver name (qpsolvers).
    """

    pos_tol: float = 1e-3
    rot_tol_deg: float = 1.0
    max_iters: int = 150
    dt: float = 0.2
    damping: float = 1e-4
    posture_cost: float = 1e-3
    min_distance: float = 0.005
    detection_distance: float = 0.03
    collision: bool = True
    finger_min_distance: float = 0.0
    finger_collision: bool = True
    solver: str = "daqp"


@dataclass
class IKResult:
    """One IK solve: ``ok`` when within tolerance; ``q`` is the last iterate either way."""

    ok: bool
    q: np.ndarray
    pos_err: float
    rot_err_deg: float
    iters: int
    reason: str = ""


def pose_errors(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """Position [m] and rotation [deg] distance between two poses."""
    dp = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    dr = float(np.degrees(Rotation.from_matrix(T_a[:3, :3].T @ T_b[:3, :3]).magnitude()))
    return dp, dr


class IKSolver:
    """mink IK for the TCP of an ``ArmScene``; only the arm joints move."""

    def __init__(self, arm: ArmScene, settings: IKSettings = IKSettings(), exclude: str | None = "target"):
        self.arm, self.st = arm, settings
        m = arm.model
        self.config = mink.Configuration(m)
        self.task = mink.FrameTask(PREFIX + arm.robot.tcp_site, "site", position_cost=1.0, orientation_cost=0.5,
                                   lm_damping=1e-3)
        self.posture = mink.PostureTask(m, cost=settings.posture_cost)
        self.limits: list = [mink.ConfigurationLimit(m)]
        if settings.collision:
            env = arm.environment_geoms(exclude)
            if env:
                links = arm.arm_geoms(fingers=False)
                fingers = sorted(set(arm.arm_geoms()) - set(links)) if settings.finger_collision else []
                for geoms, dmin in ((links, settings.min_distance), (fingers, settings.finger_min_distance)):
                    if geoms:
                        self.limits.append(mink.CollisionAvoidanceLimit(
                            m, [(geoms, env)], minimum_distance_from_collisions=dmin,
                            collision_detection_distance=settings.detection_distance,
                        ))
        self.frozen = np.ones(m.nv, bool)
        self.frozen[arm.dofadr] = False
        self.q_full = arm.scene.data.qpos.copy()
        # Everything but the arm is held still inside the QP: zeroing those velocities afterwards would
        # let the collision limit be met by moving the fingers or the objects instead of the arm.
        self.constraints = [mink.DofFreezingTask(m, dof_indices=np.flatnonzero(self.frozen).tolist())]

    def set_opening(self, opening: float) -> None:
        """Holds the fingers ``opening`` [m] apart in the IK model (their collision geometry moves with it)."""
        m = self.arm.model
        for j in ("left_finger_joint", "right_finger_joint"):
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, PREFIX + j)
            if jid >= 0:
                self.q_full[m.jnt_qposadr[jid]] = opening / 2

    def solve(self, T_wg: np.ndarray, q_seed: np.ndarray, pos_tol: float | None = None,
              rot_tol_deg: float | None = None) -> IKResult:
        """Moves the arm from ``q_seed`` until the TCP is at ``T_wg`` or the iterations run out.

        The iteration always aims for the settings' tolerances; ``pos_tol`` [m] / ``rot_tol_deg``
        [deg], when looser, are what is accepted if it stalls or runs out of iterations short of them.
        """
        st, arm = self.st, self.arm
        pos_tol_ok = st.pos_tol if pos_tol is None else max(pos_tol, st.pos_tol)
        rot_tol_ok = st.rot_tol_deg if rot_tol_deg is None else max(rot_tol_deg, st.rot_tol_deg)
        pos_tol, rot_tol = st.pos_tol, st.rot_tol_deg
        q = self.q_full.copy()
        q[arm.qadr] = q_seed
        self.config.update(q)
        self.task.set_target(mink.SE3.from_matrix(np.asarray(T_wg, float)))
        self.posture.set_target(q)
        dp = dr = np.inf
        for it in range(st.max_iters + 1):
            T = self.config.get_transform_frame_to_world(PREFIX + arm.robot.tcp_site, "site").as_matrix()
            dp, dr = pose_errors(T, T_wg)
            if dp <= pos_tol and dr <= rot_tol:
                return IKResult(True, self.config.q[arm.qadr].copy(), dp, dr, it)
            if it == st.max_iters:
                break
            try:
                v = mink.solve_ik(self.config, [self.task, self.posture], st.dt, st.solver, damping=st.damping,
                                  limits=self.limits, constraints=self.constraints)
            except mink.NoSolutionFound as e:  # infeasible QP (e.g. started inside the collision margin)
                return IKResult(False, self.config.q[arm.qadr].copy(), dp, dr, it, f"QP failed: {e}")
            v[self.frozen] = 0.0
            if np.linalg.norm(v) * st.dt < 1e-7:
                break  # stalled: at a joint or collision limit, or out of reach
            self.config.integrate_inplace(v, st.dt)
        if dp <= pos_tol_ok and dr <= rot_tol_ok:
            return IKResult(True, self.config.q[arm.qadr].copy(), dp, dr, it)
        return IKResult(False, self.config.q[arm.qadr].copy(), dp, dr, it,
                        f"not reached: {dp * 1e3:.1f} mm / {dr:.1f} deg off after {it} iterations")


# ----------------------------------------------------------------------------- plan


@dataclass(frozen=True)
class PlanSettings:
    """Pick-and-place geometry.

    Attributes:
        pregrasp: stand-off along the TCP approach axis before grasping [m].
        lift: straight lift of the grasped object before carrying [m].
        retreat: withdrawal along the approach axis after release [m].
        step: spacing of Cartesian waypoints [m].
        step_rot_deg: angular spacing of Cartesian waypoints [deg].
        open_margin: jaw opening beyond the grasp width while approaching [m].
        squeeze: jaw command below the grasp width while holding [m] (the pads press with the actuator's
            stiffness times half of it instead of driving to fully closed against the held object).
        hover_z: height of the hover pose above the pre-grasp that the arm reaches first [m].
        carry_clearance: the carried object passes this far above the fixed objects [m].
        over_the_top: carry over the fixed objects (``carry_clearance``) rather than straight.
        via_tries: random via configurations tried when a free joint-space segment collides, before
            going over the top.
        follow_clearance: the arm follows the insertion path from the goal back at least until the object is
            this far from the anchor, table and wall [m]; where the IK cannot follow it further the rest
            of the path is left to the free carry (the object is clear of the constraint there).
        free_pos_tol: IK position tolerance in free space (pre-grasp, carry, retreat) [m]; grasping,
            lifting and insertion use ``ik.pos_tol``.
        free_rot_tol_deg: IK rotation tolerance in free space [deg].
        insert_pos_tol: IK position tolerance accepted along the insertion path and at the goal when the
            iteration stalls short of ``ik.pos_tol`` (e.g. at the fingers' collision limit) [m].
        insert_rot_tol_deg: the same for rotation [deg].
        grasp_postures: distinct arm configurations at the grasp tried for the pick (approach, lift and the
            free segments) before the plan fails.
        ik: IK settings.
    """

    pregrasp: float = 0.08
    lift: float = 0.08
    retreat: float = 0.08
    step: float = 0.01
    step_rot_deg: float = 5.0
    open_margin: float = 0.02
    squeeze: float = 0.006
    hover_z: float = 0.3
    carry_clearance: float = 0.04
    over_the_top: bool = True
    via_tries: int = 60
    follow_clearance: float = 0.02
    free_pos_tol: float = 0.03
    free_rot_tol_deg: float = 10.0
    insert_pos_tol: float = 0.003
    insert_rot_tol_deg: float = 2.0
    grasp_postures: int = 3
    ik: IKSettings = field(default_factory=IKSettings)


PHASES = ("home", "pregrasp", "approach", "close", "lift", "carry", "insert", "release", "retreat")
FREE_PHASES = ("pregrasp", "carry", "retreat")


@dataclass
class ArmPlan:
    """Result of ``plan_pick_and_place``.

    Attributes:
        ok: every waypoint was solved within tolerance.
        reason: why not (names the failing waypoint and phase), else ``""``.
        q: ``(N, 7)`` joint waypoints [rad] (the solved prefix when not ok).
        T_wg: ``(N, 4, 4)`` the TCP targets.
        gripper: ``(N,)`` gripper control held while moving to / dwelling at each waypoint.
        phase: ``(N,)`` index into ``PHASES``.
        grasp_index: waypoint at which the gripper closes.
        release_index: waypoint at which it opens.
        ik_seconds: ``(N,)`` solve time per waypoint [s].
        pos_err: ``(N,)`` residual position error [m].
        rot_err_deg: ``(N,)`` residual rotation error [deg].
    """

    ok: bool
    reason: str
    q: np.ndarray
    T_wg: np.ndarray
    gripper: np.ndarray
    phase: np.ndarray
    grasp_index: int
    release_index: int
    ik_seconds: np.ndarray
    pos_err: np.ndarray
    rot_err_deg: np.ndarray


def _interp(T0: np.ndarray, T1: np.ndarray, step: float, step_rot_deg: float) -> list[np.ndarray]:
    """Poses from ``T0`` (excluded) to ``T1`` (included), linear in position, slerp in rotation."""
    dp, dr = pose_errors(T0, T1)
    n = max(1, int(np.ceil(max(dp / step, dr / step_rot_deg))))
    sl = Slerp([0, 1], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))
    out = []
    for s in np.linspace(0, 1, n + 1)[1:]:
        out.append(make_T(sl([s]).as_matrix()[0], (1 - s) * T0[:3, 3] + s * T1[:3, 3]))
    return out


def _resample(poses: np.ndarray, step: float, step_rot_deg: float) -> list[np.ndarray]:
    """Keeps path poses so that consecutive kept poses are about ``step`` apart (last always kept)."""
    out, last = [], poses[0]
    for T in poses[1:-1]:
        dp, dr = pose_errors(last, T)
        if dp >= step or dr >= step_rot_deg:
            out.append(T)
            last = T
    out.append(poses[-1])
    return out


def cartesian_targets(
    T_wo_start: np.ndarray, insertion: np.ndarray, T_og: np.ndarray, settings: PlanSettings = PlanSettings(),
    carry_z: float | None = None,
) -> tuple[list[np.ndarray], list[int]]:
    """TCP targets and their phases for the whole pick-and-place (home excluded).

    With ``carry_z`` [m] the carry goes over the top: up to that TCP height, across, and
    down to the start of the insertion, instead of straight from the lift pose.
    """
    st = settings
    back = make_T(t=[0, 0, -st.pregrasp])
    T_grasp = T_wo_start @ T_og
    T_pre = T_grasp @ back
    T_lift = make_T(t=[0, 0, st.lift]) @ T_grasp
    T_in0 = insertion[0] @ T_og
    T_goal = insertion[-1] @ T_og
    T_ret = T_goal @ make_T(t=[0, 0, -st.retreat])
    # From home the arm first goes to a hover pose above the pre-grasp, so that the
    # differential IK is not dragged through the anchor on the way.
    T_hover = T_pre.copy()
    T_hover[2, 3] = max(T_pre[2, 3], st.hover_z)
    tg: list[np.ndarray] = [T_hover] if T_hover[2, 3] > T_pre[2, 3] + 1e-6 else []
    tg += _interp(T_hover, T_pre, 4 * st.step, 4 * st.step_rot_deg) if tg else [T_pre]
    ph = [PHASES.index("pregrasp")] * len(tg)

    def add(poses, name):
        tg.extend(poses)
        ph.extend([PHASES.index(name)] * len(poses))

    add(_interp(T_pre, T_grasp, st.step, st.step_rot_deg), "approach")
    add([T_grasp], "close")
    add(_interp(T_grasp, T_lift, st.step, st.step_rot_deg), "lift")
    if carry_z is not None and carry_z > max(T_lift[2, 3], T_in0[2, 3]):
        T_up, T_over = T_lift.copy(), T_in0.copy()
        T_up[2, 3] = T_over[2, 3] = carry_z
        legs = [T_lift, T_up, T_over, T_in0]
    else:
        legs = [T_lift, T_in0]
    for Ta, Tb in itertools.pairwise(legs):
        add(_interp(Ta, Tb, st.step, st.step_rot_deg), "carry")
    if len(insertion) > 1:
        add(_resample(np.stack([T @ T_og for T in insertion]), st.step, st.step_rot_deg), "insert")
    add([T_goal], "release")
    add(_interp(T_goal, T_ret, st.step, st.step_rot_deg), "retreat")
    return tg, ph


def over_the_top_height(arm: ArmScene, T_wo: np.ndarray, T_og: np.ndarray, target: str, clearance: float) -> float:
    """TCP height [m] at which the held ``target`` (grasped by ``T_og``, oriented as in ``T_wo``)
    clears the top of every fixed object by ``clearance`` [m]."""
    objs = {o.name: o for o in arm.scene.layout.objects}
    tops = [transform_points(o.T_wo, o.asset.mesh.vertices)[:, 2].max() for o in objs.values() if o.fixed]
    if not tops:
        return -np.inf
    low = transform_points(T_wo, objs[target].asset.mesh.vertices)[:, 2].min() - (T_wo @ T_og)[2, 3]
    return float(max(tops) + clearance - low)


class ArmCollisionChecker:
    """Kinematic collision queries of arm configurations (no dynamics).

    The robot's geoms (and, while holding, the carried object placed at
    ``T_wg(q) @ inv(T_og)``) are checked against the table, wall and fixed objects
    with ``mj_collision``; contacts deeper than ``tolerance`` [m] are collisions.
    """

    def __init__(self, arm: ArmScene, target: str = "target", tolerance: float = 0.002):
        m = arm.model
        self.arm, self.m, self.d, self.tol = arm, m, mujoco.MjData(m), tolerance
        self.T_rest: np.ndarray | None = None
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or "" for b in range(m.nbody)]
        robot_body = np.array([n.startswith(PREFIX) for n in names])
        self.is_robot = robot_body[m.geom_bodyid]
        sc = arm.scene
        self.is_target = sc.geom_object_id == sc.object_ids.get(target, -1)
        self.is_env = ~self.is_robot & ~self.is_target
        self.bid = sc.body_id(target)
        self.qadr = int(m.jnt_qposadr[m.body_jntadr[self.bid]])
        self.d.qpos[:] = arm.scene.data.qpos

    def object_clearance(self, T_wo: np.ndarray, cap: float = 0.1) -> float:
        """Smallest distance [m] (capped at ``cap``) between the object at ``T_wo`` and the environment."""
        m, d = self.m, self.d
        self.place_object(T_wo)
        mujoco.mj_kinematics(m, d)
        col = (m.geom_contype | m.geom_conaffinity) > 0
        best = cap
        for g in np.flatnonzero(self.is_target & col):
            for e in np.flatnonzero(self.is_env & col):
                best = min(best, mujoco.mj_geomDistance(m, d, int(g), int(e), cap, None))
        return float(best)

    def place_object(self, T_wo: np.ndarray) -> None:
        self.d.qpos[self.qadr:self.qadr + 3] = T_wo[:3, 3]
        self.d.qpos[self.qadr + 3:self.qadr + 7] = quat_wxyz_from_R(T_wo[:3, :3])

    def rest_object(self, T_wo: np.ndarray) -> None:
        """Places the object at ``T_wo`` (its start pose), where it is an obstacle while not held."""
        self.T_rest = np.asarray(T_wo, float).copy()
        self.place_object(self.T_rest)

    def collides(self, q: np.ndarray, T_og: np.ndarray | None = None) -> bool:
        """Whether configuration ``q`` collides; with ``T_og`` the object is held at that grasp, else it
        lies at the pose given to ``rest_object`` (if any) and the robot must not touch it either."""
        d, m = self.d, self.m
        d.qpos[self.arm.qadr] = q
        rest = T_og is None and self.T_rest is not None
        if T_og is not None:
            mujoco.mj_kinematics(m, d)
            self.place_object(self.arm.tcp_pose(d) @ np.linalg.inv(T_og))
        elif rest:
            self.place_object(self.T_rest)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        if d.ncon == 0:
            return False
        c = d.contact[: d.ncon]
        g1, g2, deep = c.geom1, c.geom2, c.dist < -self.tol
        robot_env = (self.is_robot[g1] & self.is_env[g2]) | (self.is_robot[g2] & self.is_env[g1])
        bad = robot_env
        if T_og is not None:
            bad = bad | (self.is_target[g1] & self.is_env[g2]) | (self.is_target[g2] & self.is_env[g1])
        elif rest:
            # On the way to the pre-grasp the arm must not sweep through the object it is about to grasp
            # (wine2-3: the bottle was knocked over before the jaws closed).
            bad = bad | (self.is_robot[g1] & self.is_target[g2]) | (self.is_robot[g2] & self.is_target[g1])
        return bool(np.any(deep & bad))

    def segment_collides(self, qa: np.ndarray, qb: np.ndarray, T_og: np.ndarray | None = None,
                         max_step: float = 0.02) -> bool:
        """Whether the straight joint-space segment ``qa -> qb`` collides (sampled every ``max_step`` [rad])."""
        n = max(1, int(np.ceil(np.abs(qb - qa).max() / max_step)))
        return any(self.collides(qa + s * (qb - qa), T_og) for s in np.linspace(0, 1, n + 1)[1:])


def joint_segment(qa: np.ndarray, qb: np.ndarray, max_step: float) -> list[np.ndarray]:
    """Joint configurations from ``qa`` (excluded) to ``qb`` (included), at most ``max_step`` [rad] apart."""
    n = max(1, int(np.ceil(np.abs(qb - qa).max() / max_step)))
    return [qa + s * (qb - qa) for s in np.linspace(0, 1, n + 1)[1:]]


def ik_seeds(arm: ArmScene, T_wg: np.ndarray, extra: list[np.ndarray] = ()) -> list[np.ndarray]:
    """IK seeds for a far target: the ``extra`` ones, then the home posture turned to face the
    target (joint 1 at the target's bearing from the base), with the elbow more and less bent."""
    p_b = transform_points(np.linalg.inv(arm.T_wb), T_wg[:3, 3][None])[0]
    yaw = float(np.arctan2(p_b[1], p_b[0]))
    home = arm.robot.home
    out = [np.asarray(q, float) for q in extra]
    for d2, d4 in ((0.0, 0.0), (0.35, 0.35), (-0.2, -0.3), (0.6, 0.9)):
        q = home.copy()
        q[0] = yaw
        q[1] += d2
        q[3] += d4
        out.append(q)
    out.append(home.copy())
    return out


def start_posture(arm: ArmScene, T_wo_start: np.ndarray, target: str = "target",
                  yaws_deg: tuple = (0.0, 45.0, -45.0, 90.0, -90.0, 135.0, -135.0, 180.0)) -> np.ndarray | None:
    """``(7,)`` the robot's home posture turned about joint 1 by the first of ``yaws_deg`` [deg] at which
    it is collision-free (``ArmCollisionChecker``, the object resting at ``T_wo_start``), or ``None``.

    Around a wine rack every base that reaches the goal has the home posture's gripper inside the rack
    (wine2-3: 3 cm deep), and an arm that starts there stays jammed for the whole replay.
    """
    check = ArmCollisionChecker(arm, target)
    check.rest_object(T_wo_start)
    lo, hi = arm.model.jnt_range[arm.robot_joint_ids[0]]
    for yaw in yaws_deg:
        q = arm.robot.home.copy()
        q[0] += np.radians(yaw)
        if lo <= q[0] <= hi and not check.collides(q):
            return q
    return None


def _goal_seeds(arm: ArmScene, ik: "IKSolver", T_wg: np.ndarray, tol) -> Iterator[np.ndarray]:
    """``ik_seeds`` for ``T_wg``, then, for a solver with the collision limit, the configurations that the IK
    without it reaches from each of them: from a seed whose straight way to a high goal by a wall (hanger-2,
    hanger-3) runs into the wall or the anchor, the limit stalls the IK at the first contact, whereas the
    posture it then starts from is already on the far side."""
    seeds = ik_seeds(arm, T_wg)
    yield from seeds
    if not ik.st.collision:
        return
    free = IKSolver(arm, replace(ik.st, collision=False), exclude=None)
    free.q_full[:] = ik.q_full
    for s in seeds:
        r = free.solve(T_wg, s, *tol)
        if r.ok:
            yield r.q


def _solve_any(ik: "IKSolver", T: np.ndarray, seeds: list[np.ndarray], check: ArmCollisionChecker | None = None,
               T_og: np.ndarray | None = None, pos_tol: float | None = None, rot_tol: float | None = None) -> IKResult:
    """The first seed whose IK reaches ``T`` (and, with ``check``, ends collision-free); else the closest try."""
    best = None
    for s in seeds:
        r = ik.solve(T, s, pos_tol, rot_tol)
        if r.ok and check is not None and check.collides(r.q, T_og):
            r = IKResult(False, r.q, r.pos_err, r.rot_err_deg, r.iters, "solution in collision")
        if r.ok:
            return r
        if best is None or r.pos_err < best.pos_err:
            best = r
    return best


def _chain(ik: "IKSolver", q0: np.ndarray, targets: list[np.ndarray], tol=(None, None)) -> tuple[list, str]:
    """Chain-seeded IK along ``targets`` from ``q0``: ``([IKResult...], reason)`` (reason empty when all solved)."""
    out, q = [], q0
    for i, T in enumerate(targets):
        r = ik.solve(T, q, *tol)
        if not r.ok:
            return out, f"at step {i + 1} of {len(targets)}: {r.reason}"
        out.append(r)
        q = r.q
    return out, ""


def plan_pick_and_place(
    arm: ArmScene, T_wo_start: np.ndarray, insertion: np.ndarray, T_og: np.ndarray, grasp_width: float,
    settings: PlanSettings = PlanSettings(), q_home: np.ndarray | None = None, target: str = "target",
    T_og_place: np.ndarray | None = None, pick_from: ArmPlan | None = None,
) -> ArmPlan:
    """Joint waypoints that pick ``target`` at ``T_wo_start`` with grasp ``T_og`` and carry it along ``insertion``.

    The constrained parts are solved first, each from its key configuration: the goal
    (IK from several seeds, ``ik_seeds``), then the insertion path backwards from it and
    the retreat forwards (chain-seeded Cartesian waypoints ``step`` apart); the grasp
    (seeded by the insertion start and ``ik_seeds``), the approach backwards from it and
    the lift forwards. The free parts (home -> pre-grasp, lift -> insertion start) are
    straight joint-space segments when they are collision-free (``ArmCollisionChecker``,
    the held object included), else they pass over the top: up to ``carry_clearance``
    above the fixed objects, across, and down.

    Args:
        arm: the scene with the robot.
        T_wo_start: ``(4, 4)`` the object's start pose.
        insertion: ``(K, 4, 4)`` object poses from free space into the goal (``insertion[-1]`` is the goal).
        T_og: ``(4, 4)`` gripper TCP pose in the object frame.
        grasp_width: object width between the jaws [m].
        settings: plan geometry and IK settings.
        q_home: start configuration (default the robot's home).
        target: the grasped object's name (left out of collision avoidance).
        T_og_place: ``(4, 4)`` TCP in the object frame used from the carry on (default ``T_og``): the
            in-hand pose measured after the lift, when the closing jaws moved the object in the hand.
        pick_from: an earlier plan whose waypoints up to the end of its lift are reused verbatim (the
            same pick), so that only the carry, insertion, release and retreat are solved again.

    Returns:
        An ``ArmPlan``; on an IK failure ``ok`` is False and ``reason`` names the phase.
    """
    st, robot = settings, arm.robot
    T_og_pick = np.asarray(T_og, float)
    T_og = T_og_pick if T_og_place is None else np.asarray(T_og_place, float)
    q0 = robot.home if q_home is None else np.asarray(q_home, float)
    insertion = np.asarray(insertion, float)
    ik = IKSolver(arm, st.ik, exclude=target)
    # The pads as open as while approaching: the held pads are pushed about that far apart by the
    # object's other faces in the replay, and it is the opening the grasp sampler kept clear of the anchor.
    ik.set_opening(min(robot.stroke, grasp_width + st.open_margin))
    check = ArmCollisionChecker(arm, target)
    check.rest_object(T_wo_start)
    d = mujoco.MjData(arm.model)
    set_arm(arm, d, q0)
    T_home = arm.tcp_pose(d)

    def fk(q):
        d.qpos[arm.qadr] = q
        mujoco.mj_kinematics(arm.model, d)
        return arm.tcp_pose(d)

    wps: list[tuple[np.ndarray, np.ndarray, int, float, float, float]] = []  # q, T, phase, secs, pe, re

    def fail(phase: str, why: str) -> ArmPlan:
        return _plan_from(wps, q0, T_home, robot, st, grasp_width, f"IK failed ({phase}): {why}")

    t = time.perf_counter()
    # 1. goal, insertion (backwards) and retreat (forwards)
    T_goal = insertion[-1] @ T_og
    tight = (st.insert_pos_tol, st.insert_rot_tol_deg)
    ins_T = _resample(np.stack([T @ T_og for T in insertion]), st.step, st.step_rot_deg)[:-1] \
        if len(insertion) > 1 else []
    # Each seed's goal configuration is followed back along the insertion in turn (the first one that
    # reaches the goal used to be the only one tried). On wine2-1 every seed stalls at the same place,
    # 5 mm short where the escape path's wobble brings the neck grasp 5 mm lower and link 6 meets the
    # table; there the path, not the posture, is what blocks.
    first_fail = ""
    ins_r = None
    for seed in _goal_seeds(arm, ik, T_goal, tight):
        r_goal = ik.solve(T_goal, seed, *tight)
        if not r_goal.ok:
            first_fail = first_fail or f"goal: {r_goal.reason}"
            continue
        back, why = _chain(ik, r_goal.q, ins_T[::-1], tight)
        if why:
            # Following stopped at ins_T[-1 - len(back)]; the free carry may take over at the last
            # followed pose if the object is clear of everything there.
            T_last = (ins_T[-len(back)] if back else T_goal) @ np.linalg.inv(T_og)
            clear = check.object_clearance(T_last, st.follow_clearance)
            if clear < st.follow_clearance:
                first_fail = first_fail or f"{why} (object {clear * 1e3:.1f} mm from the environment there)"
                continue
        ins_r = back[::-1] + [r_goal]
        break
    if ins_r is None:
        return fail("insert", first_fail)
    T_ret = T_goal @ make_T(t=[0, 0, -st.retreat])
    ret_T = _interp(T_goal, T_ret, st.step, st.step_rot_deg)
    ret_r, why = _chain(ik, r_goal.q, ret_T, (st.free_pos_tol, st.free_rot_tol_deg))
    if why:
        return fail("retreat", why)
    if pick_from is not None:
        return _replan_place(pick_from, wps, ins_r, ret_r, r_goal, ik, check, fk, arm, insertion, T_og, target,
                             st, q0, T_home, robot, grasp_width)
    # 2. grasp, approach (backwards) and lift (forwards)
    T_grasp = T_wo_start @ T_og_pick
    T_pre = T_grasp @ make_T(t=[0, 0, -st.pregrasp])
    T_lift = make_T(t=[0, 0, st.lift]) @ T_grasp
    z_over = over_the_top_height(arm, insertion[0], T_og, target, st.carry_clearance)
    # Grasp postures (from the insertion start's configuration and ``ik_seeds``) are tried in turn until
    # the approach, lift and both free segments are solved from one: the first posture that reaches the
    # grasp used to be the only one, and with another insertion path (``held_gripper_path``) the elbow it
    # gives met the table on the approach (wine2-3) or had no way over the top from home (scissor-0).
    pick_fail, tried, picked = "", [], False
    for seed in ik_seeds(arm, T_grasp, [ins_r[0].q]):
        if len(tried) >= st.grasp_postures:
            break
        r_grasp = ik.solve(T_grasp, seed, *tight)
        if not r_grasp.ok:
            pick_fail = pick_fail or f"(approach): grasp: {r_grasp.reason}"
            continue
        if any(np.abs(r_grasp.q - q).max() < 0.05 for q in tried):
            continue
        tried.append(r_grasp.q)
        app_T = _interp(T_grasp, T_pre, st.step, st.step_rot_deg)
        app_back, why = _chain(ik, r_grasp.q, app_T, tight)
        if why:
            pick_fail = pick_fail or f"(approach): {why}"
            continue
        lift_T = _interp(T_grasp, T_lift, st.step, st.step_rot_deg)
        lift_r, why = _chain(ik, r_grasp.q, lift_T, tight)
        if why:
            pick_fail = pick_fail or f"(lift): {why}"
            continue
        # 3. free segments
        q_pre = app_back[-1].q if app_back else r_grasp.q
        to_pre, why = _free_path(ik, check, fk, q0, q_pre, None,
                                 _over_heights(max(z_over, st.hover_z), fk(q0)[2, 3], fk(q_pre)[2, 3],
                                               clearance=st.carry_clearance), st)
        if why:
            pick_fail = pick_fail or f"(pregrasp): {why}"
            continue
        q_lift = lift_r[-1].q if lift_r else r_grasp.q
        carry, why = _free_path(ik, check, fk, q_lift, ins_r[0].q, T_og,
                                _over_heights(z_over, fk(q_lift)[2, 3], fk(ins_r[0].q)[2, 3],
                                              clearance=st.carry_clearance), st)
        if why:
            pick_fail = pick_fail or f"(carry): {why}"
            continue
        picked = True
        break
    if not picked:
        return _plan_from(wps, q0, T_home, robot, st, grasp_width, f"IK failed {pick_fail or '(approach): no seed'}")
    secs = (time.perf_counter() - t) / max(1, len(ins_r) + len(ret_r) + len(app_back) + len(lift_r) + 2)

    def add(qs, phase, results=None):
        for i, q in enumerate(qs):
            r = results[i] if results is not None else None
            wps.append((q, fk(q), PHASES.index(phase), secs, r.pos_err if r else 0.0, r.rot_err_deg if r else 0.0))

    add(to_pre, "pregrasp")
    app = app_back[::-1][1:] + [r_grasp]
    add([r.q for r in app], "approach", app)
    add([r_grasp.q], "close", [r_grasp])
    add([r.q for r in lift_r], "lift", lift_r)
    add(carry, "carry")
    add([r.q for r in ins_r[1:]], "insert", ins_r[1:])
    add([r_goal.q], "release", [r_goal])
    add([r.q for r in ret_r], "retreat", ret_r)
    return _plan_from(wps, q0, T_home, robot, st, grasp_width, "")


def _replan_place(pick: ArmPlan, wps, ins_r, ret_r, r_goal, ik, check, fk, arm, insertion, T_og, target, st,
                  q0, T_home, robot, grasp_width) -> ArmPlan:
    """``plan_pick_and_place``'s tail with the pick (home .. end of lift) taken from ``pick``."""
    lift = np.flatnonzero(pick.phase <= PHASES.index("lift"))
    k_end = int(lift[-1])
    for i in range(1, k_end + 1):
        wps.append((pick.q[i], pick.T_wg[i], int(pick.phase[i]), float(pick.ik_seconds[i]),
                    float(pick.pos_err[i]), float(pick.rot_err_deg[i])))
    z_over = over_the_top_height(arm, insertion[0], T_og, target, st.carry_clearance)
    carry, why = _free_path(ik, check, fk, pick.q[k_end], ins_r[0].q, T_og,
                            _over_heights(z_over, fk(pick.q[k_end])[2, 3], fk(ins_r[0].q)[2, 3],
                                          clearance=st.carry_clearance), st)
    if why:
        return _plan_from(wps, q0, T_home, robot, st, grasp_width, f"IK failed (carry): {why}")
    secs = float(np.mean(pick.ik_seconds))
    for q in carry:
        wps.append((q, fk(q), PHASES.index("carry"), secs, 0.0, 0.0))
    for name, rs in (("insert", ins_r[1:]), ("release", [r_goal]), ("retreat", ret_r)):
        for r in rs:
            wps.append((r.q, fk(r.q), PHASES.index(name), secs, r.pos_err, r.rot_err_deg))
    return _plan_from(wps, q0, T_home, robot, st, grasp_width, "")


def _free_path(ik: "IKSolver", check: ArmCollisionChecker, fk, qa: np.ndarray, qb: np.ndarray,
               T_og: np.ndarray | None, z_over, st: PlanSettings, max_step: float = 0.25):
    """Configurations from ``qa`` (excluded) to ``qb`` (included): straight in joint space when that is
    collision-free, else through a random via configuration, else up to a TCP height, across and down
    (Cartesian, chain-seeded IK).

    Args:
        z_over: TCP height [m] of the path over the top, or several tried in turn (the first over which
            a collision-free path is found is used): the height that clears the fixed objects' tops is
            out of reach when the anchor hangs high on a wall (hanger-2: up to 0.8 m with the hanger held),
            where passing just above the two ends is enough.

    Returns:
        ``(configurations, reason)``; the reason is empty on success.
    """
    if not check.segment_collides(qa, qb, T_og):
        return joint_segment(qa, qb, max_step), ""
    via = _random_via(check, qa, qb, T_og, st.via_tries)
    if via is not None:
        return joint_segment(qa, via, max_step) + joint_segment(via, qb, max_step), ""
    why = "no height to pass over"
    for z in np.atleast_1d(np.asarray(z_over, float)):
        path, why = _over_the_top(ik, check, fk, qa, qb, T_og, float(z), st, max_step)
        if not why:
            return path, ""
    return [], why


def _over_the_top(ik: "IKSolver", check: ArmCollisionChecker, fk, qa: np.ndarray, qb: np.ndarray,
                  T_og: np.ndarray | None, z_over: float, st: PlanSettings, max_step: float):
    """``_free_path``'s path up to TCP height ``z_over`` [m] (at least both ends' heights), across and down."""
    Ta, Tb = fk(qa), fk(qb)
    z = max(z_over, Ta[2, 3], Tb[2, 3])
    Ta_up, Tb_up = Ta.copy(), Tb.copy()
    Ta_up[2, 3] = Tb_up[2, 3] = z
    tol = (st.free_pos_tol, st.free_rot_tol_deg)
    up, why = _chain(ik, qa, _interp(Ta, Ta_up, 4 * st.step, 4 * st.step_rot_deg), tol)
    if why:
        return [], f"up to {z:.2f} m: {why}"
    down_back, why = _chain(ik, qb, _interp(Tb, Tb_up, 4 * st.step, 4 * st.step_rot_deg), tol)
    if why:
        return [], f"down from {z:.2f} m: {why}"
    q_up_a = up[-1].q if up else qa
    q_up_b = down_back[-1].q if down_back else qb
    if check.segment_collides(q_up_a, q_up_b, T_og):
        across, why = _chain(ik, q_up_a, _interp(Ta_up, Tb_up, 4 * st.step, 4 * st.step_rot_deg), tol)
        if why:
            return [], f"across at {z:.2f} m: {why}"
        mid = [r.q for r in across]
        if check.segment_collides(mid[-1], q_up_b, T_og):
            return [], f"no collision-free path over the top at {z:.2f} m"
        mid += joint_segment(mid[-1], q_up_b, max_step)
    else:
        mid = joint_segment(q_up_a, q_up_b, max_step)
    down = [r.q for r in down_back[::-1][1:]] + [qb]
    return [r.q for r in up] + mid + down, ""


def _over_heights(z_over: float, *floors: float, clearance: float) -> list[float]:
    """Heights [m] for ``_free_path``: ``z_over`` first, then ``clearance`` above the highest of ``floors``
    when that is lower."""
    low = max(floors) + clearance
    return [z_over] if low >= z_over else [z_over, low]


def _random_via(check: ArmCollisionChecker, qa: np.ndarray, qb: np.ndarray, T_og: np.ndarray | None,
                tries: int, sigma: float = 0.6, seed: int = 0) -> np.ndarray | None:
    """A configuration near the joint-space midpoint from which both straight segments are
    collision-free (random perturbations of std ``sigma`` [rad], growing), or ``None``."""
    rng = np.random.default_rng(seed)
    m = check.m
    lo, hi = m.jnt_range[check.arm.robot_joint_ids].T
    mid = (qa + qb) / 2
    for k in range(tries):
        q = np.clip(mid + rng.normal(0, sigma * (1 + k / max(tries, 1)), len(qa)), lo, hi)
        if check.collides(q, T_og):
            continue
        if not check.segment_collides(qa, q, T_og) and not check.segment_collides(q, qb, T_og):
            return q
    return None


def _plan_from(wps, q0, T_home, robot, st: PlanSettings, grasp_width: float, reason: str) -> ArmPlan:
    open_ctrl = robot.gripper_ctrl(min(robot.stroke, grasp_width + st.open_margin))
    qs, Ts, ph = [q0], [T_home], [PHASES.index("home")]
    secs, pe, re = [0.0], [0.0], [0.0]
    for q, T, p, s, e1, e2 in wps:
        qs.append(q)
        Ts.append(T)
        ph.append(p)
        secs.append(s)
        pe.append(e1)
        re.append(e2)
    ph_arr = np.array(ph)
    i_close, i_release = PHASES.index("close"), PHASES.index("release")
    gi = int(np.flatnonzero(ph_arr == i_close)[0]) if np.any(ph_arr == i_close) else -1
    ri = int(np.flatnonzero(ph_arr == i_release)[0]) if np.any(ph_arr == i_release) else -1
    grip = np.full(len(qs), open_ctrl)
    if gi >= 0:
        grip[gi:(ri if ri >= 0 else len(qs))] = robot.gripper_ctrl(max(0.0, grasp_width - st.squeeze))
    return ArmPlan(not reason, reason, np.stack(qs), np.stack(Ts), grip, ph_arr, gi, ri,
                   np.array(secs), np.array(pe), np.array(re))
