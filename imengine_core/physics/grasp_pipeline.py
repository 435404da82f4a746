"""Grasp synthesis composed: refined human hand → ShadowHand retarget → physics validation.

The core of the grasp pipeline after the image edit. ``validate_grasp`` takes the
refined 21 human joints that perception recovered (``perception.grasp.perceive_grasp``)
and returns the validated ShadowHand grasp. Judging it (the category's functional rule,
``evaluation.functional.functional_check``) is evaluation's, after the search: nothing here
reads the functional score.

Fingertip contact targets (``predicted_contacts``): the perceived human fingertips projected
onto the object's surface, the fingers that the category's grasp description names onto the
named region (index on the trigger / pump button…). They give the search its contact term's
predicted points and the initial mean its per-finger pre-grasp and closing targets.

Methods (the grasp benchmark's rows, paper Table 1):
- ``ours``: retarget (its wrist tilted about the palm where the robot's rigid forearm would
  pass through the table: ``forearm_clear_retarget``), then the stochastic physics search
  (``grasp_search``).
- ``ours-nodesc``: ``ours`` with the described contacts switched off (``described_contacts=False``):
  every fingertip's contact target is the surface point nearest the perceived human fingertip,
  none is snapped onto the region that the category's description names (``DESCRIBED_CONTACTS``,
  the regions that the functional score checks). The ablation of how much of ``ours``'s
  functional rate the snapping builds in.
- ``direct``: the retargeted hand without the search: the single candidate the search
  would start from (``initial_mean``: fingertips in front of their contact targets,
  collision-free, closing onto them), rolled out once with the same hard filters.
- ``geometric``: semantics-free (DexGraspNet-style): wrist poses sampled on a ring and
  from above around the object's bounding box, palm facing the object centre, the
  hand open with the thumb opposed, closing fully; the same rollout and hard filters;
  no perception terms (the reward is collision, lift and key-fingertip contact only).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..assets.asset import Asset
from ..assets.primitives import concatenate
from ..geometry.se3 import make_T
from ..robots.retarget import TIP_IDX, HandKeypoints, RetargetResult, retarget
from ..robots.shadow_hand import ShadowHand
from .grasp_search import grasp_search
from .grasp_sim import GraspSimulator
from .grasp_types import GraspSearchConfig, GraspSearchResult, GraspTarget, Rollout
from .pregrasp import initial_mean, pregrasp_penetration, tilt_up

METHODS = ("ours", "ours-nodesc", "direct", "geometric")
# Methods that are another method with settings changed: name -> (base method, ``validate_grasp`` keywords).
METHOD_VARIANTS: dict[str, tuple[str, dict]] = {"ours-nodesc": ("ours", {"described_contacts": False})}

# Fingertip contact regions that the paper's grasp descriptions name (``edit.prompts.GRASP_DESCRIPTIONS``:
# the proposer's "contact region"), finger 0 thumb .. 4 little -> region names of the asset's annotations.
# Only what the text says: "index finger on the trigger", "index finger pressing the pump button",
# "thumb on one side, the index and middle fingers around the opposite side" of the stem, "all four
# fingers wrapping around the cup body, and the thumb on the opposite side", "the other fingers around
# the grip". Fingers not named touch the object where the perceived human fingertip is nearest.
# Spray bottle: "a right hand grasping the bottle with the index finger pressing the pump button" names
# the index's region; "grasping the bottle" puts the other fingers on the bottle itself, i.e. its body
# (not the collar or pump head, where a perceived fingertip of a hand that holds the upper body is often
# nearest: closing there holds a tall, filled bottle by its top and tips it over).
DESCRIBED_CONTACTS: dict[str, dict[int, tuple[str, ...]]] = {
    "power_drill": {1: ("trigger",), 2: ("handle",), 3: ("handle",), 4: ("handle",)},
    "trigger_sprayer": {1: ("trigger",)},
    "spray_bottle": {1: ("pump_button",), 0: ("body",), 2: ("body",), 3: ("body",), 4: ("body",)},
    "wine_glass": {0: ("stem",), 1: ("stem",), 2: ("stem",)},
    "paper_cup": {0: ("body",), 1: ("body",), 2: ("body",), 3: ("body",), 4: ("body",)},
}
# A named region is used only when its surface is within this of the perceived fingertip [m].
SNAP_MAX = 0.04
# Surface samples of the object used for contact prediction.
N_SURFACE = 20000
REGION_TOL = 0.001
# Forearm tilt-up of the retarget: step and limit [rad].
FOREARM_TILT_STEP = np.radians(2.0)
FOREARM_TILT_MAX = np.radians(70.0)
# A forearm at most this deep in the table [m] is left to the pre-grasp's own tilt-up
# (``collision_free_pregrasp``); a low cup grasp's forearm grazes the table by a few mm.
FOREARM_DEPTH_MIN = 0.01
# The search settings a validation runs with unless given others (frozen, so one shared instance).
_DEFAULT_SEARCH = GraspSearchConfig()


def forearm_clear_retarget(sim: GraspSimulator, ret: RetargetResult, tol: float) -> tuple[RetargetResult, float]:
    """The retarget tilted about the palm until the robot's forearm is out of the table.

    The human hand's wrist bends: a person holds a tall bottle's upper body with the fingers
    rising to the pump and the wrist extended, the forearm level. The ShadowHand's forearm is
    rigid to its palm (its wrist hinges are held at zero), so the retargeted palm orientation
    can put the forearm through the table. The wrist pose is rotated by ``FOREARM_TILT_STEP``
    about the point in front of the palm where the fingers close (``pregrasp.tilt_up``)
    until no forearm geom is deeper than ``tol`` [m] in the table, up to ``FOREARM_TILT_MAX``;
    only a forearm deeper than ``FOREARM_DEPTH_MIN`` is tilted here (a forearm grazing the table,
    a palm or finger in it are left to ``collision_free_pregrasp``). The fingers keep
    their joints, the search's contact targets stay where they were (``initial_mean`` re-aims
    the fingers from the tilted wrist), ``keypoints_w`` and the errors stay those of the fit.
    A retarget whose forearm already clears the table is returned unchanged. (The paper's
    pipeline has no such step; its search starts from the retarget as it is.)

    Returns:
        ``(retarget, tilt [rad])``.
    """
    m = sim.model
    forearm = np.array([sim.geom_hand[g] and "forearm" in m.body(m.geom_bodyid[g]).name for g in range(m.ngeom)])
    table = ~sim.geom_hand & ~sim.geom_object

    def forearm_depth() -> float:
        d = sim._data()
        return max([-c.dist for c in d.contact[:d.ncon]
                    if forearm[c.geom1] and table[c.geom2] or forearm[c.geom2] and table[c.geom1]], default=0.0)

    T, tilt = np.array(ret.T_wr, dtype=float), 0.0
    pregrasp_penetration(sim, T, ret.q)
    if forearm_depth() <= FOREARM_DEPTH_MIN:
        return ret, 0.0
    while tilt < FOREARM_TILT_MAX - 1e-9:
        pregrasp_penetration(sim, T, ret.q)
        if forearm_depth() <= tol:
            break
        T, tilt = tilt_up(T, FOREARM_TILT_STEP), tilt + FOREARM_TILT_STEP
    if tilt == 0.0:
        return ret, 0.0
    return dataclasses.replace(ret, T_wr=T), tilt


def predicted_contacts(asset: Asset, T_wo: np.ndarray, tips_w: np.ndarray, category: str | None = None,
                       described_contacts: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Fingertip contact points and outward normals on the object's surface (world frame).

    Each perceived human fingertip is projected onto the object's surface (nearest of
    ``N_SURFACE`` area-uniform samples of the visual mesh, with its face normal); a
    finger whose contact region the category's grasp description names
    (``DESCRIBED_CONTACTS``) is projected onto that region's part of the surface instead,
    when it lies within ``SNAP_MAX`` of the fingertip. (The paper's search takes predicted
    contact points from a learned contact model; here they come from the perceived hand and
    the description's regions.)

    Args:
        asset: the object (visual meshes and annotations in its frame).
        T_wo: ``(4, 4)`` object pose.
        tips_w: ``(5, 3)`` human fingertips [m], thumb..little.
        category: grasp category, or ``None`` for geometry only.
        described_contacts: snap the fingers that ``DESCRIBED_CONTACTS`` names for ``category``
            onto their regions; ``False``: nearest surface point for every finger, as for
            ``category=None`` (the ``ours-nodesc`` ablation).

    Returns:
        ``(contacts_w (5, 3) [m], normals_w (5, 3))``.
    """
    mesh = concatenate([p.mesh for p in asset.visual])
    pts, face = trimesh.sample.sample_surface(mesh, N_SURFACE, seed=0)
    nrm = mesh.face_normals[face]
    tips_o = (np.asarray(tips_w, float) - T_wo[:3, 3]) @ T_wo[:3, :3]
    _, idx = cKDTree(pts).query(tips_o)
    c_o, n_o = pts[idx].copy(), nrm[idx].copy()
    named = DESCRIBED_CONTACTS.get(category or "", {}) if described_contacts else {}
    for f, names in named.items():
        regions = [r for r in names if r in asset.annotations.regions]
        if not regions:
            continue
        on = np.min([asset.annotations.regions[r].distance(pts) for r in regions], axis=0) <= REGION_TOL
        if not on.any():
            continue
        cand = np.flatnonzero(on)
        dist = np.linalg.norm(pts[cand] - tips_o[f], axis=1)
        k = int(np.argmin(dist))
        if dist[k] <= SNAP_MAX:
            c_o[f], n_o[f] = pts[cand[k]], nrm[cand[k]]
    return c_o @ T_wo[:3, :3].T + T_wo[:3, 3], n_o @ T_wo[:3, :3].T


