"""The scene of the arm-hand rollout: the object on the table, the xArm7 (``robots.load_xarm7``) at a
base pose ``T_wb`` with its parallel gripper removed, and the ShadowHand attached at the flange with
``MjSpec.attach``.

The hand's mocap wrist is dropped: its root body (``hand mount``, the forearm's base) becomes a child
of ``link7`` at the fixed mount transform ``T_FLANGE_ROOT`` (identity: the forearm's axis is the
flange's z axis, its base on the flange face, so the palm frame sits 0.29 m past the flange). The two
wrist hinges stay locked at zero by the hand model's joint equalities (their servos are held at 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..assets.asset import Asset
from ..errors import AssetError, ImEngineError
from ..geometry.se3 import make_T, quat_wxyz_from_R
from ..robots.shadow_hand import ShadowHand, load_shadow_hand
from ..robots.xarm7 import RobotModel, load_xarm7
from ..sim.scene import SceneLayout, SceneObject, SimScene, Table, build_spec, compile_scene
from .arm_hand_settings import ARM_SERVO_SCALE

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
# Hand bodies checked against the table on the final approach and the lift (``arm_hand_plan``).
_FOREARM_BODIES = ("forearm", "wrist")
# Arm home with the hand mounted: upper arm raised, forearm and hand pointing forward and
# down at about 45 deg, the palm ~0.4 m above the table (the gripper home of ``robots`` would
# put the 0.4 m long hand into the table).
ARM_HAND_HOME = np.array([0.0, -0.6, 0.0, 1.2, 0.0, 0.9, 0.0])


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
        arm_dofadr=m.jnt_dofadr[arm_j].astype(int), arm_act=np.array(arm_a),
        hand_qadr=m.jnt_qposadr[hand_j].astype(int), hand_dofadr=m.jnt_dofadr[hand_j].astype(int),
        hand_act=np.array(hand_a), hand_act_q=np.array(hand_aq),
        palm_site=m.site(hp + PALM_SITE).id, obj_body=obj, obj_qadr=int(m.jnt_qposadr[m.body_jntadr[obj]]),
        geoms=geoms, T_flange_r=T_FLANGE_ROOT @ T_root_r,
    )
    out.set_state(sc.data, ARM_HAND_HOME, np.zeros(hand.nq))
    return out
