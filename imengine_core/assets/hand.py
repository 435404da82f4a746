"""A kinematic human right hand: 21-joint skeleton, joint limits, capsule skin.

It stands in for MANO where no MANO model files can be had: the same 21 joints
(wrist + 4 per finger, MANO/OpenPose order), anthropometric bone lengths of an
adult right hand (wrist crease to middle fingertip 18.6 cm), flexion/abduction
limits per joint, and a surface made of one capsule per bone plus a palm slab, so
it renders and has points to sample.

Hand frame H (origin at the wrist): +x distal (wrist towards the middle knuckle),
+y radial (towards the thumb), +z = x × y dorsal (out of the back of the hand).
For a right hand the palm faces -z. Finger flexion curls a finger towards the
palm (a positive rotation about the bone's local +y axis); abduction is a rotation
about the local +z axis (positive towards the thumb).

Joint order: 0 wrist; thumb 1 CMC, 2 MCP, 3 IP, 4 tip; index 5 MCP, 6 PIP, 7 DIP,
8 tip; middle 9-12; ring 13-16; pinky 17-20. Pose vector ``theta`` ``(20,)`` [rad]:
per finger (thumb, index, middle, ring, pinky) ``[base flexion, base abduction,
middle flexion, distal flexion]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from ..geometry.se3 import make_T, rot_y, rot_z, transform_points
from .primitives import concatenate

FINGERS = ("thumb", "index", "middle", "ring", "pinky")
N_JOINTS = 21
N_DOF = 20
PALM_LABEL = 0  # per-vertex labels: 0 palm, 1 thumb … 5 pinky
TIP_JOINTS = np.array([4, 8, 12, 16, 20])
DOF_NAMES = tuple(f"{f}_{j}" for f in FINGERS for j in ("flex0", "abd0", "flex1", "flex2"))

# Base joint (MCP; CMC for the thumb) positions in H [m] and the bone lengths
# (proximal, middle, distal incl. the pulp) [m]: adult right hand, middle
# finger 9.1 cm on a 9.5 cm palm (hand length 18.6 cm), after anthropometric
# tables of phalanx/metacarpal length ratios.
_BASE = np.array([
    [0.028, 0.022, -0.010],   # thumb CMC
    [0.091, 0.025, 0.000],    # index MCP
    [0.095, 0.004, 0.000],    # middle MCP
    [0.090, -0.015, 0.000],   # ring MCP
    [0.081, -0.032, -0.002],  # pinky MCP
])
_BONES = np.array([
    [0.046, 0.032, 0.028],    # thumb metacarpal, proximal, distal
    [0.041, 0.024, 0.021],
    [0.045, 0.026, 0.020],
    [0.042, 0.025, 0.020],
    [0.034, 0.019, 0.019],
])
# Capsule radii per bone [m] (finger thickness tapers distally).
_RADII = np.array([
    [0.0115, 0.0100, 0.0090],
    [0.0095, 0.0085, 0.0078],
    [0.0098, 0.0088, 0.0080],
    [0.0092, 0.0083, 0.0076],
    [0.0082, 0.0075, 0.0068],
])
# Rest direction of each finger's base frame in H: yaw (about z) and pitch (about y) [rad].
# The fingers splay slightly; the thumb points forwards-radially and down towards the palm.
_BASE_YAW = np.radians([48.0, 6.0, 0.0, -6.0, -13.0])
_BASE_PITCH = np.radians([25.0, 0.0, 0.0, 0.0, 0.0])
# Thumb roll about its own axis, so that its flexion swings it across the palm [rad].
_THUMB_ROLL = np.radians(-70.0)

# Joint limits [deg] per finger: base flexion, base abduction, middle flexion, distal flexion.
_LIMITS_DEG = np.array([
    [[-20.0, 60.0], [-30.0, 45.0], [-10.0, 60.0], [-15.0, 85.0]],   # thumb CMC flex/abd, MCP, IP
    [[-20.0, 90.0], [-20.0, 20.0], [0.0, 110.0], [0.0, 80.0]],      # index MCP flex/abd, PIP, DIP
    [[-20.0, 90.0], [-15.0, 15.0], [0.0, 110.0], [0.0, 80.0]],
    [[-20.0, 90.0], [-15.0, 15.0], [0.0, 110.0], [0.0, 80.0]],
    [[-20.0, 90.0], [-20.0, 20.0], [0.0, 110.0], [0.0, 80.0]],
])
LIMITS = np.radians(_LIMITS_DEG.reshape(N_DOF, 2))  # (20, 2) [rad]

# The palm: a rounded slab of half thickness PALM_HALF_THICKNESS [m].
PALM_HALF_THICKNESS = 0.013
SKIN_RGBA = (0.87, 0.66, 0.54, 1.0)


def _roll_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


class JointLimitError(ValueError):
    """A hand pose outside its joint limits."""


def check_limits(theta: np.ndarray, tol: float = 1e-9) -> None:
    """Raises ``JointLimitError`` naming the first joint of ``theta`` ``(20,)`` [rad] out of its limits."""
    theta = np.asarray(theta, dtype=float)
    if theta.shape != (N_DOF,):
        raise JointLimitError(f"theta: expected shape ({N_DOF},), got {theta.shape}")
    bad = np.flatnonzero((theta < LIMITS[:, 0] - tol) | (theta > LIMITS[:, 1] + tol))
    if bad.size:
        i = int(bad[0])
        raise JointLimitError(
            f"theta[{i}] ({DOF_NAMES[i]}) = {np.degrees(theta[i]):.1f} deg is outside "
            f"[{np.degrees(LIMITS[i, 0]):.0f}, {np.degrees(LIMITS[i, 1]):.0f}] deg"
        )


def clamp_to_limits(theta: np.ndarray) -> np.ndarray:
    """``theta`` ``(20,)`` [rad] clipped into the joint limits."""
    return np.clip(np.asarray(theta, dtype=float), LIMITS[:, 0], LIMITS[:, 1])


@dataclass(frozen=True)
class HandPose:
    """A posed hand: skeleton and bone frames in some frame F (world, camera…).

    Attributes:
        joints: ``(21, 3)`` joint positions [m].
        bone_frames: ``(15, 4, 4)`` frame of each bone (finger-major, proximal first):
            origin at the bone's proximal joint, +x along the bone.
        palm_frame: ``(4, 4)`` the hand frame H in F (``T_fh``).
    """

    joints: np.ndarray
    bone_frames: np.ndarray
    palm_frame: np.ndarray


def _base_frames() -> np.ndarray:
    """``(5, 4, 4)`` fixed frame of each finger's base joint in the hand frame."""
    T = np.zeros((5, 4, 4))
    for f in range(5):
        R0 = rot_z(_BASE_YAW[f]) @ rot_y(_BASE_PITCH[f])
        if f == 0:
            R0 = R0 @ _roll_x(_THUMB_ROLL)
        T[f] = make_T(R0, _BASE[f])
    return T


