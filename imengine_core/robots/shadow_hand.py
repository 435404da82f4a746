"""ShadowHand robot-hand model: loading, joint bookkeeping and keypoints.

Sources, in order of preference:

1. MuJoCo Menagerie's ``shadow_hand/right_hand.xml`` under ``$MENAGERIE_ROOT``
   (or ``~/.cache/mujoco-menagerie``), when present.
2. The Shadow Hand MJCF shipped with ``gymnasium-robotics`` (``envs/assets/hand``;
   24 hinge joints, 20 position actuators, the four distal joints coupled to the
   middle ones by fixed tendons). Only the package's files are read; the package
   itself is never imported.

The model is loaded with ``mujoco.MjSpec``; everything that is not the hand (the
gym env's floor, target sites, lights) is removed. The hand's root body becomes a
mocap body, so a grasp search drives the floating wrist kinematically with 6 DoF
(``set_wrist``); the two wrist hinges are locked at zero by joint equalities so
the wrist frame is rigid with the forearm.

Frames: the robot wrist frame ``r`` is the palm body frame (at zero wrist hinges);
``T_wr`` maps it into the world. Keypoints follow the human 21-joint order
(wrist, then thumb, index, middle, ring, little with 4 points each: base/MCP, PIP,
DIP, tip); each is a site added on the corresponding robot body.

Only the gymnasium-robotics model's body names are mapped here; a Menagerie model
is recognised and reported as unsupported rather than silently mis-mapped.
"""

from __future__ import annotations

import importlib.util
import os
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from ..errors import AssetError
from ..geometry.se3 import inv_T, make_T, quat_wxyz_from_R

FINGERS = ("thumb", "index", "middle", "ring", "little")
GYM_PREFIX = "robot0:"

# Human joint -> (robot body, offset in that body [m]). Order: wrist, thumb(4),
# index(4), middle(4), ring(4), little(4); each finger base/MCP, PIP, DIP, tip.
_GYM_KEYPOINTS: tuple[tuple[str, tuple[float, float, float]], ...] = (
    ("wrist", (0.0, 0.0, 0.0)),
    ("thbase", (0.0, 0.0, 0.0)), ("thhub", (0.0, 0.0, 0.0)), ("thdistal", (0.0, 0.0, 0.0)),
    ("thdistal", (0.0, 0.0, 0.0275)),
    ("ffknuckle", (0.0, 0.0, 0.0)), ("ffmiddle", (0.0, 0.0, 0.0)), ("ffdistal", (0.0, 0.0, 0.0)),
    ("ffdistal", (0.0, 0.0, 0.026)),
    ("mfknuckle", (0.0, 0.0, 0.0)), ("mfmiddle", (0.0, 0.0, 0.0)), ("mfdistal", (0.0, 0.0, 0.0)),
    ("mfdistal", (0.0, 0.0, 0.026)),
    ("rfknuckle", (0.0, 0.0, 0.0)), ("rfmiddle", (0.0, 0.0, 0.0)), ("rfdistal", (0.0, 0.0, 0.0)),
    ("rfdistal", (0.0, 0.0, 0.026)),
    ("lfknuckle", (0.0, 0.0, 0.0)), ("lfmiddle", (0.0, 0.0, 0.0)), ("lfdistal", (0.0, 0.0, 0.0)),
    ("lfdistal", (0.0, 0.0, 0.026)),
)
_GYM_TIP_BODIES = ("thdistal", "ffdistal", "mfdistal", "rfdistal", "lfdistal")
_GYM_FINGER_OF_PREFIX = {"th": 0, "ff": 1, "mf": 2, "rf": 3, "lf": 4}
_GYM_WRIST_JOINTS = ("WRJ1", "WRJ0")
# Distal joint -> middle joint it follows through the fixed tendon ``T_xxJ1c``
# (0.00705 q0 - 0.00805 q1 ≈ 0): q0 = (0.00805 / 0.00705) q1.
_GYM_COUPLING = {"FFJ0": "FFJ1", "MFJ0": "MFJ1", "RFJ0": "RFJ1", "LFJ0": "LFJ1"}
_GYM_COUPLING_RATIO = 0.00805 / 0.00705
# Grasp points in the palm frame [m] used to find each joint's closing direction:
# in front of the palm (fingers flex towards -y). A finger's point lies in front of
# its own base (so sideways joints do not count as closing); the thumb's is the
# middle of the palm, where it opposes the fingers.
_FINGER_GRASP_OFFSET = np.array([0.0, -0.05, 0.04])
_THUMB_GRASP_POINT = np.array([0.0, -0.04, 0.09])


