"""xArm7 with the ShadowHand mounted: arm-hand grasp rollouts (grasp synthesis, stage (d)).

A validated grasp of the floating hand (wrist/palm pose ``T_wr``, joints ``q_pre`` and
``q_post``, ``physics.grasp_search``) becomes an executed arm-hand trajectory:

1. Scene (``build_arm_hand_scene``): the object on the table, the xArm7 (``robots.load_xarm7``)
   at a base pose ``T_wb`` with its parallel gripper removed, and the ShadowHand attached at
   the flange with ``MjSpec.attach``. The hand's mocap wrist is dropped: its root body
   (``hand mount``, the forearm's base) becomes a child of ``link7`` at the fixed mount
   transform ``T_FLANGE_ROOT`` (identity: the forearm's axis is the flange's z axis, its base
   on the flange face, so the palm frame sits 0.29 m past the flange). The two wrist hinges
   stay locked at zero by the hand model's joint equalities (their servos are held at 0).
2. Approach (``hand_approach.plan_hand_approach``): the back-off direction, stand-off distance
   and finger pre-shape are chosen by kinematic sweeps of the floating hand, so that neither
   the translation to the pre-grasp nor the fingers' move to ``q_pre`` touches the object
   (the validated hand sits within millimetres of it, fingers wrapped round a handle).
3. Plan (``plan_arm_hand``): mink differential IK (QP solver daqp) of the palm frame along
   home -> stand-off -> pre-grasp ``T_wr`` -> 0.2 m straight lift, chain-seeded, under joint limits
   (``mink.ConfigurationLimit``) and collision avoidance (``mink.CollisionAvoidanceLimit``):
   arm links against table and object everywhere; the whole hand against table and object
   on the way to the stand-off; forearm and wrist against the table on the final approach
   (the pre-grasp is by construction within millimetres of the object); only the arm joints
   move (``mink.DofFreezingTask`` on every other dof). The timed joint path up to the
   pre-grasp is swept kinematically against the object (``approach_penetration``): a plan whose
   joints cut through it between two waypoints is dropped before it is replayed.
4. Timing: ``timing.time_parameterize`` (Ruckig, rest to rest per waypoint, a fraction
   ``speed`` of the xArm7's velocity/acceleration/jerk limits); Ruckig's
   ``intermediate_positions`` is never used.
5. Replay (``replay_arm_hand``) in MuJoCo with the arm's position actuators tracking the
   trajectory and the hand's position servos driven: the approach pre-shape on the way in,
   ``q_pre`` at the pre-grasp, a ramp to ``q_post`` (close), hold, lift, hold. Reported: the object's lift
   height, and whether the approach disturbed it before the fingers closed (object moved more
   than ``disturb_pos_tol`` / ``disturb_rot_tol_deg`` by the time the close starts).

``plan_arm_hand_grasp`` tries base placements behind the forearm (``candidate_bases``), and on
each the clear approaches best first, until one plans and lifts. Deliberate difference from the
paper: the approach is chosen by these sweeps and falls back to another approach or base
placement, not to cuRobo, when the IK fails or the object is disturbed (cuRobo needs a CUDA GPU).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import mink
import mujoco
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ..assets.asset import Asset
from ..errors import AssetError, ImEngineError
from ..geometry.se3 import inv_T, make_T, quat_wxyz_from_R, rot_z
from ..sim.scene import (
    SceneLayout,
    SceneObject,
    SimScene,
    Table,
    build_spec,
    compile_scene,
)
from .arm import pose_errors
from .hand_approach import ApproachSettings, HandApproach, HandClearance, plan_hand_approach, standoff_direction
from ..robots.xarm7 import RobotModel, load_xarm7
from ..robots.shadow_hand import ShadowHand, load_shadow_hand
from .timing import TimedTrajectory, time_parameterize

ROBOT_PREFIX = "robot/"
HAND_PREFIX = "hand/"
OBJECT = "object"
PALM_SITE = "grasp_palm"
FLANGE_BODY = "link7"
# Hand root (forearm base) in the flange frame: forearm axis = flange z, base on the flange face.
T_FLANGE_ROOT = np.eye(4)
# Bodies of the hand that touch the arm's last links by construction of the mount.
_MOUNT_BODIES = ("hand mount", "forearm", "wrist")
_MOUNT_ARM_LINKS = ("link5", "link6", "link7")
# Hand bodies checked against the table on the final approach (see the module docstring).
_FOREARM_BODIES = ("forearm", "wrist")
# Arm home with the hand mounted: upper arm raised, forearm and hand pointing forward and
# down at about 45 deg, the palm ~0.4 m above the table (the gripper home of ``robots`` would
# put the 0.4 m long hand into the table).
ARM_HAND_HOME = np.array([0.0, -0.6, 0.0, 1.2, 0.0, 0.9, 0.0])
PHASES = ("home", "free", "approach", "grasp", "lift")
# Stiffness factor of the arm's position servos in this scene (damping scaled by its square
# root). Deliberate change to the robot model's gains, which are sized for the light gripper:
# with the ShadowHand squeezing an object 0.3 m past the flange they let the palm yield by
# ~13 mm during the close (measured on the spray bottle: the object then slipped out at
# 0.03 m lift, while 3x and 10x stiffer servos lifted it 0.22 m like the floating hand), and a
# 1.6 kg power drill held from above slid out during the lift at 5x (lifted 0.04 m) but not at 20x.
ARM_SERVO_SCALE = 20.0


@dataclass(frozen=True)
class HandGrasp:
    """A validated floating-hand grasp.

    Attributes:
        T_wr: ``(4, 4)`` wrist (palm) frame of the pre-grasp in the world (``ShadowHand`` frame ``r``).
        q_pre: ``(nq,)`` pre-grasp hand joints [rad].
        q_post: ``(nq,)`` closed hand joints [rad].
    """

    T_wr: np.ndarray
    q_pre: np.ndarray
    q_post: np.ndarray

    @classmethod
    def from_rollout(cls, rollout) -> HandGrasp:
        """From a ``physics.grasp_search.Rollout`` (or anything with ``T_wr``, ``q_pre``, ``q_post``)."""
        return cls(np.asarray(rollout.T_wr, float), np.asarray(rollout.q_pre, float),
                   np.asarray(rollout.q_post, float))


@dataclass(frozen=True)
class ArmHandSettings:
    """Plan, timing and replay knobs (lengths [m], angles [deg] unless noted, times [s]).

    Attributes:
        standoff: stand-off distance back along the palm normal before the final approach.
        hover: height above the stand-off of the via pose tried when the straight path to it stalls.
        free_step, free_step_rot_deg: waypoint spacing from home to the stand-off.
        step, step_rot_deg: waypoint spacing of the final approach.
        lift: straight lift height; lift_waypoints: its number of waypoints.
        pos_tol, rot_tol_deg: IK tolerance of the pre-grasp and lift waypoints (twice that on the approach).
        free_pos_tol, free_rot_tol_deg: IK tolerance of the waypoints before the stand-off.
        max_iters: IK iterations per waypoint.
        ik_dt: integration step of each IK velocity.
        max_step: [rad] largest arm joint change per IK iteration.
        arm_min_distance: closest allowed distance between arm links and table/object (on the final
            approach and the lift: arm links and object).
        arm_table_min_distance: closest allowed distance of arm links and forearm to the table on the
            final approach and the lift.
        hand_min_distance: closest allowed distance between hand and table/object before the stand-off.
        detection_distance: distance at which the collision limits become active.
        speed: fraction of the arm's velocity, acceleration and jerk limits used by Ruckig.
        lift_speed: the same for the lift (the floating-hand validation lifts 0.2 m in 0.6 s; a grasp
            that holds that long may slip in a slower lift).
        dt: trajectory sampling period.
        preshape_open: [rad] the fingers' opening against their closing direction while approaching.
        preshape_s: time to go from the approach pre-shape to ``q_pre`` at the pre-grasp.
        close_s: time of the ramp ``q_pre -> q_post``; hold_s: hold before lifting.
        final_hold_s: hold at the top of the lift before the lift is measured.
        lift_min: the lift threshold.
        disturb_pos_tol, disturb_rot_tol_deg: object motion by the start of the close that counts as
            disturbed.
        base_distances: horizontal distances of candidate bases behind the flange.
        base_yaws_deg: turns of the base direction about the flange (0 first).
        max_bases: base placements tried.
        servo_scale: stiffness factor of the arm's position servos (``ARM_SERVO_SCALE``).
        path_penetration_tol: deepest arm/hand penetration into the object along the timed path
            to the pre-grasp (kinematics, ``approach_penetration``) before a plan is dropped unreplayed
            (the approach waypoints are solved to 4 mm, so the swept straight line can graze by a
            millimetre or two: measured, wine_glass-9 at 1.2 mm and power_drill-10 at 1.7 mm lift
            undisturbed; the replay still judges it).
        plan_approach: choose the approach direction and finger pre-shape by kinematic sweeps
            (``hand_approach``); off: straight in along the palm normal with every finger opened by
            ``preshape_open``.
        max_approaches: approaches tried per base placement (the clear ones, best first).
        approach: knobs of the sweeps (they choose the stand-off distance; ``standoff`` is the one
            without them).
    """

    standoff: float = 0.12
    hover: float = 0.15
    free_step: float = 0.04
    free_step_rot_deg: float = 10.0
    step: float = 0.01
    step_rot_deg: float = 3.0
    lift: float = 0.2
    lift_waypoints: int = 10
    pos_tol: float = 2e-3
    rot_tol_deg: float = 2.0
    free_pos_tol: float = 0.02
    free_rot_tol_deg: float = 10.0
    max_iters: int = 300
    ik_dt: float = 0.2
    max_step: float = 0.03
    arm_min_distance: float = 0.01
    arm_table_min_distance: float = 0.003
    hand_min_distance: float = 0.005
    detection_distance: float = 0.05
    speed: float = 0.5
    lift_speed: float = 1.0
    dt: float = 0.02
    preshape_open: float = 0.3
    preshape_s: float = 0.3
    close_s: float = 0.4
    hold_s: float = 0.3
    final_hold_s: float = 0.5
    lift_min: float = 0.15
    disturb_pos_tol: float = 0.005
    disturb_rot_tol_deg: float = 5.0
    base_distances: tuple = (0.3, 0.4, 0.2)
    base_yaws_deg: tuple = (0.0, 30.0, -30.0)
    max_bases: int = 4
    servo_scale: float = ARM_SERVO_SCALE
    path_penetration_tol: float = 0.0025
    plan_approach: bool = True
    max_approaches: int = 3
    approach: ApproachSettings = ApproachSettings()


# ----------------------------------------------------------------------------- scene


@dataclass
class ArmHandScene:
    """The compiled scene with the arm and hand, and the indices the planner and replay need.

    Attributes:
        scene: the compiled scene.
        robot, hand: the models.
        T_wb: ``(4, 4)`` arm base pose.
        arm_qadr, arm_dofadr, arm_act: ``(7,)`` arm joint qpos/dof addresses and actuator ids.
        hand_qadr, hand_dofadr: ``(nq,)`` addresses of the hand's grasp joints (``hand.finger_joints``).
        hand_act: ``(na,)`` the hand's actuator ids; hand_act_q: ``(na,)`` index into ``q`` of each
            actuator's joint, -1 for the locked wrist hinges (held at 0).
        palm_site: the site at the palm (wrist) frame ``r``.
        obj_body, obj_qadr: the object's body id and free-joint qpos address.
        geoms: collision geom ids by group: ``arm``, ``hand``, ``forearm``, ``table``, ``object``.
        T_flange_r: ``(4, 4)`` palm frame in the flange frame.
    """

    scene: SimScene
    robot: RobotModel
    hand: ShadowHand
    T_wb: np.ndarray
    arm_qadr: np.ndarray
    arm_dofadr: np.ndarray
    arm_act: np.ndarray
    hand_qadr: np.ndarray
    hand_dofadr: np.ndarray
    hand_act: np.ndarray
    hand_act_q: np.ndarray
    palm_site: int
    obj_body: int
    obj_qadr: int
    geoms: dict[str, list[int]]
    T_flange_r: np.ndarray

    @property
    def model(self) -> mujoco.MjModel:
        return self.scene.model

    def hand_ctrl(self, q: np.ndarray) -> np.ndarray:
        """``(na,)`` hand servo targets for hand joints ``q (nq,)`` (wrist hinges 0)."""
        return np.where(self.hand_act_q >= 0, np.asarray(q)[np.maximum(self.hand_act_q, 0)], 0.0)

    def palm_pose(self, data: mujoco.MjData) -> np.ndarray:
        """``T_wr`` of the palm site in ``data`` (after kinematics)."""
        return make_T(data.site_xmat[self.palm_site].reshape(3, 3), data.site_xpos[self.palm_site])

    def set_state(self, data: mujoco.MjData, q_arm: np.ndarray, q_hand: np.ndarray,
                  T_wo: np.ndarray | None = None) -> None:
        """Arm and hand joints (and their servo targets), optionally the object pose, at rest; ``mj_forward``."""
        data.qpos[self.arm_qadr] = q_arm
        data.qvel[self.arm_dofadr] = 0.0
        data.ctrl[self.arm_act] = q_arm
        data.qpos[self.hand_qadr] = q_hand
        data.qvel[self.hand_dofadr] = 0.0
        data.ctrl[self.hand_act] = self.hand_ctrl(q_hand)
        if T_wo is not None:
            data.qpos[self.obj_qadr:self.obj_qadr + 3] = T_wo[:3, 3]
            data.qpos[self.obj_qadr + 3:self.obj_qadr + 7] = quat_wxyz_from_R(T_wo[:3, :3])
        mujoco.mj_forward(self.model, data)


def _arm_spec_without_gripper(robot: RobotModel) -> mujoco.MjSpec:
    """The robot's ``MjSpec`` with its gripper removed (the ShadowHand replaces it).

    Menagerie ships the arm alone as ``xarm7_nohand.xml`` next to ``xarm7.xml``; the fallback
    model's gripper (finger bodies, palm box, gripper actuator) is deleted from the spec.
    """
    if robot.source == "menagerie":
        bare = robot.xml_path.parent / "xarm7_nohand.xml"
        if not bare.is_file():
            raise AssetError(f"Menagerie xArm7 at {robot.xml_path.parent} has no xarm7_nohand.xml")
        return mujoco.MjSpec.from_file(str(bare))
    spec = robot.spec()
    for a in list(spec.actuators):
        if a.name == robot.gripper_actuator:
            spec.delete(a)
    for b in robot.finger_bodies:
        spec.delete(spec.body(b))
    for g in list(spec.body(FLANGE_BODY).geoms):
        if g.name == "palm_col":
            spec.delete(g)
    return spec


def build_arm_hand_scene(
    asset: Asset, T_wo: np.ndarray, T_wb: np.ndarray, robot: RobotModel | None = None,
    hand: ShadowHand | None = None, timestep: float = 0.002, servo_scale: float = ARM_SERVO_SCALE,
) -> ArmHandScene:
    """Compiles the object at ``T_wo`` on the table with the xArm7 at ``T_wb`` and the hand at its flange.

    Args:
        asset: the object (named ``object`` in the scene).
        T_wo: ``(4, 4)`` object pose.
        T_wb: ``(4, 4)`` arm base pose (on the table top, z = 0).
        robot: the arm (default ``load_xarm7()``).
        hand: the hand (default ``load_shadow_hand()``).
        timestep: physics step [s] (the grasp search's).
        servo_scale: stiffness factor of the arm's position servos (see ``ARM_SERVO_SCALE``).

    Returns:
        The ``ArmHandScene``; its data has the arm at ``ARM_HAND_HOME``, the hand at zero.
    """
    robot = load_xarm7() if robot is None else robot
    hand = load_shadow_hand() if hand is None else hand
    T_wo, T_wb = np.asarray(T_wo, float), np.asarray(T_wb, float)
    layout = SceneLayout(objects=[SceneObject(OBJECT, asset, T_wo)], table=Table(), timestep=timestep)
    spec = build_spec(layout, offscreen=(640, 480))
    frame = spec.worldbody.add_frame(pos=T_wb[:3, 3].tolist(), quat=quat_wxyz_from_R(T_wb[:3, :3]).tolist())
    spec.attach(_arm_spec_without_gripper(robot), prefix=ROBOT_PREFIX, frame=frame)
    arm_acts = {ROBOT_PREFIX + a for a in robot.arm_actuators}
    for a in spec.actuators:
        if a.name in arm_acts:
            a.gainprm[0] *= servo_scale
            a.biasprm[1] *= servo_scale
            a.biasprm[2] *= np.sqrt(servo_scale)
    hspec = hand.spec.copy()
    root = hspec.body(hand.root_body)
    root.mocap = False
    root.pos, root.quat = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]
    root.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT  # the gym MJCF orients it by Euler angles
    T_root_r = hand.T_root_r
    hspec.body(hand.palm_body).add_site(name=hand.prefix + PALM_SITE, pos=[0.0, 0.0, 0.0], size=[0.005, 0, 0],
                                        group=5)
    flange = spec.body(ROBOT_PREFIX + FLANGE_BODY)
    mount = flange.add_frame(pos=T_FLANGE_ROOT[:3, 3].tolist(), quat=quat_wxyz_from_R(T_FLANGE_ROOT[:3, :3]).tolist())
    spec.attach(hspec, prefix=HAND_PREFIX, frame=mount)
    for hb in _MOUNT_BODIES:
        for ab in _MOUNT_ARM_LINKS:
            spec.add_exclude(bodyname1=ROBOT_PREFIX + ab, bodyname2=HAND_PREFIX + hand.prefix + hb)
    sc = compile_scene(layout, spec)
    m = sc.model

    def jid(n):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
        if j < 0:
            raise ImEngineError(f"joint '{n}' missing after attaching the arm and hand")
        return j

    arm_j = [jid(ROBOT_PREFIX + j) for j in robot.arm_joints]
    arm_a = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, ROBOT_PREFIX + a) for a in robot.arm_actuators]
    if min(arm_a) < 0:
        raise ImEngineError(f"arm actuators {robot.arm_actuators} missing after attaching {robot.xml_path}")
    hand_j = [jid(HAND_PREFIX + j) for j in hand.finger_joints]
    hand_a, hand_aq = [], []
    for a in range(m.nu):
        jn = m.joint(m.actuator_trnid[a, 0]).name
        if jn.startswith(HAND_PREFIX):
            hand_a.append(a)
            short = jn[len(HAND_PREFIX):]
            hand_aq.append(hand.finger_joints.index(short) if short in hand.finger_joints else -1)
    body_names = [m.body(m.geom_bodyid[g]).name for g in range(m.ngeom)]
    collides = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
    hp = HAND_PREFIX + hand.prefix
    geoms: dict[str, list[int]] = {k: [] for k in ("arm", "hand", "forearm", "table", "object")}
    for g in range(m.ngeom):
        if not collides[g]:
            continue
        n, b = m.geom(g).name, body_names[g]
        if b.startswith(HAND_PREFIX):
            geoms["hand"].append(g)
            if b[len(hp):] in _FOREARM_BODIES:
                geoms["forearm"].append(g)
        elif b.startswith(ROBOT_PREFIX):
            geoms["arm"].append(g)
        elif b == OBJECT:
            geoms["object"].append(g)
        elif n in ("table", "wall"):
            geoms["table"].append(g)
    obj = sc.body_id(OBJECT)
    out = ArmHandScene(
        scene=sc, robot=robot, hand=hand, T_wb=T_wb, arm_qadr=m.jnt_qposadr[arm_j].astype(int),
        arm_dofadr=m.jnt_dofadr[arm_j].astype(int), arm_act=np.array(arm_a), hand_qadr=m.jnt_qposadr[hand_j].astype(int),
        hand_dofadr=m.jnt_dofadr[hand_j].astype(int), hand_act=np.array(hand_a), hand_act_q=np.array(hand_aq),
        palm_site=m.site(hp + PALM_SITE).id, obj_body=obj, obj_qadr=int(m.jnt_qposadr[m.body_jntadr[obj]]),
        geoms=geoms, T_flange_r=T_FLANGE_ROOT @ T_root_r,
    )
    out.set_state(sc.data, ARM_HAND_HOME, np.zeros(hand.nq))
    return out


def candidate_bases(grasp: HandGrasp, T_flange_r: np.ndarray, table: Table | None = None,
                    settings: ArmHandSettings = ArmHandSettings(), keep_out: np.ndarray | None = None,
                    keep_out_radius: float = 0.15, reach_out: float = 0.3) -> list[np.ndarray]:
    """Arm base poses behind the flange at the pre-grasp, facing it, on the table.

    The base stands ``base_distances`` [m] from the flange's horizontal position, along the
    horizontal part of the forearm's direction pointing away from the fingers (the palm
    normal's back-off direction when the forearm is near vertical), turned by
    ``base_yaws_deg`` about the flange; bases more than ``reach_out`` [m] past the table's edge
    (a base beyond the edge stands on a pedestal at table height) or within ``keep_out_radius``
    [m] of ``keep_out`` (the object's position) are left out.
    """
    table = Table() if table is None else table
    T_wf = grasp.T_wr @ inv_T(T_flange_r)
    p = T_wf[:2, 3]
    back = -grasp.T_wr[:2, 2]  # fingers -> forearm, horizontal part
    if np.linalg.norm(back) < 0.3:
        back = grasp.T_wr[:2, 1]  # palm normal's back-off
    back = back / max(np.linalg.norm(back), 1e-9)
    out = []
    for d in settings.base_distances:
        for yaw in settings.base_yaws_deg:
            c, s = np.cos(np.radians(yaw)), np.sin(np.radians(yaw))
            u = np.array([c * back[0] - s * back[1], s * back[0] + c * back[1]])
            b = p + d * u
            if abs(b[0] - table.x) > table.size_x / 2 + reach_out or abs(b[1] - table.y) > table.size_y / 2 + reach_out:
                continue
            if keep_out is not None and np.linalg.norm(b - np.asarray(keep_out)[:2]) < keep_out_radius:
                continue
            facing = np.arctan2(*(p - b)[::-1])
            out.append(make_T(rot_z(facing), [b[0], b[1], 0.0]))
    return out


# ----------------------------------------------------------------------------- IK


@dataclass
class IKStep:
    """One IK solve: ``ok`` when within tolerance; ``q`` the last iterate either way."""

    ok: bool
    q: np.ndarray
    pos_err: float
    rot_err_deg: float
    reason: str = ""


class ArmHandIK:
    """mink IK of the palm site; only the arm joints move. Collision pairs per ``mode``:

    ``free``: arm links and the whole hand against table and object; ``approach``: arm links
    against table and object, forearm/wrist against the table; ``lift``: arm links and forearm
    against the table (the object is held).
    """

    def __init__(self, sc: ArmHandScene, settings: ArmHandSettings = ArmHandSettings()):
        self.sc, self.st = sc, settings
        m = sc.model
        self.config = mink.Configuration(m)
        self.task = mink.FrameTask(m.site(sc.palm_site).name, "site", position_cost=1.0, orientation_cost=0.5,
                                   lm_damping=1e-3)
        self.posture = mink.PostureTask(m, cost=1e-3)
        frozen = sorted(set(range(m.nv)) - set(sc.arm_dofadr.tolist()))
        self.freeze = mink.DofFreezingTask(m, frozen)
        g = sc.geoms
        env = g["table"] + g["object"]

        def cal(pairs, dmin):
            pairs = [(a, b) for a, b in pairs if a and b]
            return mink.CollisionAvoidanceLimit(m, pairs, minimum_distance_from_collisions=dmin,
                                                collision_detection_distance=settings.detection_distance)

        # Small steps: the collision limit is a linearisation at the closest points, and a large
        # joint step swings a capsule's far end through the table (measured: 0.22 rad in one step
        # put link6 2.4 cm into the table).
        vmax = settings.max_step / settings.ik_dt
        cfg_lim = [mink.ConfigurationLimit(m),
                   mink.VelocityLimit(m, {m.joint(j).name: vmax for j in range(m.njnt)
                                          if m.jnt_dofadr[j] in set(sc.arm_dofadr.tolist())})]
        self.limits = {
            "free": [*cfg_lim, cal([(g["arm"], env)], settings.arm_min_distance),
                     cal([(g["hand"], env)], settings.hand_min_distance)],
            # Near the object the arm may come closer to the table (a low grasp of a paper cup
            # holds the flange ~6 cm above it: at 1 cm the IK stalled 4 mm short of the pre-grasp).
            "approach": [*cfg_lim, cal([(g["arm"], g["object"])], settings.arm_min_distance),
                         cal([(g["arm"], g["table"]), (g["forearm"], g["table"])], settings.arm_table_min_distance)],
            "lift": [*cfg_lim, cal([(g["arm"], g["table"]), (g["forearm"], g["table"])],
                                   settings.arm_table_min_distance)],
        }
        self.q_full = sc.scene.data.qpos.copy()

    def solve(self, T_wr: np.ndarray, q_seed: np.ndarray, q_hand: np.ndarray, mode: str,
              pos_tol: float, rot_tol_deg: float) -> IKStep:
        """Moves the arm from ``q_seed`` until the palm is at ``T_wr`` within tolerance, or stalls.

        Args:
            T_wr: ``(4, 4)`` palm target.
            q_seed: ``(7,)`` arm start [rad].
            q_hand: ``(nq,)`` hand joints held during the solve (they shape the collision geometry).
            mode: ``free``, ``approach`` or ``lift`` (collision pairs, see the class docstring).
            pos_tol: [m]; rot_tol_deg: [deg].
        """
        sc, st = self.sc, self.st
        q = self.q_full.copy()
        q[sc.arm_qadr] = q_seed
        q[sc.hand_qadr] = q_hand
        self.config.update(q)
        self.task.set_target(mink.SE3.from_matrix(np.asarray(T_wr, float)))
        self.posture.set_target(q)
        name = self.sc.model.site(sc.palm_site).name
        dp = dr = np.inf
        for it in range(st.max_iters + 1):
            T = self.config.get_transform_frame_to_world(name, "site").as_matrix()
            dp, dr = pose_errors(T, T_wr)
            if dp <= min(pos_tol, 1e-3) and dr <= min(rot_tol_deg, 0.5):
                break
            if it == st.max_iters:
                break
            try:
                v = mink.solve_ik(self.config, [self.task, self.posture], st.ik_dt, "daqp", damping=1e-4,
                                  limits=self.limits[mode], constraints=[self.freeze])
            except mink.NoSolutionFound as e:
                return IKStep(False, self.config.q[sc.arm_qadr].copy(), dp, dr, f"QP failed: {e}")
            if np.linalg.norm(v) * st.ik_dt < 1e-7:
                break  # stalled at a joint or collision limit, or out of reach
            self.config.integrate_inplace(v, st.ik_dt)
        qa = self.config.q[sc.arm_qadr].copy()
        if dp <= pos_tol and dr <= rot_tol_deg:
            return IKStep(True, qa, dp, dr)
        return IKStep(False, qa, dp, dr, f"not reached: {dp * 1e3:.1f} mm / {dr:.1f} deg off")


# ----------------------------------------------------------------------------- plan


@dataclass
class ArmHandPlan:
    """Joint waypoints of the arm.

    Attributes:
        ok: every waypoint solved within tolerance.
        reason: why not (names the waypoint and phase), else ``""``.
        q: ``(N, 7)`` arm waypoints [rad] (the solved prefix when not ok).
        T_wr: ``(N, 4, 4)`` palm targets.
        phase: ``(N,)`` index into ``PHASES``.
        grasp_index: the pre-grasp waypoint (fingers pre-shape, close and hold there).
        q_approach: ``(nq,)`` the hand's opened pre-shape while approaching [rad].
        pos_err: ``(N,)`` [m]; rot_err_deg: ``(N,)`` [deg] residuals.
    """

    ok: bool
    reason: str
    q: np.ndarray
    T_wr: np.ndarray
    phase: np.ndarray
    grasp_index: int
    q_approach: np.ndarray
    pos_err: np.ndarray
    rot_err_deg: np.ndarray


def _interp(T0: np.ndarray, T1: np.ndarray, step: float, step_rot_deg: float) -> list[np.ndarray]:
    """Poses from ``T0`` (excluded) to ``T1`` (included), linear in position, slerp in rotation."""
    dp, dr = pose_errors(T0, T1)
    n = max(1, int(np.ceil(max(dp / step, dr / step_rot_deg))))
    sl = Slerp([0, 1], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))
    return [make_T(sl([s]).as_matrix()[0], (1 - s) * T0[:3, 3] + s * T1[:3, 3]) for s in np.linspace(0, 1, n + 1)[1:]]


def approach_preshape(hand: ShadowHand, q_pre: np.ndarray, opening: float) -> np.ndarray:
    """``q_pre`` opened by ``opening`` [rad] against each joint's closing direction (clipped, coupled)."""
    return hand.couple(np.asarray(q_pre, float) - opening * hand.closing_dir)


def standoff_pose(T_wr: np.ndarray, distance: float, direction: np.ndarray | None = None) -> np.ndarray:
    """The palm ``distance`` [m] back from ``T_wr`` along ``direction`` (unit, world), by default
    its normal's back-off (``hand_approach.standoff_direction``: palm frame +y, never downwards)."""
    back = standoff_direction(T_wr) if direction is None else np.asarray(direction, float)
    out = np.array(T_wr, float)
    out[:3, 3] += distance * back
    return out


def plan_arm_hand(sc: ArmHandScene, grasp: HandGrasp, settings: ArmHandSettings = ArmHandSettings(),
                  q_home: np.ndarray | None = None, approach: HandApproach | None = None) -> ArmHandPlan:
    """Arm waypoints home -> stand-off -> pre-grasp ``grasp.T_wr`` -> lift (see the module docstring).

    ``approach`` gives the back-off direction of the stand-off and the fingers' shape on the way
    in (``hand_approach``); without it: the palm normal, every finger opened by ``preshape_open``.
    """
    st = settings
    q0 = ARM_HAND_HOME if q_home is None else np.asarray(q_home, float)
    ik = ArmHandIK(sc, st)
    d = mujoco.MjData(sc.model)
    if approach is None:
        q_app, direction = approach_preshape(sc.hand, grasp.q_pre, st.preshape_open), None
    else:
        q_app, direction = np.asarray(approach.q_approach, float), approach.direction
    sc.set_state(d, q0, q_app)
    T_home = sc.palm_pose(d)
    T_pre = np.asarray(grasp.T_wr, float)
    T_stand = standoff_pose(T_pre, st.standoff if approach is None else approach.standoff, direction)
    T_top = T_pre.copy()
    T_top[2, 3] += st.lift
    T_hover = T_stand.copy()
    T_hover[2, 3] += st.hover
    # Straight to the stand-off; if that stalls (an obstacle between), through a hover pose above it.
    for via in ([], [T_hover]):
        out = _solve_legs(sc, ik, grasp, st, q0, T_home, [*via, T_stand], T_stand, T_pre, T_top, q_app)
        if out.ok or PHASES[out.phase[-1]] not in ("home", "free") or st.hover <= 0:
            break
    return out


def _solve_legs(sc, ik, grasp, st, q0, T_home, free_targets, T_stand, T_pre, T_top, q_app) -> ArmHandPlan:
    """Chains the IK through the free-space targets, the approach and the lift."""
    legs, T_prev = [], T_home
    for T_free in free_targets:
        legs += [(p, "free", st.free_pos_tol, st.free_rot_tol_deg)
                 for p in _interp(T_prev, T_free, st.free_step, st.free_step_rot_deg)]
        T_prev = T_free
    # The stand-off and the approach need not be exact (the free tolerance; twice the pre-grasp's):
    # only the pre-grasp is the validated state.
    legs += [(p, "approach", 2 * st.pos_tol, 2 * st.rot_tol_deg)
             for p in _interp(T_stand, T_pre, st.step, st.step_rot_deg)]
    legs[-1] = (legs[-1][0], "grasp", st.pos_tol, st.rot_tol_deg)
    n_lift = max(1, st.lift_waypoints)
    legs += [(make_T(T_pre[:3, :3], (1 - s) * T_pre[:3, 3] + s * T_top[:3, 3]), "lift", st.pos_tol, st.rot_tol_deg)
             for s in np.arange(1, n_lift + 1) / n_lift]
    qs, Ts, ph, pe, re = [q0], [T_home], [0], [0.0], [0.0]
    q, reason = q0, ""
    for T, p, ptol, rtol in legs:
        mode = "approach" if p == "grasp" else p
        res = ik.solve(T, q, grasp.q_post if p == "lift" else q_app, mode, ptol, rtol)
        if not res.ok:
            reason = f"IK failed at waypoint {len(qs)} ({p}): {res.reason}"
            break
        q = res.q
        qs.append(q)
        Ts.append(T)
        ph.append(PHASES.index(p))
        pe.append(res.pos_err)
        re.append(res.rot_err_deg)
    ph_arr = np.array(ph)
    gi = int(np.flatnonzero(ph_arr == PHASES.index("grasp"))[0]) if np.any(ph_arr == PHASES.index("grasp")) else -1
    return ArmHandPlan(not reason, reason, np.stack(qs), np.stack(Ts), ph_arr, gi, q_app, np.array(pe), np.array(re))


def time_path(Q: np.ndarray, max_velocity: np.ndarray, max_acceleration: np.ndarray, max_jerk: np.ndarray,
              dt: float, dwell_end: float = 0.0) -> TimedTrajectory:
    """One smooth rest-to-rest motion along the joint path through the waypoints ``Q (N, n)`` [rad].

    The path is a cubic spline ``q(s)`` through the waypoints at ``s = k / (N - 1)``; Ruckig times
    the path parameter ``s`` (one degree of freedom, jerk-limited) with bounds from the joint limits
    and the path's largest ``|dq/ds|``: ``v_s = min_j v_j / max|q_j'|``, likewise for acceleration and
    jerk; the bounds are halved until the sampled joint velocities and accelerations are within
    the limits. ``intermediate_positions`` is not used.
    """
    from ruckig import InputParameter, Result, Ruckig, Trajectory
    from scipy.interpolate import CubicSpline

    Q = np.asarray(Q, float)
    N = len(Q)
    if N < 2:
        raise ImEngineError(f"time_path needs at least 2 waypoints, got {N}")
    sk = np.linspace(0.0, 1.0, N)
    spl = CubicSpline(sk, Q, axis=0, bc_type="natural")
    ss = np.linspace(0.0, 1.0, 201)
    d1 = np.abs(spl(ss, 1)).max(axis=0) + 1e-9
    scale = 1.0
    for _ in range(12):
        lim = [scale * float(np.min(np.asarray(x, float) / d1)) for x in (max_velocity, max_acceleration, max_jerk)]
        inp = InputParameter(1)
        inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [0.0], [0.0]
        inp.target_position, inp.target_velocity, inp.target_acceleration = [1.0], [0.0], [0.0]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [lim[0]], [lim[1]], [lim[2]]
        traj = Trajectory(1)
        if Ruckig(1).calculate(inp, traj) not in (Result.Working, Result.Finished):
            raise ImEngineError("ruckig failed to time the lift path")
        dur = float(traj.duration)
        t = np.append(np.arange(0.0, dur, dt), dur)
        sv = np.array([traj.at_time(x) for x in t])[:, :, 0]  # (T, 3): s, s', s''
        s_, sd, sdd = np.clip(sv[:, 0], 0, 1), sv[:, 1], sv[:, 2]
        qd = spl(s_, 1) * sd[:, None]
        qdd = spl(s_, 2) * sd[:, None] ** 2 + spl(s_, 1) * sdd[:, None]
        if np.all(np.abs(qd) <= max_velocity) and np.all(np.abs(qdd) <= max_acceleration):
            break
        scale *= 0.5
    else:
        raise ImEngineError("time_path: could not meet the joint limits along the lift path")
    q = spl(s_)
    q[-1] = Q[-1]
    reach = np.interp(sk, s_, t)
    reach[0], reach[-1] = 0.0, dur
    idx = np.minimum(np.searchsorted(reach, t - 1e-12, side="left"), N - 1)
    if dwell_end > 0:
        extra = np.arange(dt, dwell_end + 1e-9, dt)
        t = np.concatenate([t, dur + extra])
        q = np.concatenate([q, np.repeat(Q[-1:], len(extra), 0)])
        qd = np.concatenate([qd, np.zeros((len(extra), Q.shape[1]))])
        qdd = np.concatenate([qdd, np.zeros((len(extra), Q.shape[1]))])
        idx = np.concatenate([idx, np.full(len(extra), N - 1)])
    return TimedTrajectory(t, q, qd, qdd, reach, idx.astype(np.int64))


def time_plan(sc: ArmHandScene, plan: ArmHandPlan, settings: ArmHandSettings = ArmHandSettings()) -> TimedTrajectory:
    """Ruckig timing at ``speed`` times the arm's limits: rest to rest through the waypoints up to the
    pre-grasp (``timing.time_parameterize``; the hand's pre-shape, close and hold are the dwell
    there), then the lift as one smooth motion along its waypoints (``time_path``; stopping at
    every 2 cm of the lift shook the power drill out of a grasp that holds in a steady lift),
    then the final hold."""
    st, r = settings, sc.robot
    lims = [st.speed * x for x in (r.velocity_limit, r.acceleration_limit, r.jerk_limit)]
    gi = plan.grasp_index
    if gi < 0 or gi == len(plan.q) - 1:
        dwell = np.zeros(len(plan.q))
        dwell[-1] = st.final_hold_s
        return time_parameterize(plan.q, *lims, dt=st.dt, dwell=dwell)
    dwell = np.zeros(gi + 1)
    dwell[gi] = st.preshape_s + st.close_s + st.hold_s
    a = time_parameterize(plan.q[:gi + 1], *lims, dt=st.dt, dwell=dwell)
    b = time_path(plan.q[gi:], *[st.lift_speed * x for x in (r.velocity_limit, r.acceleration_limit,
                                                               r.jerk_limit)], dt=st.dt, dwell_end=st.final_hold_s)
    t0 = a.duration
    return TimedTrajectory(
        np.concatenate([a.t, t0 + b.t[1:]]), np.concatenate([a.q, b.q[1:]]), np.concatenate([a.qd, b.qd[1:]]),
        np.concatenate([a.qdd, b.qdd[1:]]), np.concatenate([a.waypoint_times, t0 + b.waypoint_times[1:]]),
        np.concatenate([a.waypoint_index, gi + b.waypoint_index[1:]]).astype(np.int64))


def approach_penetration(sc: ArmHandScene, plan: ArmHandPlan, traj: TimedTrajectory,
                         T_wo: np.ndarray) -> tuple[float, float]:
    """Deepest penetration [m] of the arm or hand into the object along the timed path up to the
    pre-grasp (kinematics only, the fingers at the approach pre-shape), and its time [s].

    The IK keeps its clearances at the waypoints; between two of them the joints move on a
    straight line, which cuts through the object when the arm changes its configuration on the
    way (measured: a 1.6 rad elbow turn between two free-space waypoints 4 cm apart swept the
    fingers 22 mm into a trigger sprayer). Checked before the replay, such a plan is dropped
    for the next approach or base at the cost of a few hundred collision queries.
    """
    m = sc.model
    d = mujoco.MjData(m)
    sc.set_state(d, traj.q[0], plan.q_approach, T_wo)
    obj = np.zeros(m.ngeom, bool)
    obj[sc.geoms["object"]] = True
    mover = np.zeros(m.ngeom, bool)
    mover[sc.geoms["hand"] + sc.geoms["arm"]] = True
    t_grasp = float(traj.waypoint_times[plan.grasp_index]) if plan.grasp_index >= 0 else float(traj.t[-1])
    worst, when = 0.0, float("nan")
    for k in np.flatnonzero(traj.t <= t_grasp + 1e-9):
        d.qpos[sc.arm_qadr] = traj.q[k]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        for c in d.contact[:d.ncon]:
            if c.dist < -worst and ((obj[c.geom1] and mover[c.geom2]) or (obj[c.geom2] and mover[c.geom1])):
                worst, when = -float(c.dist), float(traj.t[k])
    return worst, when


# ----------------------------------------------------------------------------- replay


@dataclass
class ArmHandReplay:
    """The executed rollout, sampled at the trajectory's times.

    Attributes:
        t: ``(T,)`` [s].
        q: ``(T, 7)`` measured arm joints [rad]; qd: ``(T, 7)`` [rad/s].
        hand_q: ``(T, nq)`` measured hand joints [rad].
        action: ``(T, 7 + na)`` commanded arm joints and hand servo targets [rad].
        ee_pose: ``(T, 7)`` palm position [m] + quaternion (w, x, y, z).
        object_pose: ``(T, 7)`` object position [m] + quaternion (w, x, y, z).
        closure: ``(T,)`` hand closing fraction (0 at ``q_pre`` or before, 1 at ``q_post``).
        lift_height: object rise at the end [m].
        disturbed: the object moved beyond tolerance before the close started.
        disturbance_m, disturbance_deg: its motion by then [m], [deg].
        first_contact_s: time of the first hand-object contact [s] (``inf`` if none).
        arm_object_contact: an arm link touched the object.
        wall_seconds: replay wall time [s].
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    hand_q: np.ndarray
    action: np.ndarray
    ee_pose: np.ndarray
    object_pose: np.ndarray
    closure: np.ndarray
    lift_height: float
    disturbed: bool
    disturbance_m: float
    disturbance_deg: float
    first_contact_s: float
    arm_object_contact: bool
    wall_seconds: float


def _pose7(T: np.ndarray) -> np.ndarray:
    return np.concatenate([T[:3, 3], quat_wxyz_from_R(T[:3, :3])])


def hand_schedule(t: np.ndarray | float, t_grasp: float, q_app: np.ndarray, grasp: HandGrasp,
                  settings: ArmHandSettings) -> tuple[np.ndarray, np.ndarray]:
    """Hand joint targets ``(..., nq)`` and closing fraction ``(...)`` at times ``t`` [s].

    Before ``t_grasp`` (the pre-grasp reached): the approach pre-shape; then ``preshape_s`` to
    ``q_pre``, then a ``close_s`` ramp to ``q_post``, held afterwards.
    """
    st = settings
    t = np.asarray(t, float)
    s_pre = np.clip((t - t_grasp) / st.preshape_s, 0.0, 1.0)[..., None]
    s_close = np.clip((t - t_grasp - st.preshape_s) / st.close_s, 0.0, 1.0)
    q = q_app + s_pre * (grasp.q_pre - q_app) + s_close[..., None] * (grasp.q_post - grasp.q_pre)
    return q, s_close


def replay_arm_hand(sc: ArmHandScene, plan: ArmHandPlan, traj: TimedTrajectory, grasp: HandGrasp,
                    T_wo: np.ndarray, settings: ArmHandSettings = ArmHandSettings()) -> ArmHandReplay:
    """Executes ``traj`` (arm) and the hand schedule in a fresh ``MjData`` of ``sc``.

    The arm's position actuators track ``traj`` linearly interpolated to the physics step; the
    hand's servos follow ``hand_schedule``. The object starts at rest at ``T_wo``.
    """
    st = settings
    t_wall = time.perf_counter()
    m = sc.model
    d = mujoco.MjData(m)
    T_wo = np.asarray(T_wo, float)
    sc.set_state(d, traj.q[0], plan.q_approach, T_wo)
    z0 = float(d.xpos[sc.obj_body][2])
    t_grasp = float(traj.waypoint_times[plan.grasp_index])
    t_close = t_grasp + st.preshape_s
    hand_g = np.zeros(m.ngeom, bool)
    hand_g[sc.geoms["hand"]] = True
    arm_g = np.zeros(m.ngeom, bool)
    arm_g[sc.geoms["arm"]] = True
    obj_g = np.zeros(m.ngeom, bool)
    obj_g[sc.geoms["object"]] = True
    h = m.opt.timestep
    T = len(traj.t)
    na = len(sc.hand_act)
    rec = {k: np.zeros(s) for k, s in (("q", (T, 7)), ("qd", (T, 7)), ("hand_q", (T, sc.hand.nq)),
                                       ("action", (T, 7 + na)), ("ee", (T, 7)), ("obj", (T, 7)), ("c", (T,)))}
    first_contact, arm_touch = np.inf, False
    T_at_close = None
    for k in range(T):
        while d.time < traj.t[k] - 1e-9:
            tn = d.time + h
            j = min(int(np.searchsorted(traj.t, tn)), T - 1)
            j0 = max(j - 1, 0)
            span = traj.t[j] - traj.t[j0]
            s = 1.0 if span <= 0 else float(np.clip((tn - traj.t[j0]) / span, 0, 1))
            d.ctrl[sc.arm_act] = (1 - s) * traj.q[j0] + s * traj.q[j]
            qh, _ = hand_schedule(tn, t_grasp, plan.q_approach, grasp, st)
            d.ctrl[sc.hand_act] = sc.hand_ctrl(qh)
            mujoco.mj_step(m, d)
            if T_at_close is None and d.time >= t_close:
                T_at_close = make_T(d.xmat[sc.obj_body].reshape(3, 3), d.xpos[sc.obj_body])
            for c in d.contact[:d.ncon]:
                g1, g2 = c.geom1, c.geom2
                if c.dist > 0 or not (obj_g[g1] or obj_g[g2]):
                    continue
                if hand_g[g1] or hand_g[g2]:
                    first_contact = min(first_contact, float(d.time))
                if arm_g[g1] or arm_g[g2]:
                    arm_touch = True
        _, closure = hand_schedule(float(d.time), t_grasp, plan.q_approach, grasp, st)
        rec["q"][k] = d.qpos[sc.arm_qadr]
        rec["qd"][k] = d.qvel[sc.arm_dofadr]
        rec["hand_q"][k] = d.qpos[sc.hand_qadr]
        rec["action"][k, :7] = d.ctrl[sc.arm_act]
        rec["action"][k, 7:] = d.ctrl[sc.hand_act]
        rec["ee"][k] = _pose7(sc.palm_pose(d))
        rec["obj"][k] = d.qpos[sc.obj_qadr:sc.obj_qadr + 7]
        rec["c"][k] = float(closure)
    if T_at_close is None:  # the trajectory ended before the close (a truncated plan)
        T_at_close = make_T(d.xmat[sc.obj_body].reshape(3, 3), d.xpos[sc.obj_body])
    dp, dr = pose_errors(T_at_close, T_wo)
    disturbed = dp > st.disturb_pos_tol or dr > st.disturb_rot_tol_deg
    lift = float(d.xpos[sc.obj_body][2]) - z0
    return ArmHandReplay(traj.t.copy(), rec["q"], rec["qd"], rec["hand_q"], rec["action"], rec["ee"], rec["obj"],
                         rec["c"], lift, bool(disturbed), dp, dr, first_contact, arm_touch,
                         time.perf_counter() - t_wall)


# ----------------------------------------------------------------------------- all together


@dataclass
class ArmHandResult:
    """Outcome of ``plan_arm_hand_grasp``.

    Attributes:
        ok: a base placement planned, and its replay lifted the object ``>= lift_min`` without
            disturbing it before the close.
        failed_step: ``bases``, ``ik``, ``disturbed`` or ``lift`` (of the last base tried) when not ok.
        reason: why not, else ``""``.
        lift_height: object rise of the returned replay [m] (0 without one).
        disturbed: the returned replay's approach moved the object before the close.
        T_wb: ``(4, 4)`` the base placement of the returned plan (``None`` if none planned).
        plan, trajectory, replay: the returned attempt's plan, Ruckig trajectory and replay
            (the episode's arrays); ``None`` where not reached.
        approach: the returned attempt's approach (``None``: the fixed palm-normal one).
        bases_tried: base placements tried.
        attempts: one line per base and approach tried (what happened).
        seconds: wall time per step, summed over the bases [s].
    """

    ok: bool
    failed_step: str | None
    reason: str
    lift_height: float
    disturbed: bool
    T_wb: np.ndarray | None
    plan: ArmHandPlan | None
    trajectory: TimedTrajectory | None
    replay: ArmHandReplay | None
    bases_tried: int
    approach: HandApproach | None = None
    attempts: list[str] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)


def plan_arm_hand_grasp(asset: Asset, T_wo: np.ndarray, grasp, settings: ArmHandSettings = ArmHandSettings(),
                        robot: RobotModel | None = None, hand: ShadowHand | None = None,
                        bases: list[np.ndarray] | None = None) -> ArmHandResult:
    """Plans, times and replays the xArm7 + ShadowHand executing ``grasp`` of ``asset`` at ``T_wo``.

    Args:
        asset: the object; T_wo: ``(4, 4)`` its pose (resting on the table).
        grasp: a ``HandGrasp`` or anything with ``T_wr``, ``q_pre``, ``q_post`` (a search ``Rollout``).
        settings: knobs.
        robot, hand: models (loaded when not given).
        bases: base poses to try (default ``candidate_bases``, at most ``max_bases``).

    Returns:
        ``ArmHandResult``; a failure is data (``failed_step``, ``reason``), not an exception.
    """
    st = settings
    g = grasp if isinstance(grasp, HandGrasp) else HandGrasp.from_rollout(grasp)
    hand = load_shadow_hand() if hand is None else hand
    robot = load_xarm7() if robot is None else robot
    if g.T_wr.shape != (4, 4) or g.q_pre.shape != (hand.nq,) or g.q_post.shape != (hand.nq,):
        raise ImEngineError(f"grasp: T_wr must be (4, 4) and q_pre, q_post ({hand.nq},), got "
                            f"{g.T_wr.shape}, {g.q_pre.shape}, {g.q_post.shape}")
    T_wo = np.asarray(T_wo, float)
    T_flange_r = T_FLANGE_ROOT @ hand.T_root_r
    if bases is None:
        bases = candidate_bases(g, T_flange_r, Table(), st, keep_out=T_wo[:3, 3])[:st.max_bases]
    secs = {"build": 0.0, "approach": 0.0, "ik": 0.0, "timing": 0.0, "replay": 0.0}
    attempts: list[str] = []
    last = ArmHandResult(False, "bases", "no base placement behind the grasp fits on the table", 0.0, False, None,
                         None, None, None, 0)
    approaches: list[HandApproach | None] = [None]
    if st.plan_approach and bases:
        t0 = time.perf_counter()
        ranked = plan_hand_approach(HandClearance(hand, asset, T_wo, st.approach.detect), g.T_wr, g.q_pre,
                                    st.approach)
        # The clear ones, best first; when none is clear, the one that comes closest to it.
        approaches = [a for a in ranked if a.clear][:max(1, st.max_approaches)] or ranked[:1]
        secs["approach"] += time.perf_counter() - t0
    done, n_bases = False, 0
    for i, T_wb in enumerate(bases):
        n_bases = i + 1
        t0 = time.perf_counter()
        sc = build_arm_hand_scene(asset, T_wo, T_wb, robot, hand, servo_scale=st.servo_scale)
        secs["build"] += time.perf_counter() - t0
        for app in approaches:
            tag = f"base {i}" + ("" if app is None else f" ({app.label}{'' if app.clear else ', not clear'})")
            t1 = time.perf_counter()
            plan = plan_arm_hand(sc, g, st, approach=app)
            t2 = time.perf_counter()
            secs["ik"] += t2 - t1
            if not plan.ok:
                attempts.append(f"{tag}: {plan.reason}")
                last = ArmHandResult(False, "ik", plan.reason, 0.0, False, T_wb, plan, None, None, i + 1, app)
                continue
            traj = time_plan(sc, plan, st)
            pen, t_pen = approach_penetration(sc, plan, traj, T_wo)
            if pen > st.path_penetration_tol:
                reason = f"the timed path passes {pen * 1e3:.1f} mm into the object at t = {t_pen:.2f} s"
                attempts.append(f"{tag}: {reason}")
                last = ArmHandResult(False, "ik", reason, 0.0, False, T_wb, plan, traj, None, i + 1, app)
                secs["timing"] += time.perf_counter() - t2
                continue
            t3 = time.perf_counter()
            rep = replay_arm_hand(sc, plan, traj, g, T_wo, st)
            secs["timing"] += t3 - t2
            secs["replay"] += time.perf_counter() - t3
            if rep.disturbed:
                step = "disturbed"
                reason = (f"the approach moved the object {rep.disturbance_m * 1e3:.1f} mm / "
                          f"{rep.disturbance_deg:.1f} deg before the close")
            elif rep.lift_height < st.lift_min:
                step, reason = "lift", f"object lifted {rep.lift_height:.3f} m < {st.lift_min} m"
            else:
                step, reason = None, ""
            attempts.append(f"{tag}: {reason or f'lifted {rep.lift_height:.3f} m'}")
            last = ArmHandResult(step is None, step, reason, rep.lift_height, rep.disturbed, T_wb, plan, traj, rep,
                                 i + 1, app)
            if step is None:
                done = True
                break
        if done:
            break
    last.attempts, last.seconds = attempts, {k: round(v, 3) for k, v in secs.items()}
    last.bases_tried = n_bases
    return last
