"""Robot-model loader: the UFactory xArm7 with a parallel-jaw gripper.

Which model is used, and why:

* A MuJoCo Menagerie ``ufactory_xarm7`` model is preferred when one is on disk:
  under ``$MENAGERIE_ROOT/ufactory_xarm7/`` or in the ``mujoco-menagerie`` package's
  cache (``$MENAGERIE_CACHE_DIR`` or ``$XDG_CACHE_HOME/mujoco_menagerie``, default
  ``~/.cache/mujoco_menagerie``, as ``models/ufactory_xarm7-<oid>/`` with a ``.complete``
  marker). That package (a 30 kB wheel) only indexes models and downloads them on first
  use, which these machines cannot do, so it is not a dependency.
* Otherwise the fallback ``models/xarm7_fallback.xml`` is used: written from UFactory's
  published xArm7 kinematics and joint ranges, with capsule links and a two-finger
  slide gripper (0-85 mm stroke). robosuite's wheel does ship xArm7 meshes and an MJCF,
  but measured it is 157 MB to download (549 MB, 1178 files unpacked, of which the xArm7
  files are 13.6 MB) and it pins ``mink==0.0.5`` (we use mink 1.3) and pulls numba; a
  6 kB model of our own is the better trade.

Both models use Menagerie's joint names (``joint1``..``joint7``) and TCP site
(``link_tcp``); they differ in the gripper actuator's control range.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from ..errors import AssetError

FALLBACK_XML = Path(__file__).resolve().parent / "models" / "xarm7_fallback.xml"
MENAGERIE_NAME = "ufactory_xarm7"
MENAGERIE_SENTINEL = ".complete"

ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 8))
# UFactory xArm7 specification: maximum joint speed 180 deg/s; the xArm SDK's maximum
# joint acceleration is 1145 deg/s^2 (20 rad/s^2). Ruckig also needs a jerk bound; the
# manufacturer publishes none, so 200 rad/s^3 is our choice (0.1 s to full acceleration).
XARM7_VELOCITY_LIMIT = np.full(7, np.pi)
XARM7_ACCELERATION_LIMIT = np.full(7, 20.0)
XARM7_JERK_LIMIT = np.full(7, 200.0)
XARM_GRIPPER_STROKE = 0.085


@dataclass(frozen=True)
class RobotModel:
    """A loadable robot description and the names the planner needs.

    Attributes:
        source: ``"menagerie"`` or ``"fallback"``.
        xml_path: the MJCF file.
        arm_joints: the 7 arm joint names, base to flange.
        arm_actuators: position actuators of the arm joints, same order.
        tcp_site: the tool-centre-point site (z axis = approach direction, y = closing axis).
        gripper_actuator: the gripper's actuator.
        gripper_open: gripper control for fully open.
        gripper_closed: gripper control for fully closed.
        finger_bodies: bodies that touch a grasped object.
        stroke: maximum jaw opening [m].
        home: ``(7,)`` home joint configuration [rad].
        velocity_limit: ``(7,)`` [rad/s].
        acceleration_limit: ``(7,)`` [rad/s^2].
        jerk_limit: ``(7,)`` [rad/s^3].
    """

    source: str
    xml_path: Path
    arm_joints: tuple[str, ...]
    arm_actuators: tuple[str, ...]
    tcp_site: str
    gripper_actuator: str
    gripper_open: float
    gripper_closed: float
    finger_bodies: tuple[str, ...]
    stroke: float
    home: np.ndarray
    velocity_limit: np.ndarray
    acceleration_limit: np.ndarray
    jerk_limit: np.ndarray

    def spec(self) -> mujoco.MjSpec:
        """A fresh ``MjSpec`` of the robot (not compiled)."""
        return mujoco.MjSpec.from_file(str(self.xml_path))

    def gripper_ctrl(self, opening: float) -> float:
        """Gripper control for a jaw opening [m] in ``[0, stroke]`` (linear in the control range)."""
        f = float(np.clip(opening / self.stroke, 0.0, 1.0))
        return self.gripper_closed + f * (self.gripper_open - self.gripper_closed)


# Arm upright-elbow posture with the tool pointing down in front of the base.
_HOME = np.array([0.0, -0.25, 0.0, 0.6, 0.0, 0.85, 0.0])


def fallback_xarm7() -> RobotModel:
    """The xArm7 model shipped with this package (see the module docstring)."""
    return RobotModel(
        source="fallback", xml_path=FALLBACK_XML, arm_joints=ARM_JOINTS,
        arm_actuators=tuple(f"act{i}" for i in range(1, 8)), tcp_site="link_tcp",
        gripper_actuator="gripper", gripper_open=XARM_GRIPPER_STROKE / 2, gripper_closed=0.0,
        finger_bodies=("left_finger", "right_finger"), stroke=XARM_GRIPPER_STROKE, home=_HOME.copy(),
        velocity_limit=XARM7_VELOCITY_LIMIT.copy(), acceleration_limit=XARM7_ACCELERATION_LIMIT.copy(),
        jerk_limit=XARM7_JERK_LIMIT.copy(),
    )


def _menagerie_xarm7(xml: Path) -> RobotModel:
    # Menagerie's xarm7.xml: actuators act1..act7, a tendon-driven gripper "gripper" with
    # control 0 (open) .. 255 (closed), finger pads on left/right_finger bodies.
    return RobotModel(
        source="menagerie", xml_path=xml, arm_joints=ARM_JOINTS,
        arm_actuators=tuple(f"act{i}" for i in range(1, 8)), tcp_site="link_tcp",
        gripper_actuator="gripper", gripper_open=0.0, gripper_closed=255.0,
        finger_bodies=("left_finger", "right_finger"), stroke=XARM_GRIPPER_STROKE, home=_HOME.copy(),
        velocity_limit=XARM7_VELOCITY_LIMIT.copy(), acceleration_limit=XARM7_ACCELERATION_LIMIT.copy(),
        jerk_limit=XARM7_JERK_LIMIT.copy(),
    )


def _menagerie_cache_dirs() -> list[Path]:
    explicit = os.environ.get("MENAGERIE_CACHE_DIR")
    if explicit:
        return [Path(explicit)]
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return [Path(base) / "mujoco_menagerie"]


def find_menagerie_xarm7(entry: str = "xarm7.xml") -> Path | None:
    """The Menagerie xArm7 MJCF on disk, or ``None``.

    Looks in ``$MENAGERIE_ROOT/ufactory_xarm7/`` first, then in the mujoco-menagerie
    package's cache (only completely published models, marked by ``.complete``).
    """
    root = os.environ.get("MENAGERIE_ROOT")
    if root:
        p = Path(root) / MENAGERIE_NAME / entry
        if p.is_file():
            return p
    for cache in _menagerie_cache_dirs():
        for d in sorted((cache / "models").glob(f"{MENAGERIE_NAME}-*")):
            if (d / MENAGERIE_SENTINEL).is_file() and (d / entry).is_file():
                return d / entry
    return None


def load_xarm7(prefer_menagerie: bool = True) -> RobotModel:
    """The xArm7 + gripper: Menagerie's when present (and usable), else the shipped fallback.

    A Menagerie file that exists but lacks the expected joints, TCP site or gripper
    actuator is rejected with an ``AssetError`` rather than silently replaced.
    """
    xml = find_menagerie_xarm7() if prefer_menagerie else None
    if xml is None:
        return fallback_xarm7()
    robot = _menagerie_xarm7(xml)
    check_robot(robot)
    return robot


def check_robot(robot: RobotModel) -> None:
    """Compiles ``robot`` and checks that every name the planner uses exists."""
    try:
        m = robot.spec().compile()
    except Exception as e:
        raise AssetError(f"robot model {robot.xml_path} does not compile: {e}") from e
    need = [(mujoco.mjtObj.mjOBJ_JOINT, n) for n in robot.arm_joints]
    need += [(mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in (*robot.arm_actuators, robot.gripper_actuator)]
    need += [(mujoco.mjtObj.mjOBJ_SITE, robot.tcp_site)]
    need += [(mujoco.mjtObj.mjOBJ_BODY, n) for n in robot.finger_bodies]
    missing = [n for t, n in need if mujoco.mj_name2id(m, t, n) < 0]
    if missing:
        raise AssetError(f"robot model {robot.xml_path} ({robot.source}) lacks {missing}")