@dataclass
class ShadowHand:
    """A loaded robot hand and its bookkeeping.

    Attributes:
        spec: the hand alone as an ``MjSpec`` (root = mocap body), to attach to scenes.
        model: the compiled hand alone (for kinematics).
        source: where the MJCF came from (``gymnasium-robotics <version>: <path>``).
        prefix: the model's name prefix (``robot0:``).
        root_body: the mocap root body name.
        palm_body: the wrist-frame body name.
        joint_names: all hinge joints ``(nj,)`` (wrist hinges included).
        actuated_joints: joints with an actuator, in actuator order.
        finger_joints: the hand joints of a grasp vector ``q`` (all but the wrist hinges).
        q_lower, q_upper: limits of ``finger_joints`` [rad].
        closing_dir: ``(nq,)`` in ``{-1, 0, +1}``: the sign that curls a joint's finger
            towards the palm (0 for abduction / sideways joints).
        coupled: ``(nq,)`` bool: joints driven through a tendon from another joint
            (no actuator; ``q`` follows ``coupling_source`` times ``coupling_ratio``).
        coupling_source: ``(nq,)`` index into ``q`` of the driving joint, -1 if none.
        coupling_ratio: ``(nq,)`` ratio of the coupling.
        finger_of_joint: ``(nq,)`` finger index 0..4 (thumb..little) of each joint.
        tip_bodies: the 5 fingertip (distal) body names, thumb..little.
        T_root_r: ``(4, 4)`` palm frame in the root frame at zero wrist hinges.
        n_keypoints: 21.
    """

    spec: mujoco.MjSpec
    model: mujoco.MjModel
    source: str
    prefix: str
    root_body: str
    palm_body: str
    joint_names: list[str]
    actuated_joints: list[str]
    finger_joints: list[str]
    q_lower: np.ndarray
    q_upper: np.ndarray
    closing_dir: np.ndarray
    coupled: np.ndarray
    coupling_source: np.ndarray
    coupling_ratio: np.ndarray
    finger_of_joint: np.ndarray
    tip_bodies: list[str]
    T_root_r: np.ndarray
    n_keypoints: int = 21
    _data: mujoco.MjData | None = field(default=None, repr=False)

    @property
    def nq(self) -> int:
        """Number of hand joints in a grasp vector ``q``."""
        return len(self.finger_joints)

    def couple(self, q: np.ndarray) -> np.ndarray:
        """Returns ``q (nq,)`` clipped to limits with coupled joints set from their source."""
        q = np.clip(np.asarray(q, dtype=float), self.q_lower, self.q_upper)
        src = self.coupling_source[self.coupled]
        q[self.coupled] = np.clip(q[src] * self.coupling_ratio[self.coupled], self.q_lower[self.coupled],
                                  self.q_upper[self.coupled])
        return q

    def keypoints_r(self, q: np.ndarray) -> np.ndarray:
        """Forward kinematics of the 21 keypoints in the wrist frame.

        Args:
            q: hand joints ``(nq,)`` [rad] (used as given: call ``couple`` first if needed).

        Returns:
            ``(21, 3)`` keypoints [m] in the wrist (palm) frame ``r``.
        """
        m = self.model
        if self._data is None:
            self._data = mujoco.MjData(m)
        d = self._data
        d.qpos[:] = 0.0
        d.qpos[self._q_adr] = q
        mujoco.mj_kinematics(m, d)
        R_wp = d.xmat[self._palm_id].reshape(3, 3)
        return (d.site_xpos[self._kp_site_ids] - d.xpos[self._palm_id]) @ R_wp

    def keypoints_w(self, T_wr: np.ndarray, q: np.ndarray) -> np.ndarray:
        """The 21 keypoints ``(21, 3)`` [m] in the world for wrist pose ``T_wr``."""
        return self.keypoints_r(q) @ T_wr[:3, :3].T + T_wr[:3, 3]

    def T_w_root(self, T_wr: np.ndarray) -> np.ndarray:
        """Mocap root pose that puts the wrist (palm) frame at ``T_wr``."""
        return T_wr @ inv_T(self.T_root_r)

    # Filled by ``load_shadow_hand``.
    _q_adr: np.ndarray | None = field(default=None, repr=False)
    _palm_id: int = field(default=-1, repr=False)
    _kp_site_ids: np.ndarray | None = field(default=None, repr=False)