@dataclass
class GraspValidation:
    """Outcome of one method on one scene.

    Attributes:
        method: one of ``METHODS``.
        retarget: the retarget of the human joints (``None`` for ``geometric``).
        search: counts and banked rollouts.
        seconds: wall time of the validation [s].
    """

    method: str
    retarget: RetargetResult | None
    search: GraspSearchResult
    seconds: float

    @property
    def best(self) -> Rollout | None:
        return self.search.best


def _summarize(rolls: list[Rollout], dt: float, select=lambda o: o.reward) -> GraspSearchResult:
    banked = [o for o in rolls if o.banked]
    return GraspSearchResult(
        best=max(banked, key=select) if banked else None, banked=banked, n_candidates=len(rolls),
        n_collision=sum(not o.C for o in rolls), n_lift=sum(o.L for o in rolls),
        n_lift_without_contacts=sum(o.L and not o.K for o in rolls), candidates_per_s=len(rolls) / max(dt, 1e-9),
        mean_rewards=[float(np.mean([o.reward for o in rolls]))] if rolls else [])


def geometric_candidates(sim: GraspSimulator, asset: Asset, T_wo: np.ndarray, n: int,
                         rng: np.random.Generator, standoff: float = 0.02) -> np.ndarray:
    """Semantics-free candidate vectors ``(n, 6 + 2 nq)`` around the object.

    Wrist (palm) frames: palm normal (palm -y, the closing side) pointing at the object's
    axis, fingers horizontal (side grasps at a uniform azimuth and height within the
    object's middle 80 %) or, for one in four, from above with the fingers along a random
    horizontal direction. The palm sits ``standoff`` [m] outside the bounding radius.
    The hand is open with the thumb rotated into opposition; the closing delta is the
    full range along each joint's closing direction.
    """
    h = sim.hand
    V = np.concatenate([np.asarray(p.vertices) for p in asset.collision])
    Vw = V @ T_wo[:3, :3].T + T_wo[:3, 3]
    lo, hi = Vw.min(0), Vw.max(0)
    c = 0.5 * (lo + hi)
    radius = 0.5 * float(np.linalg.norm((hi - lo)[:2]))
    q_open = np.zeros(h.nq)
    th4 = [i for i, n_ in enumerate(h.finger_joints) if n_.endswith("THJ4")]
    q_open[th4] = 0.8 * h.q_upper[th4]
    q_open = h.couple(q_open)
    dq = np.where(h.closing_dir > 0, h.q_upper - q_open, np.where(h.closing_dir < 0, h.q_lower - q_open, 0.0))
    dq[h.coupled] = 0.0
    # Palm point in the palm frame that should face the object (front of the palm centre).
    palm_pt = np.array([0.0, -0.01, 0.07])
    X = []
    for _ in range(n):
        if rng.random() < 0.25:  # from above: palm normal -y_r = -z_w
            phi = rng.uniform(0, 2 * np.pi)
            y_r = np.array([0.0, 0.0, 1.0])
            z_r = np.array([np.cos(phi), np.sin(phi), 0.0])
            target = np.array([c[0], c[1], hi[2] + standoff])
        else:
            phi = rng.uniform(0, 2 * np.pi)
            out = np.array([np.cos(phi), np.sin(phi), 0.0])
            y_r = out  # palm faces the axis: -y_r points inwards
            tilt = rng.uniform(-0.3, 0.3)
            up = np.array([0.0, 0.0, 1.0])
            side = np.cross(up, out)
            z_r = np.cos(tilt) * side + np.sin(tilt) * up  # fingers around the object
            z_h = lo[2] + rng.uniform(0.1, 0.9) * (hi[2] - lo[2])
            target = np.array([c[0], c[1], z_h]) + (radius + standoff) * out
        x_r = np.cross(y_r, z_r)
        R = np.stack([x_r, y_r, z_r], axis=1)
        T = make_T(R, target - R @ palm_pt)
        X.append(sim.vector(T, q_open, dq))
    return np.array(X)


