"""The functional human grasp the simulated grasp editor draws: per-category specs and the hand fit.

``GRASP_SPECS`` states each category's functional grasp on the object's annotations (the
paper's grasp descriptions: pistol grip with the index on the drill's trigger, index on the
pump button or the sprayer's trigger, fingers round the glass stem below the bowl, fingers
wrapping the cup body with the thumb opposite). ``fit_grasp`` places the kinematic right hand
(``assets/hand.py``) in it by least squares over the wrist pose and the 20 joint angles:
fingertip pads on the annotated functional regions, every capsule of the hand outside the
object's collision pieces, a weak prior towards the category's pre-shape; the hand's approach
side is drawn at random where the object allows. Fits that penetrate the object by more than
``MAX_PENETRATION`` are rejected.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from ..assets import hand as H
from ..assets.asset import Annotations, Asset
from ..assets.primitives import concatenate
from ..edit.protocol import EditError
from ..geometry.se3 import make_T
from ..perception.hand_refine import ObjectSDF

MAX_PENETRATION = 0.002  # [m]
CONTACT_TOL = 0.003  # a pad within this of a region touches it [m]
BEARING_TOL = np.radians(5.0)  # a pad this far outside its bearing window still counts as on its side [rad]
# Accepted fits after which a fit stops (``fit_grasp``; its starts are the spec's ``starts``).
FIT_KEEP = 2
# A pad outside its bearing window costs as much per degree as 3 mm off its target.
_BEARING_SCALE = np.radians(1.0)
_CLEARANCE = 0.0008  # capsules are kept this far outside the object [m]
# Balls of the capsule radius at this many points per capsule cover the capsule to within
# r - sqrt(r^2 - (L / 2(n-1))^2) < 0.5 mm for the hand's bones.
_SAMPLES_PER_BONE = 11


@dataclass(frozen=True)
class FingerTarget:
    """Where one finger's pad goes: an annotation point (``point``) or a region (``region``).

    ``required`` targets make the grasp functional (the paper's grasp description: the index on
    the trigger, the thumb opposite the fingers on a cup) and decide whether a fit is accepted;
    the others support the grasp and are pulled towards their regions all the same.

    ``bearing_deg``, when given, also fixes the side of the object the pad is on: its azimuth
    about the grip axis through the grip point, measured in the spec's hand frame from the
    back-of-hand direction (+z, 0°, where the palm lies) towards the distal direction (+x,
    +90°, where the curled fingers end); the pad must lie within ``bearing_tol_deg`` of it
    (a thumb on the far side from the fingers: a negative bearing).
    """

    finger: str
    region: str
    point: str | None = None
    bearing_deg: float | None = None
    bearing_tol_deg: float = 25.0
    required: bool = True


@dataclass(frozen=True)
class GraspSpec:
    """A category's functional grasp, stated on the object's annotations.

    Attributes:
        grip_point: annotation point the palm is placed against.
        grip_axis: object-frame axis the fingers stack along (index above pinky).
        approach: object-frame direction from the grip to the back of the hand, or ``None``
            for rotationally symmetric objects (drawn facing the camera ± ``approach_jitter_deg``).
        tilt_deg: rotation of the fingers' direction towards the grip axis [deg].
        targets: fingertip targets.
        preshape: ``(20,)`` initial and prior joint angles [rad].
        approach_jitter_deg: half range of the drawn approach about the grip axis [deg].
        palm_shift: ``(2,)`` shift [m] of the palm centre from the grip point along the
            hand's distal (+x) and radial (+y) axes: where the palm sits so that the
            fingers, stacked along the grip axis, reach their targets.
        standoffs: palm-to-surface gaps [m] the fit starts from, in turn (multi-start).
        solid: fit against the convex hull of the collision pieces: a hand holding a hollow,
            thin-walled object (a paper cup) stays outside its outer surface, whereas against the
            wall pieces a start could end with a finger through the wall, the skin's vertices on
            both sides of it and little penetration measured.
        starts: most starts of a fit (``fit_grasp``).
        opposition_deg: when given, the thumb pad's direction about the grip axis must be at
            least this far from the mean direction of the other fingers' required pads (the
            paper cup's wrap rule, ``evaluation.functional``, asks 90 deg; a fit is accepted
            within ``BEARING_TOL`` of it).
    """

    grip_point: str
    grip_axis: str
    approach: tuple | None
    tilt_deg: float
    targets: tuple
    preshape: np.ndarray
    approach_jitter_deg: float = 30.0
    palm_shift: tuple = (0.0, 0.0)
    standoffs: tuple = (0.004, 0.012)
    solid: bool = False
    starts: int = 8
    opposition_deg: float | None = None


def _preshape(finger_flex: tuple, thumb: tuple, index: tuple | None = None) -> np.ndarray:
    th = np.zeros((5, 4))
    th[0] = np.radians(thumb)
    for f in (1, 2, 3, 4):
        th[f] = np.radians([finger_flex[0], 0.0, finger_flex[1], finger_flex[2]])
    if index is not None:
        th[1] = np.radians([index[0], 0.0, index[1], index[2]])
    return H.clamp_to_limits(th.reshape(-1))


_WRAP = (55.0, 70.0, 35.0)
# Starts per fit (``GraspSpec.starts``): enough that a fit with none accepted is rarer than 1 in 1000.
# Share of single starts accepted, on two BLAS builds: drill 10/12, 8/12, wine glass 9/12, 8/12
# (8 starts); sprayer 7/12, 4/12, spray bottle 3/12, 5/12, cup 14/32 (16 starts).
# Hand frame: +x distal, +y radial (thumb side), +z dorsal. ``approach`` is where the back of
# the hand faces; ``grip_axis`` is the hand's +y, so the index is the finger nearest its tip.
GRASP_SPECS: dict[str, GraspSpec] = {
    # Pistol grip: palm on the handle's right side (-y), fingers forward round its front,
    # the index (top finger) on the trigger.
    "power_drill": GraspSpec(
        "grip_center", "grip_axis", (0.0, -1.0, 0.0), 0.0,
        (FingerTarget("index", "trigger", "trigger_center"), FingerTarget("middle", "handle"),
         FingerTarget("ring", "handle", required=False), FingerTarget("pinky", "handle", required=False),
         FingerTarget("thumb", "handle", required=False)),
        _preshape(_WRAP, (35.0, 25.0, 20.0, 20.0), index=(35.0, 45.0, 20.0)),
    ),
    # The same pistol grip on the sprayer's neck: palm on its right side, the index hooked on the
    # trigger's front face, middle and thumb round the neck; ring and pinky rest on the shoulder.
    "trigger_sprayer": GraspSpec(
        "grip_center", "grip_axis", (0.0, -1.0, 0.0), 0.0,
        (FingerTarget("index", "trigger", "trigger_center"), FingerTarget("middle", "neck_grip"),
         FingerTarget("thumb", "neck_grip", required=False)),
        _preshape(_WRAP, (35.0, 25.0, 20.0, 20.0), index=(35.0, 45.0, 20.0)),
        palm_shift=(-0.02, -0.022), standoffs=(0.004, 0.010, 0.018), starts=16,
    ),
    # Fingers round the upper body, thumb opposite, index over the top on the pump button. The
    # hand is tilted 50 deg (fingers rising towards the pump, the wrist extended as a person's
    # is): with the fingers horizontal the index (abduction within 20 deg) reaches the button
    # only with the whole hand raised to the shoulder, where the middle and ring fingers curl in
    # the air beside the collar, 5-10 mm off the bottle; tilted, the palm lies on the upper
    # body, the middle, ring and little fingers wrap it and the index rises to the button.
    "spray_bottle": GraspSpec(
        "body_center", "up", None, 50.0,
        (FingerTarget("index", "pump_button", "button_center"), FingerTarget("middle", "body"),
         FingerTarget("ring", "body", required=False), FingerTarget("thumb", "body")),
        _preshape(_WRAP, (35.0, 25.0, 20.0, 20.0), index=(20.0, 30.0, 20.0)),
        approach_jitter_deg=20.0, palm_shift=(0.0, 0.025), standoffs=(0.010, 0.004), starts=16,
    ),
    # Pinch round the stem just below the bowl: index and middle on one side, thumb on the
    # other, the ring finger lower on the stem; the fingers horizontal, the glass upright.
    "wine_glass": GraspSpec(
        "stem_top", "up", None, 0.0,
        (FingerTarget("index", "stem"), FingerTarget("middle", "stem"), FingerTarget("ring", "stem", required=False),
         FingerTarget("thumb", "stem")),
        _preshape((50.0, 70.0, 40.0), (40.0, 20.0, 20.0, 20.0)),
        approach_jitter_deg=20.0, palm_shift=(-0.02, -0.03), standoffs=(0.025, 0.035, 0.045),
    ),
    # Side wrap: four fingers round the body, the thumb on the opposite side (the paper's cup
    # description): the index and middle curl round the distal side of the cup (bearing
    # 75-145 deg from the palm), the thumb curls in on the proximal side (-85 to -15 deg; the
    # hand's thumb cannot reach further round a 7 cm cup), so that thumb and fingers face each
    # other across the cup; the thumb's pre-shape starts it on that side. Fitted against the
    # cup's convex hull (``solid``), with the thumb at least 95 deg round from the fingers.
    "paper_cup": GraspSpec(
        "body_center", "up", None, 0.0,
        (FingerTarget("index", "body", bearing_deg=110.0, bearing_tol_deg=35.0),
         FingerTarget("middle", "body", bearing_deg=110.0, bearing_tol_deg=35.0),
         FingerTarget("ring", "body"), FingerTarget("pinky", "body"),
         FingerTarget("thumb", "body", bearing_deg=-50.0, bearing_tol_deg=35.0)),
        _preshape((45.0, 50.0, 25.0), (55.0, -15.0, 50.0, 60.0)),
        approach_jitter_deg=20.0, palm_shift=(-0.015, 0.02), standoffs=(0.002, 0.008), solid=True, starts=16,
        opposition_deg=95.0,
    ),
}
_FINGER_INDEX = {f: i for i, f in enumerate(H.FINGERS)}


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _capsule_samples(pose: H.HandPose) -> tuple[np.ndarray, np.ndarray]:
    a, b, r = H.all_capsules(pose)
    t = np.linspace(0.0, 1.0, _SAMPLES_PER_BONE)
    pts = a[:, None] + t[None, :, None] * (b - a)[:, None]
    return pts.reshape(-1, 3), np.repeat(r, _SAMPLES_PER_BONE)


@dataclass
class GraspFit:
    """A fitted hand in the object frame: pose, residual facts."""

    theta: np.ndarray
    T_oh: np.ndarray
    penetration: float
    target_errors: dict
    cost: float
    starts: int = 1
    bearing_errors: dict = dataclasses.field(default_factory=dict)
    surface_gaps: dict = dataclasses.field(default_factory=dict)
    accepted: int = 0
    required: tuple = ()
    opposition_error: float = 0.0

    @property
    def ok(self) -> bool:
        """The acceptance criterion: at most ``MAX_PENETRATION`` deep in the object, and every
        required pad within ``CONTACT_TOL`` of its region and on its side (``bearing_deg``), and the
        thumb opposite the fingers where the spec asks it (``opposition_deg``)."""
        req = self.required or tuple(self.target_errors)
        return (self.penetration <= MAX_PENETRATION and max(self.target_errors[f] for f in req) <= CONTACT_TOL
                and max((self.bearing_errors.get(f, 0.0) for f in req), default=0.0) <= BEARING_TOL
                and self.opposition_error <= BEARING_TOL)


def _hand_frame(spec: GraspSpec, ann: Annotations, approach_o, rng) -> np.ndarray:
    """``R_oh`` of the spec: +y along the grip axis, +z (back of the hand) along the approach."""
    a = _unit(ann.axes[spec.grip_axis])
    if spec.approach is not None:
        n = _unit(spec.approach)
    else:
        base = _unit(approach_o) if approach_o is not None else np.array([1.0, 0.0, 0.0])
        phi = np.radians(rng.uniform(-spec.approach_jitter_deg, spec.approach_jitter_deg))
        n = _unit(Rotation.from_rotvec(a * phi).apply(base))
    n = _unit(n - a * np.dot(n, a))
    z_h, y_h = n, a
    x_h = np.cross(y_h, z_h)
    if spec.tilt_deg:
        x_h = Rotation.from_rotvec(z_h * np.radians(spec.tilt_deg)).apply(x_h)
        y_h = np.cross(z_h, x_h)
    return np.stack([x_h, y_h, z_h], axis=1)


def fit_sdf(asset: Asset, category: str) -> ObjectSDF:
    """The SDF (object frame) a fit of ``category`` keeps the hand outside of: the collision
    pieces, or their convex hull for a ``solid`` spec."""
    spec = GRASP_SPECS.get(category)
    if spec is not None and spec.solid:
        hull = concatenate(list(asset.collision)).convex_hull
        return ObjectSDF(dataclasses.replace(asset, collision=[hull]), np.eye(4))
    return ObjectSDF(asset, np.eye(4))


def fit_grasp(asset: Asset, category: str, rng: np.random.Generator, approach_o: np.ndarray | None = None,
              sdf: ObjectSDF | None = None, starts: int | None = None, keep: int = FIT_KEEP) -> GraspFit:
    """Fits the category's functional grasp to ``asset`` (object frame) from several seeded starts.

    Each start draws, from its own child of ``rng``, the hand's approach (within the spec's
    jitter, for symmetric objects) and a small wrist perturbation, and places the palm
    against the object at the spec's grip point (shifted by ``palm_shift`` in the hand frame)
    at one of the spec's ``standoffs`` (in turn). Two least-squares stages then run over the
    wrist pose and the 20 joint angles: (A) fingertip pads onto their targets with a soft
    non-penetration term, (B) the same with the penetration term 10x stiffer and pad errors
    below 1 mm forgiven.

    Acceptance criterion (``GraspFit.ok``): the hand penetrates the object by at most
    ``MAX_PENETRATION``, every required pad (``FingerTarget.required``) is within ``CONTACT_TOL``
    of its region and within its bearing window. A least-squares landing depends on the floating-point path (BLAS
    kernel, SIMD level) and on the convex decomposition, so no single start is trusted: the
    starts run until ``keep`` fits are accepted (or all ``starts`` ran), and the accepted fit
    of least cost is returned; when none is accepted, the one of least (penetration, cost).

    Args:
        asset: the grasp object.
        category: key of ``GRASP_SPECS``.
        rng: random source; start ``k`` uses the ``k``-th spawned child, so a start's draws
            do not depend on how the earlier ones landed.
        approach_o: for symmetric objects, the horizontal direction (object frame) the back of
            the hand faces (e.g. towards the camera); ignored where the spec fixes it.
        sdf: the SDF (object frame) the hand is kept outside of (default ``fit_sdf``).
        starts: most starts run (default: the spec's ``starts``).
        keep: accepted fits after which the search stops.

    Returns:
        The fit; ``starts`` says how many starts ran and ``accepted`` how many were accepted;
        ``penetration`` is the max depth [m] of hand surface vertices inside the object;
        ``surface_gaps`` the targeted pads' signed distances [m] to the object's surface (a
        region is a box, so a pad on a round body's region may still be off its surface).
    """
    if category not in GRASP_SPECS:
        raise EditError(f"grasp_category: unknown '{category}'; known: {', '.join(GRASP_SPECS)}")
    starts = GRASP_SPECS[category].starts if starts is None else starts
    if starts < 1 or keep < 1:
        raise ValueError(f"fit_grasp: starts and keep must be >= 1, got {starts}, {keep}")
    spec = GRASP_SPECS[category]
    ann: Annotations = asset.annotations
    for t in spec.targets:
        if t.region not in ann.regions or (t.point and t.point not in ann.points):
            raise EditError(f"asset '{asset.kind}' lacks annotation '{t.point or t.region}' for grasp '{category}'")
    sdf = sdf or fit_sdf(asset, category)
    accepted: list[GraspFit] = []
    rejected: list[GraspFit] = []
    for k, start_rng in enumerate(rng.spawn(starts)):
        gap = spec.standoffs[k % len(spec.standoffs)]
        fit = _fit_from_start(spec, ann, sdf, approach_o, gap, start_rng)
        (accepted if fit.ok else rejected).append(fit)
        if len(accepted) >= keep:
            break
    if accepted:
        best = min(accepted, key=lambda f: f.cost)
    else:
        best = min(rejected, key=lambda f: (f.penetration, f.cost))
    best.starts, best.accepted = len(accepted) + len(rejected), len(accepted)
    return best


def _fit_from_start(spec: GraspSpec, ann: Annotations, sdf: ObjectSDF, approach_o: np.ndarray | None,
                    gap: float, rng: np.random.Generator) -> GraspFit:
    """One start of ``fit_grasp``: the palm ``gap`` [m] off the object, stages (A) and (B)."""
    R_oh = _hand_frame(spec, ann, approach_o, rng)
    n = R_oh[:, 2]
    c = ann.points[spec.grip_point] + R_oh[:, :2] @ np.asarray(spec.palm_shift, dtype=float)
    # Distance from the (shifted) grip point out to the object's outermost surface along n
    # (the last crossing: a cup's wall, not its hollow inside).
    s = np.linspace(0.0, 0.15, 301)
    sd = sdf.query(c[None] + s[:, None] * n[None])
    inside = np.flatnonzero(sd <= 0)
    reach = float(s[inside[-1]]) if inside.size else float(s[np.argmin(sd)])
    palm_local = np.array([0.055, 0.0, -H.PALM_HALF_THICKNESS])  # palmar skin point at the palm centre
    targets = [(t, _FINGER_INDEX[t.finger]) for t in spec.targets]
    tgt_pts = {t.finger: ann.points[t.point] for t, _ in targets if t.point is not None}
    regions = {t.finger: ann.regions[t.region] for t, _ in targets}
    fidx = np.array([f for _, f in targets])
    centre, axis = ann.points[spec.grip_point], _unit(ann.axes[spec.grip_axis])

    def bearing_error(t: FingerTarget, pad: np.ndarray) -> float:
        """Angle [rad] by which ``pad`` lies outside its bearing window (0 inside or unset)."""
        if t.bearing_deg is None:
            return 0.0
        r = pad - centre
        r = r - axis * np.dot(r, axis)
        phi = np.arctan2(np.dot(r, R_oh[:, 0]), np.dot(r, R_oh[:, 2]))
        e = np.angle(np.exp(1j * (phi - np.radians(t.bearing_deg))))
        return max(abs(e) - np.radians(t.bearing_tol_deg), 0.0)

    thumb = _FINGER_INDEX["thumb"]
    others = np.array([f for t, f in targets if t.required and t.finger != "thumb"])

    def opposition_error(pads: np.ndarray) -> float:
        """Angle [rad] by which the thumb pad is less than ``opposition_deg`` round the grip axis
        from the mean of the other required pads (0 when it is not, or unset)."""
        if spec.opposition_deg is None:
            return 0.0
        r = pads - centre
        r = r - np.outer(r @ axis, axis)
        a, b = r[thumb], r[others].mean(axis=0)
        ang = np.arccos(np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-12), -1.0, 1.0))
        return max(np.radians(spec.opposition_deg) - ang, 0.0)

    def unpack(x):
        return make_T(Rotation.from_rotvec(x[:3]).as_matrix(), x[3:6]), x[6:]

    def make_residuals(pen_scale: float, slack: float):
        def residuals(x):
            T, th = unpack(x)
            pose = H.forward_kinematics(th, T, check=False)
            pads = H.fingertip_pads(pose)
            q, r = _capsule_samples(pose)
            sd_all = sdf.query(np.concatenate([pads[fidx], q]))
            pad_sd, sd_q = sd_all[: len(fidx)], sd_all[len(fidx):]
            res = []
            for (t, f), psd in zip(targets, pad_sd, strict=True):
                if t.point is not None:
                    e = pads[f] - tgt_pts[t.finger]
                    nrm = np.linalg.norm(e)
                    res.append(e * (max(nrm - slack, 0.0) / max(nrm, 1e-12)) / 0.003)
                else:
                    res.append(np.maximum(regions[t.finger].distance(pads[f]) - slack, 0.0) / 0.004)
                res.append(np.atleast_1d(np.sign(psd) * max(abs(psd) - slack, 0.0) / 0.002))
                if t.bearing_deg is not None:
                    res.append(np.atleast_1d(bearing_error(t, pads[f]) / _BEARING_SCALE))
            res.append(np.atleast_1d(opposition_error(pads) / _BEARING_SCALE))
            res.append(np.maximum(0.0, r + _CLEARANCE - sd_q) / pen_scale)
            res.append((th - spec.preshape) / np.radians(60.0))
            return np.concatenate(res)
        return residuals

    lo = np.concatenate([np.full(6, -np.inf), H.LIMITS[:, 0]])
    hi = np.concatenate([np.full(6, np.inf), H.LIMITS[:, 1]])
    stage_a, stage_b = make_residuals(0.001, 0.0), make_residuals(0.0001, 0.001)
    wrist = c + n * (reach + gap) - R_oh @ palm_local
    x0 = np.concatenate([Rotation.from_matrix(R_oh).as_rotvec(), wrist, spec.preshape])
    x0[:6] += np.concatenate([rng.normal(0, np.radians(2.0), 3), rng.normal(0, 0.002, 3)])
    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
    sol = least_squares(stage_a, x0, bounds=(lo, hi), method="trf", max_nfev=120, x_scale="jac")
    sol = least_squares(stage_b, sol.x, bounds=(lo, hi), method="trf", max_nfev=80, x_scale="jac")
    T, th = unpack(sol.x)
    th = H.clamp_to_limits(th)
    model = H.HandModel(th, T)
    penetration = float(max(0.0, -sdf.query(model.surface.mesh.vertices).min()))
    pads = H.fingertip_pads(model.pose)
    errs = {t.finger: float(ann.regions[t.region].distance(pads[f])[0]) for t, f in targets}
    gaps = {t.finger: float(g) for (t, _), g in zip(targets, sdf.query(pads[fidx]), strict=True)}
    bear = {t.finger: bearing_error(t, pads[f]) for t, f in targets if t.bearing_deg is not None}
    required = tuple(t.finger for t in spec.targets if t.required)
    return GraspFit(th, T, penetration, errs, float(sol.cost), 1, bear, gaps, required=required,
                    opposition_error=opposition_error(pads))