def _joint_frames(abd: np.ndarray, flex: np.ndarray) -> np.ndarray:
    """``(n, 4, 4)`` frames ``Rz(abd) Ry(flex)`` for angle arrays ``(n,)`` [rad] (one batched
    ``scipy`` call per axis: the same matrices as ``rot_z(abd) @ rot_y(flex)``)."""
    z = np.zeros((len(abd), 3))
    rz, ry = z.copy(), z.copy()
    rz[:, 2], ry[:, 1] = abd, flex
    M = np.zeros((len(abd), 4, 4))
    M[:, :3, :3] = Rotation.from_rotvec(rz).as_matrix() @ Rotation.from_rotvec(ry).as_matrix()
    M[:, 3, 3] = 1.0
    return M


_T_BASE = None


def forward_kinematics(theta: np.ndarray, T_fh: np.ndarray | None = None, check: bool = True) -> HandPose:
    """Joint positions and bone frames of pose ``theta`` ``(20,)`` [rad] with the hand frame at ``T_fh``.

    The five fingers are chained together, one ``(5, 4, 4)`` product per bone.

    Raises:
        JointLimitError: ``check`` and a joint angle outside its limits.
    """
    global _T_BASE
    if _T_BASE is None:
        _T_BASE = _base_frames()
    theta = np.asarray(theta, dtype=float)
    if check:
        check_limits(theta)
    T_fh = np.eye(4) if T_fh is None else np.asarray(T_fh, dtype=float)
    th = theta.reshape(5, 4)
    flex = th[:, [0, 2, 3]]
    abd = np.stack([th[:, 1], np.zeros(5), np.zeros(5)], axis=1)
    joints = np.zeros((N_JOINTS, 3))
    frames = np.zeros((5, 3, 4, 4))
    joints[1::4] = _BASE
    T = _T_BASE
    M = _joint_frames(abd.T.ravel(), flex.T.ravel()).reshape(3, 5, 4, 4)
    step = np.tile(np.eye(4), (5, 1, 1))
    for b in range(3):
        T = T @ M[b]
        frames[:, b] = T
        step[:, 0, 3] = _BONES[:, b]
        T = T @ step
        joints[2 + b::4] = T[:, :3, 3]
    joints_f = transform_points(T_fh, joints)
    frames_f = np.einsum("ij,bjk->bik", T_fh, frames.reshape(15, 4, 4))
    return HandPose(joints_f, frames_f, T_fh)


