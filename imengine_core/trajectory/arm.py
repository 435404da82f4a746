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
from dataclasses import dataclass, field

import mink
import mujoco
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ..errors import SimulationError
from ..geometry.se3 import make_T, quat_wxyz_from_R, rot_z, transform_points
from ..sim.scene import SceneLayout, SimScene, build_spec, compile_scene
from .robots import RobotModel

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


def build_arm_scene(
    layout: SceneLayout, robot: RobotModel, T_wb: np.ndarray | None = None, weld_target: str | None = "target",
) -> ArmScene:
    """Compiles ``layout`` with ``robot`` attached at ``T_wb`` (default ``default_base_pose``).

    With ``weld_target`` an inactive weld between the robot's last link and that object
    is added; ``replay`` activates it while the gripper holds the object.
    """
    T_wb = default_base_pose(layout) if T_wb is None else np.asarray(T_wb, float)
    spec = build_spec(layout)
    frame = spec.worldbody.add_frame(pos=T_wb[:3, 3].tolist(), quat=quat_wxyz_from_R(T_wb[:3, :3]).tolist())
    spec.attach(robot.spec(), prefix=PREFIX, frame=frame)
    weld = -1
    if weld_target is not None:
        spec.add_equality(
            name="grasp_weld", type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
            name1=PREFIX + "link7", name2=weld_target, active=False,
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
        min_distance: closest allowed distance between arm and environment [m].
        detection_distance: distance at which collision avoidance becomes active [m].
        collision: use the collision-avoidance limit.
        finger_min_distance: closest allowed distance between the fingers and the environment [m]. The
            grasp sampler keeps the open fingers only 1 mm clear of the anchor at the goal, so with the
            arm's ``min_distance`` the insertion would stall short of its tolerance.
        solver: QP solver name (qpsolvers).
    """

    pos_tol: float = 1e-3
    rot_tol_deg: float = 1.0
    max_iters: int = 150
    dt: float = 0.2
    damping: float = 1e-4
    posture_cost: float = 1e-3
    min_distance: float = 0.003
    detection_distance: float = 0.03
    collision: bool = True
    finger_min_distance: float = 0.0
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
                fingers = sorted(set(arm.arm_geoms()) - set(links))
                for geoms, dmin in ((links, settings.min_distance), (fingers, settings.finger_min_distance)):
                    if geoms:
                        self.limits.append(mink.CollisionAvoidanceLimit(
                            m, [(geoms, env)], minimum_distance_from_collisions=dmin,
                            collision_detection_distance=settings.detection_distance,
                        ))
        self.frozen = np.ones(m.nv, bool)
        self.frozen[arm.dofadr] = False
        self.q_full = arm.scene.data.qpos.copy()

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
                                  limits=self.limits)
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
        hover_z: height of the hover pose above the pre-grasp that the arm reaches first [m].
        carry_clearance: the carried object passes this far above the fixed objects [m].
        over_the_top: carry over the fixed objects (``carry_clearance``) rather than straight.
        free_pos_tol: IK position tolerance in free space (pre-grasp, carry, retreat) [m]; grasping,
            lifting and insertion use ``ik.pos_tol``.
        free_rot_tol_deg: IK rotation tolerance in free space [deg].
        ik: IK settings.
    """

    pregrasp: float = 0.08
    lift: float = 0.08
    retreat: float = 0.08
    step: float = 0.01
    step_rot_deg: float = 5.0
    open_margin: float = 0.02
    hover_z: float = 0.3
    carry_clearance: float = 0.04
    over_the_top: bool = True
    free_pos_tol: float = 0.03
    free_rot_tol_deg: float = 10.0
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


def plan_pick_and_place(
    arm: ArmScene, T_wo_start: np.ndarray, insertion: np.ndarray, T_og: np.ndarray, grasp_width: float,
    settings: PlanSettings = PlanSettings(), q_home: np.ndarray | None = None, target: str = "target",
) -> ArmPlan:
    """Joint waypoints that pick ``target`` at ``T_wo_start`` with grasp ``T_og`` and carry it along ``insertion``.

    Args:
        arm: the scene with the robot.
        T_wo_start: ``(4, 4)`` the object's start pose.
        insertion: ``(K, 4, 4)`` object poses from free space into the goal (``insertion[-1]`` is the goal).
        T_og: ``(4, 4)`` gripper TCP pose in the object frame.
        grasp_width: object width between the jaws [m].
        settings: plan geometry and IK settings.
        q_home: start configuration (default the robot's home).
        target: the grasped object's name (left out of collision avoidance).

    Returns:
        An ``ArmPlan``; on an IK failure ``ok`` is False and ``reason`` names the waypoint.
    """
    robot = arm.robot
    q0 = robot.home if q_home is None else np.asarray(q_home, float)
    insertion = np.asarray(insertion, float)
    z_over = over_the_top_height(arm, insertion[0], T_og, target, settings.carry_clearance) \
        if settings.over_the_top else None
    targets, phases = cartesian_targets(T_wo_start, insertion, T_og, settings, z_over)
    open_ctrl = robot.gripper_ctrl(min(robot.stroke, grasp_width + settings.open_margin))
    closed_ctrl = robot.gripper_closed
    ik = IKSolver(arm, settings.ik, exclude=target)
    d = mujoco.MjData(arm.model)
    set_arm(arm, d, q0)
    T_home = arm.tcp_pose(d)
    qs, Ts, grip, ph, secs, pe, re = [q0], [T_home], [open_ctrl], [0], [0.0], [0.0], [0.0]
    i_close, i_release = PHASES.index("close"), PHASES.index("release")
    holding = False
    q = q0
    reason = ""
    for T, p in zip(targets, phases):
        t0 = time.perf_counter()
        # The release waypoint is the same pose as the last insertion pose; close likewise.
        free = PHASES[p] in FREE_PHASES
        res = ik.solve(T, q, settings.free_pos_tol if free else None, settings.free_rot_tol_deg if free else None)
        dt = time.perf_counter() - t0
        if not res.ok:
            reason = f"IK failed at waypoint {len(qs)} ({PHASES[p]}): {res.reason}"
            break
        q = res.q
        holding = (holding or p == i_close) and p != i_release
        qs.append(q)
        Ts.append(T)
        grip.append(closed_ctrl if holding else open_ctrl)
        ph.append(p)
        secs.append(dt)
        pe.append(res.pos_err)
        re.append(res.rot_err_deg)
    ph_arr = np.array(ph)
    gi = int(np.flatnonzero(ph_arr == i_close)[0]) if np.any(ph_arr == i_close) else -1
    ri = int(np.flatnonzero(ph_arr == i_release)[0]) if np.any(ph_arr == i_release) else -1
    return ArmPlan(not reason, reason, np.stack(qs), np.stack(Ts), np.array(grip), ph_arr, gi, ri,
                   np.array(secs), np.array(pe), np.array(re))
