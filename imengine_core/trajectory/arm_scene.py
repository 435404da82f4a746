"""The scene with the xArm7 and its gripper: the robot attached to the scene's ``MjSpec`` (names
prefixed ``robot/``), its base on the table beside the objects, and the indices the planner needs."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..errors import SimulationError
from ..geometry.se3 import make_T, quat_wxyz_from_R
from ..robots.xarm7 import RobotModel
from ..sim.scene import SceneLayout, SimScene, build_spec, compile_scene
from .base_placement import default_base_pose

PREFIX = "robot/"
# Time constant [s] and damping ratio of the grasp weld: two physics steps, the stiffest MuJoCo keeps
# stable, so that a held object neither sags in the hand while carried nor gives way when it brushes the
# anchor or the wall (MuJoCo's default time constant, 0.02 s, lets a light object do both).
WELD_SOLREF = (0.004, 1.0)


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