def menagerie_shadow_hand() -> Path | None:
    """Path of Menagerie's ``shadow_hand/right_hand.xml`` if a Menagerie checkout is present."""
    roots = [os.environ.get("MENAGERIE_ROOT"), str(Path.home() / ".cache" / "mujoco-menagerie")]
    for root in roots:
        if root and (Path(root) / "shadow_hand" / "right_hand.xml").is_file():
            return Path(root) / "shadow_hand" / "right_hand.xml"
    return None


def gym_shadow_hand() -> tuple[Path, str]:
    """Path of gymnasium-robotics' hand ``reach.xml`` and the package version (not imported)."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or spec.origin is None:
        raise AssetError("no ShadowHand model: set MENAGERIE_ROOT or install gymnasium-robotics")
    path = Path(spec.origin).parent / "envs" / "assets" / "hand" / "reach.xml"
    if not path.is_file():
        raise AssetError(f"gymnasium-robotics has no hand model at {path}")
    try:
        from importlib.metadata import PackageNotFoundError, version
        ver = version("gymnasium-robotics")
    except PackageNotFoundError:  # metadata missing: still usable, version unknown
        ver = "unknown"
    return path, ver


def _strip_to_hand(spec: mujoco.MjSpec, prefix: str) -> None:
    """Removes every world child that is not the hand (floor, targets, lights)."""
    wb = spec.worldbody
    for g in list(wb.geoms):
        spec.delete(g)
    for light in list(wb.lights):
        spec.delete(light)
    for s in list(wb.sites):
        spec.delete(s)
    for b in list(wb.bodies):
        if not b.name.startswith(prefix):
            spec.delete(b)


def _closing_directions(hand: ShadowHand, q_mid: np.ndarray) -> np.ndarray:
    """Sign per joint that moves its finger's tip towards the palm grasp point (0: sideways)."""
    eps = 0.05
    kp_tip = np.array([4, 8, 12, 16, 20])
    kp0 = hand.keypoints_r(q_mid)
    goal = [_THUMB_GRASP_POINT] + [kp0[tip - 3] + _FINGER_GRASP_OFFSET for tip in kp_tip[1:]]
    dirs = np.zeros(hand.nq)
    rates = np.zeros(hand.nq)
    for j in range(hand.nq):
        tip = kp_tip[hand.finger_of_joint[j]]
        qa, qb = q_mid.copy(), q_mid.copy()
        qa[j] -= eps
        qb[j] += eps
        g = goal[hand.finger_of_joint[j]]
        da = np.linalg.norm(hand.keypoints_r(qa)[tip] - g)
        db = np.linalg.norm(hand.keypoints_r(qb)[tip] - g)
        rates[j] = (db - da) / (2 * eps)
    for f in range(5):
        js = np.where(hand.finger_of_joint == f)[0]
        # Joints moving the tip at under 30 % of the finger's fastest curling rate are
        # sideways (abduction): no closing direction.
        big = np.abs(rates[js]) >= 0.3 * np.abs(rates[js]).max()
        dirs[js[big]] = -np.sign(rates[js[big]])
    # A coupled joint closes with the joint that drives it.
    dirs[hand.coupled] = dirs[hand.coupling_source[hand.coupled]] * np.sign(hand.coupling_ratio[hand.coupled])
    return dirs


# Position-servo stiffness of the finger actuators [N·m/rad]. The gym model's kp = 1 reaches its
# force limits (0.7-2.4 N·m, kept as they are: the motors' limits) only at ~1 rad of tracking
# error, and the targets are clipped to the joint ranges, so a hand closing on an object near a
# joint limit could not squeeze at all; with kp = 10 the limit is reached within ~0.1 rad.
FINGER_SERVO_KP = 10.0


# Solver option and sizes the gym env's MJCF sets for its own task. A scene the hand is attached to
# keeps its own values of these; left on the hand, every ``MjSpec.attach`` would report each one as
# an attach conflict on stdout.
_ENV_SIZES = ("njmax", "nconmax", "nuser_actuator", "nuser_body", "nuser_cam", "nuser_geom", "nuser_jnt",
              "nuser_sensor", "nuser_site", "nuser_tendon")


def _drop_env_sizes(spec: mujoco.MjSpec) -> None:
    """Resets the gym env's solver iterations and sizes to MuJoCo's defaults (what scenes keep)."""
    fresh = mujoco.MjSpec()
    spec.option.iterations = fresh.option.iterations
    for name in _ENV_SIZES:
        setattr(spec, name, getattr(fresh, name))