def bone_segments(pose: HandPose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Capsules of the fingers: start ``(15, 3)``, end ``(15, 3)`` [m] and radius ``(15,)`` [m]."""
    j = pose.joints
    starts = np.concatenate([j[1 + 4 * f: 4 + 4 * f] for f in range(5)])
    ends = np.concatenate([j[2 + 4 * f: 5 + 4 * f] for f in range(5)])
    return starts, ends, _RADII.reshape(-1).copy()


def palm_segments(pose: HandPose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The palm as capsules (wrist to each knuckle, and across the knuckles): start, end, radius."""
    T = pose.palm_frame
    wrist_l, wrist_r = np.array([0.012, 0.018, 0.0]), np.array([0.012, -0.022, 0.0])
    knuckles = _BASE[1:] - np.array([0.006, 0.0, 0.0])
    a = [wrist_l, wrist_r] + [wrist_l, wrist_l, wrist_r, wrist_r] + list(knuckles[:-1])
    b = [wrist_r, wrist_r] + list(knuckles) + list(knuckles[1:])
    starts, ends = np.array(a[: len(b)]), np.array(b)
    r = np.full(len(starts), PALM_HALF_THICKNESS)
    return transform_points(T, starts), transform_points(T, ends), r


def all_capsules(pose: HandPose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Finger and palm capsules together: start ``(M, 3)``, end ``(M, 3)``, radius ``(M,)`` [m]."""
    fa, fb, fr = bone_segments(pose)
    pa, pb, pr = palm_segments(pose)
    return np.concatenate([fa, pa]), np.concatenate([fb, pb]), np.concatenate([fr, pr])


def capsule_signed_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Signed distance [m] of ``points`` ``(N, 3)`` to the union of capsules ``(a, b, r)`` (negative inside)."""
    p = np.asarray(points, dtype=float)[:, None, :]
    ab = (b - a)[None]
    t = np.clip(np.sum((p - a[None]) * ab, axis=2) / np.maximum(np.sum(ab * ab, axis=2), 1e-18), 0.0, 1.0)
    d = np.linalg.norm(p - (a[None] + t[..., None] * ab), axis=2) - r[None]
    return d.min(axis=1)


@dataclass(frozen=True)
class HandSurface:
    """The hand's skin as one triangle mesh.

    Attributes:
        mesh: the capsules' surfaces concatenated (overlapping, each closed) [m].
        labels: ``(V,)`` int per-vertex part: 0 palm, 1 thumb … 5 pinky.
        bone: ``(V,)`` int capsule index each vertex belongs to (``all_capsules`` order).
    """

    mesh: trimesh.Trimesh
    labels: np.ndarray
    bone: np.ndarray


_TEMPLATE_CACHE: dict[tuple[int, int], trimesh.Trimesh] = {}


def _unit_capsule(count: tuple[int, int]) -> trimesh.Trimesh:
    if count not in _TEMPLATE_CACHE:
        m = trimesh.creation.capsule(height=1.0, radius=1.0, count=list(count))
        lo = m.bounds[0, 2]  # sphere centres at lo + 1 and lo + 2: move them to z = 0 and z = 1
        _TEMPLATE_CACHE[count] = trimesh.Trimesh(m.vertices - [0.0, 0.0, lo + 1.0], m.faces, process=False)
    return _TEMPLATE_CACHE[count]


def _capsule_mesh(a: np.ndarray, b: np.ndarray, r: float, count: tuple[int, int]) -> trimesh.Trimesh:
    """A capsule mesh from ``a`` to ``b`` of radius ``r``, by placing a unit template (fixed topology)."""
    tpl = _unit_capsule(count)
    v: np.ndarray = tpl.vertices.copy()
    L = float(np.linalg.norm(b - a))
    # Template: hemispheres of radius 1 around z = 0 and z = 1; stretch the cylinder part to L.
    z = v[:, 2]
    top = z > 0.5
    v = v * r
    v[:, 2] = np.where(top, (z - 1.0) * r + L, z * r)
    axis = (b - a) / max(L, 1e-12)
    # Rotation taking +z to axis.
    zc = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(zc, axis))
    if c < -1 + 1e-9:
        R = np.diag([1.0, -1.0, -1.0])
    else:
        k = np.cross(zc, axis)
        Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        R = np.eye(3) + Kx + Kx @ Kx / (1.0 + c)
    return trimesh.Trimesh(v @ R.T + a, tpl.faces, process=False)


def hand_surface(pose: HandPose, count: tuple[int, int] = (14, 8)) -> HandSurface:
    """Capsule skin of ``pose`` (fixed topology for a given ``count``), with per-vertex finger labels."""
    a, b, r = all_capsules(pose)
    meshes, labels, bone = [], [], []
    for i in range(len(a)):
        m = _capsule_mesh(a[i], b[i], float(r[i]), count)
        meshes.append(m)
        labels.append(np.full(len(m.vertices), 1 + i // 3 if i < 15 else PALM_LABEL))
        bone.append(np.full(len(m.vertices), i))
    mesh = concatenate(meshes)
    return HandSurface(mesh, np.concatenate(labels), np.concatenate(bone))


def fingertip_pads(pose: HandPose) -> np.ndarray:
    """``(5, 3)`` [m] pulp contact points: on each distal capsule's palmar side, 40 % of its radius from the tip."""
    pads = np.zeros((5, 3))
    for f in range(5):
        T = pose.bone_frames[3 * f + 2]
        r = _RADII[f, 2]
        local = np.array([_BONES[f, 2] - 0.4 * r, 0.0, -r])  # palmar side is -z of the bone frame
        pads[f] = (T @ np.append(local, 1.0))[:3]
    return pads


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    """``(20,)`` [m] lengths wrist→base and of the three bones of each finger (finger-major)."""
    j = np.asarray(joints)
    out = []
    for f in range(5):
        chain = [0, 1 + 4 * f, 2 + 4 * f, 3 + 4 * f, 4 + 4 * f]
        out += [float(np.linalg.norm(j[chain[k + 1]] - j[chain[k]])) for k in range(4)]
    return np.array(out)


def hand_length(joints: np.ndarray) -> float:
    """Wrist to middle fingertip [m] along the straightened chain (the anthropometric hand length)."""
    return float(bone_lengths(joints).reshape(5, 4)[2].sum())


@dataclass(frozen=True)
class HandModel:
    """A posed hand in frame F with its skin: what the editor draws and the estimator returns."""

    theta: np.ndarray
    T_fh: np.ndarray

    @cached_property
    def pose(self) -> HandPose:
        return forward_kinematics(self.theta, self.T_fh)

    @cached_property
    def surface(self) -> HandSurface:
        return hand_surface(self.pose)

    @property
    def joints(self) -> np.ndarray:
        return self.pose.joints

    def capsules(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return all_capsules(self.pose)