def validate_grasp(hand: ShadowHand, asset: Asset, T_wo: np.ndarray, joints_w: np.ndarray | None,
                   method: str = "ours", cfg: GraspSearchConfig = _DEFAULT_SEARCH,
                   rng: np.random.Generator | None = None, sim: GraspSimulator | None = None,
                   category: str | None = None, described_contacts: bool = True) -> GraspValidation:
    """Validates a grasp of ``asset`` at ``T_wo`` with one of ``METHODS``.

    Args:
        hand: the loaded ShadowHand.
        asset: the object; ``T_wo`` ``(4, 4)`` its world pose.
        joints_w: ``(21, 3)`` refined human joints [m] (not used by ``geometric``).
        method: ``ours``, ``ours-nodesc``, ``direct`` or ``geometric``; a variant
            (``METHOD_VARIANTS``: ``ours-nodesc``) runs its base method with its settings.
        cfg: search settings (``geometric`` uses ``n_envs * n_iters`` candidates).
        rng: random source.
        sim: a prebuilt simulator of this object (built when not given).
        category: grasp category; its described contact regions steer the fingertip
            contact targets (``predicted_contacts``) of ``ours`` and ``direct``.
        described_contacts: ``False`` switches that steering off (nearest surface points only);
            ``ours-nodesc`` sets it.

    Returns:
        ``GraspValidation``.

    Raises:
        ValueError: unknown ``method`` or missing ``joints_w``.
    """
    if method not in METHODS:
        raise ValueError(f"method: unknown '{method}'; known: {', '.join(METHODS)}")
    name = method
    if method in METHOD_VARIANTS:
        method, settings = METHOD_VARIANTS[method]
        described_contacts = settings.get("described_contacts", described_contacts)
    rng = np.random.default_rng(0) if rng is None else rng
    sim = GraspSimulator(hand, asset, T_wo) if sim is None else sim
    t0 = time.perf_counter()
    if method == "geometric":
        X = geometric_candidates(sim, asset, T_wo, cfg.n_envs * cfg.n_iters, rng)
        # No perception target: a dummy target whose perception and contact terms are
        # constant (the wrist/joints of each candidate, fingertips at the object centre).
        rolls = []
        for x in X:
            _, T_wr, q_pre, _ = sim.clip(x)
            tgt = GraspTarget(RetargetResult(T_wr, q_pre, np.zeros((21, 3)), np.zeros(21), np.zeros(5), 0.0),
                              np.repeat(T_wo[None, :3, 3], 5, axis=0))
            rolls.append(sim.rollout(x, tgt, cfg))
        res = _summarize(rolls, time.perf_counter() - t0,
                         select=lambda o: (o.tip_touch.sum(), o.z_lift))
        return GraspValidation(name, None, res, time.perf_counter() - t0)
    if joints_w is None or np.asarray(joints_w).shape != (21, 3):
        raise ValueError("joints_w: (21, 3) human joints are needed for methods 'ours' and 'direct'")
    J = np.asarray(joints_w, dtype=float)
    contacts_w, normals_w = predicted_contacts(asset, T_wo, J[TIP_IDX], category, described_contacts)
    ret, _ = forearm_clear_retarget(sim, retarget(hand, HandKeypoints(J)), cfg.penetration_tol)
    target = GraspTarget(ret, J[TIP_IDX], contacts_w=contacts_w, contact_normals_w=normals_w)
    if method == "direct":
        o = sim.rollout(initial_mean(sim, target, cfg), target, cfg)
        res = _summarize([o], time.perf_counter() - t0)
    else:
        res = grasp_search(sim, target, cfg, rng=rng)
    return GraspValidation(name, ret, res, time.perf_counter() - t0)


def contact_counts(rollout: Rollout) -> np.ndarray:
    """``(6,)`` hand-object contacts per finger (thumb..little, palm) at the end of the lift."""
    return np.bincount(np.asarray(rollout.contact_finger, int), minlength=6)[:6]