def load_shadow_hand(finger_kp: float | None = FINGER_SERVO_KP) -> ShadowHand:
    """Loads the right ShadowHand as a floating (mocap) hand.

    Args:
        finger_kp: position-servo gain [N·m/rad] of the finger actuators (``None``: the model's own).

    Returns:
        ``ShadowHand`` with the spec, compiled model and joint bookkeeping.

    Raises:
        AssetError: when no model is available, or the Menagerie model is found
            (its keypoint mapping is not defined here).
    """
    men = menagerie_shadow_hand()
    if men is not None:
        raise AssetError(f"Menagerie ShadowHand found at {men}, but only the gymnasium-robotics "
                         "model's keypoints are mapped; unset MENAGERIE_ROOT to use it")
    path, ver = gym_shadow_hand()
    p = GYM_PREFIX
    spec = mujoco.MjSpec.from_file(str(path))
    _strip_to_hand(spec, p)
    spec.modelname = "shadow_hand"
    _drop_env_sizes(spec)
    root = spec.body(p + "hand mount")
    root.mocap = True
    # Lock the wrist hinges at 0: the floating mocap root provides the wrist's 6 DoF.
    for jn in _GYM_WRIST_JOINTS:
        spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name1=p + jn, data=[0.0] * 12,
                          objtype=mujoco.mjtObj.mjOBJ_JOINT, name=f"{p}lock_{jn}")
    # Gravity compensation for the hand links: the real hand is held by an arm, and
    # the position servos should not fight the links' weight.
    for b in root.find_all(mujoco.mjtObj.mjOBJ_BODY):
        b.gravcomp = 1.0
    if finger_kp is not None:
        for a in spec.actuators:
            if a.name[len(p):].startswith("A_WR"):
                continue
            a.gainprm[0] = finger_kp
            a.biasprm[1] = -finger_kp
    for i, (body, off) in enumerate(_GYM_KEYPOINTS):
        spec.body(p + body).add_site(name=f"{p}kp{i:02d}", pos=list(off), size=[0.004, 0, 0], group=5)
    model = spec.compile()

    joint_names = [model.joint(j).name for j in range(model.njnt)]
    actuated = [model.joint(model.actuator_trnid[a, 0]).name for a in range(model.nu)]
    finger = [n for n in joint_names if n[len(p):] not in _GYM_WRIST_JOINTS]
    jids = np.array([model.joint(n).id for n in finger])
    lo, hi = model.jnt_range[jids, 0].copy(), model.jnt_range[jids, 1].copy()
    short = [n[len(p):] for n in finger]
    coupled = np.array([s in _GYM_COUPLING for s in short])
    src = np.array([short.index(_GYM_COUPLING[s]) if s in _GYM_COUPLING else -1 for s in short])
    ratio = np.where(coupled, _GYM_COUPLING_RATIO, 0.0)
    finger_of = np.array([_GYM_FINGER_OF_PREFIX[s[:2].lower()] for s in short])

    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    root_id, palm_id = model.body(p + "hand mount").id, model.body(p + "palm").id
    T_w_root = make_T(d.xmat[root_id].reshape(3, 3), d.xpos[root_id])
    T_w_palm = make_T(d.xmat[palm_id].reshape(3, 3), d.xpos[palm_id])

    hand = ShadowHand(
        spec=spec, model=model, source=f"gymnasium-robotics {ver}: {path}", prefix=p,
        root_body=p + "hand mount", palm_body=p + "palm", joint_names=joint_names, actuated_joints=actuated,
        finger_joints=finger, q_lower=lo, q_upper=hi, closing_dir=np.zeros(len(finger)), coupled=coupled,
        coupling_source=src, coupling_ratio=ratio, finger_of_joint=finger_of,
        tip_bodies=[p + b for b in _GYM_TIP_BODIES], T_root_r=inv_T(T_w_root) @ T_w_palm,
    )
    hand._q_adr = model.jnt_qposadr[jids]
    hand._palm_id = palm_id
    hand._kp_site_ids = np.array([model.site(f"{p}kp{i:02d}").id for i in range(len(_GYM_KEYPOINTS))])
    hand.closing_dir = _closing_directions(hand, hand.couple(np.clip(np.zeros(len(finger)), lo, hi)))
    return hand


def set_wrist(model: mujoco.MjModel, data: mujoco.MjData, mocap_id: int, T_w_root: np.ndarray) -> None:
    """Puts the hand's mocap root at ``T_w_root`` (world pose of the root body)."""
    data.mocap_pos[mocap_id] = T_w_root[:3, 3]
    data.mocap_quat[mocap_id] = quat_wxyz_from_R(T_w_root[:3, :3])
