"""Goal benchmark (paper: Table 2): our pipeline against goal-proposal baselines.

A trial succeeds when the physics refinement (``validate_goal``) accepts a pose and the
relation predicate holds on the settled pose. Methods:

- ``ours``: what ``imengine build`` runs: the goal stages of the pipeline (render, edit,
  perceive, validate with the relation gate, evaluate; re-editing rejected edits), run by the
  flow on the benchmark's scenes. ``ours_trial`` reads its outcome; nothing here re-implements it.
- ``lift2d``: the Molmo-2D baseline without a VLM. The pointed pixel is the centroid of
  the perceived target mask in the (first) edited image, lifted with the aligned depth; the
  target keeps its start rotation. (The paper's baseline clicks in the rendered scene
  with a VLM; no VLM is available offline, so the edit's target mask stands in for the click.)
  It gets one edit, as published: no re-editing.
- ``grid``: a PhyScensis-like occupancy-grid search. A height map of the scene around the
  anchor is ray cast; for each of the 24 axis-aligned rotations of the target's resting
  orientation, the target is dropped onto a grid of positions; five feasible placements per
  rotation are physics-checked together, and a geometric heuristic picks one (most contacts
  with the anchor, then lowest). The paper selects with a VLM agent; the heuristic stands in
  and never looks at the relation predicate.

This module is on the evaluation side: it judges settled poses with ``check_relation`` and
gives the baselines nothing but the layout and the edit's perception.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from itertools import permutations, product
from pathlib import Path

import mujoco
import numpy as np

from ..assets.asset import Asset
from ..dataset.run_manifest import cell_list, cell_number
from ..errors import ImEngineError
from ..geometry.camera import Camera, backproject_world
from ..geometry.se3 import make_T, transform_points
from ..manifest.scene_manifest import Scene
from ..physics.goal_validation import GoalValidationResult, GoalValidationSettings, validate_goal
from ..sim.scene import SceneLayout, SimScene, compile_scene
from .relations import RelationState, check_relation

METHODS = ("ours", "lift2d", "grid")
BASELINES = ("lift2d", "grid")
# Table 2 columns: scene-id prefix -> label.
TASKS = {"mug": "Mug", "dish1": "Dish 1", "dish2": "Dish 2", "hanger": "Hanger", "tube": "Tube",
         "scissor": "Scissor", "wine1": "Wine 1", "wine2": "Wine 2"}
# The refinement settings used unless given others (frozen, so one shared instance).
_DEFAULT_VALIDATION = GoalValidationSettings()


def task_of(scene_id: str) -> str:
    """Task key of a benchmark scene id (``mug-3`` -> ``mug``)."""
    return scene_id.rsplit("-", 1)[0]


@dataclass
class GoalTrial:
    """One method on one scene.

    Attributes:
        scene: scene id; ``task`` its Table 2 column; ``method`` the method.
        success: physically valid and the relation holds.
        valid: the physics refinement accepted a pose.
        relation_ok: the predicate on the settled pose (``None`` when nothing was valid).
        reason: why it failed (empty on success).
        n_proposals: poses the method proposed.
        accepted: candidates the refinement accepted.
        T_goal: settled goal pose as nested lists (``None`` when none).
        seconds: wall time of the method (proposal + refinement) [s].
        edit_calls: editor calls the trial used (``ours`` re-edits; the baselines use one edit or none).
        edits: ``ours``: every editor call with the stage that rejected it and why.
    """

    scene: str
    task: str
    method: str
    success: bool
    valid: bool
    relation_ok: bool | None
    reason: str
    n_proposals: int = 0
    accepted: int = 0
    T_goal: list | None = None
    seconds: float = 0.0
    timings: dict = field(default_factory=dict)
    edit_calls: int = 0
    edits: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class PerceivedEdit:
    """What ``lift2d`` reads of an edit's perception.

    Attributes:
        mask: ``(H, W)`` bool perceived target mask in the edited image.
        depth_aligned: ``(H, W)`` metric depth aligned on the anchor [m].
        camera: the camera of the render.
    """

    mask: np.ndarray
    depth_aligned: np.ndarray
    camera: Camera


@dataclass
class SceneContext:
    """What the baselines share for one scene: layout, simulation, and (for lift2d) the edit's perception."""

    scene: Scene
    layout: SceneLayout
    sim: SimScene
    edit: PerceivedEdit | None = None
    edit_error: str = ""
    timings: dict = field(default_factory=dict)

    @property
    def target(self) -> Asset:
        return next(o.asset for o in self.layout.objects if o.name == "target")

    @property
    def anchor(self) -> Asset:
        return next(o.asset for o in self.layout.objects if o.name == "anchor")

    @property
    def T_wa(self) -> np.ndarray:
        return next(o.T_wo for o in self.layout.objects if o.name == "anchor")

    @property
    def T_start(self) -> np.ndarray:
        return next(o.T_wo for o in self.layout.objects if o.name == "target")


def prepare_scene(scene: Scene, cache_dir: str | None = None) -> SceneContext:
    """Lays out the scene and compiles its simulation.

    Args:
        scene: a goal scene of the manifest.
        cache_dir: convex-decomposition cache.
    """
    from ..sim.layout import scene_layout

    if scene.task != "goal":
        raise ImEngineError(f"scene '{scene.id}': the goal benchmark needs goal scenes, got task '{scene.task}'")
    t = time.perf_counter()
    layout = scene_layout(scene, cache_dir=cache_dir)
    sim = compile_scene(layout)
    return SceneContext(scene, layout, sim, timings={"layout": time.perf_counter() - t})


def ours_trial(scene_id: str, row: dict, validation: dict | None = None, evaluation: dict | None = None) -> GoalTrial:
    """The ``ours`` trial of a scene from its build: run-manifest row, ``validation.json``, ``evaluation.json``.

    Success: the scene passed every goal stage (the relation gate included) and the evaluation's
    relation check holds. ``valid``: physics accepted a goal (the last edit was not refused
    before or by physics).
    """
    edits = row.get("edits") or []
    ok_run = row.get("status") == "succeeded"
    relation_ok = None
    if evaluation is not None and "relation_ok" in evaluation:
        relation_ok = bool(evaluation["relation_ok"])
    elif validation is not None and validation.get("relation_ok") is not None:
        relation_ok = bool(validation["relation_ok"])
    valid = ok_run or bool(validation is not None and validation.get("T_validated") is not None
                           and validation.get("accepted", 0) > 0)
    success = ok_run and relation_ok is True
    reason = "" if success else (row.get("reason") or "relation does not hold")
    secs = sum(cell_number(v) for k, v in row.items() if k.endswith("_seconds"))
    T = validation.get("T_validated") if validation else None
    return GoalTrial(
        scene_id, task_of(scene_id), "ours", success, valid, relation_ok, reason,
        n_proposals=int(cell_number(row.get("perceive_hypotheses"))),
        accepted=int(validation.get("accepted", 0)) if validation else 0,
        T_goal=None if T is None else np.round(np.asarray(T, float), 6).tolist(),
        seconds=secs, edit_calls=int(cell_number(row.get("edit_calls"))), edits=list(edits),
    )


# --------------------------------------------------------------------------- proposals


def propose_lift2d(ctx: SceneContext) -> list[np.ndarray]:
    """One pose: the target mask's centroid pixel lifted with the aligned depth, start rotation kept.

    The lifted point becomes the centre of the target's bounding box (the paper: "the
    object center is given by the lifted 3D coordinate while the rotation is fixed").
    """
    if ctx.edit is None:
        raise ImEngineError(f"perception failed: {ctx.edit_error}")
    mask, depth = ctx.edit.mask, ctx.edit.depth_aligned
    valid = mask & np.isfinite(depth) & (depth > 0)
    if not valid.any():
        raise ImEngineError("no target pixel with aligned depth to lift")
    rows, cols = np.nonzero(valid)
    c = np.array([rows.mean(), cols.mean()])
    # The centroid of a ring-shaped mask may fall off the object: point at the nearest mask pixel.
    k = int(np.argmin((rows - c[0]) ** 2 + (cols - c[1]) ** 2))
    point = np.zeros_like(mask)
    point[rows[k], cols[k]] = True
    p_w = backproject_world(depth, ctx.edit.camera, point)[0]
    R = ctx.T_start[:3, :3]
    lo, hi = ctx.target.mesh.bounds
    centre_o = 0.5 * (lo + hi)
    return [make_T(R, p_w - R @ centre_o)]


@dataclass(frozen=True)
class GridSettings:
    """Occupancy-grid search of the ``grid`` baseline.

    Attributes:
        cell: height-map resolution [m].
        spacing: candidate position spacing [m].
        margin: search region beyond the anchor's footprint [m].
        per_rotation: feasible placements sampled per rotation.
        drop_clearance: gap above the height map at placement [m].
        contact_tol: distance counted as contact with the anchor [m].
        seed: sampling seed.
    """

    cell: float = 0.005
    spacing: float = 0.02
    margin: float = 0.05
    per_rotation: int = 5
    drop_clearance: float = 0.001
    contact_tol: float = 0.002
    seed: int = 0


def cube_rotations() -> np.ndarray:
    """The 24 proper rotations mapping the coordinate axes onto themselves ``(24, 3, 3)``."""
    mats = []
    for perm in permutations(range(3)):
        for signs in product((1, -1), repeat=3):
            R = np.zeros((3, 3))
            for i, (j, s) in enumerate(zip(perm, signs, strict=True)):
                R[i, j] = s
            if np.linalg.det(R) > 0:
                mats.append(R)
    return np.stack(mats)


def _height_map(sim: SimScene, lo: np.ndarray, hi: np.ndarray, cell: float, z_top: float):
    """Ray-cast heights ``(nx, ny)`` [m] of everything but the target; ``inf`` over the wall; cell centres."""
    xs = np.arange(lo[0], hi[0] + 1e-9, cell)
    ys = np.arange(lo[1], hi[1] + 1e-9, cell)
    m, d = sim.model, sim.data
    mujoco.mj_forward(m, d)
    target_body = sim.body_id("target")
    geomid = np.zeros(1, np.int32)
    H = np.zeros((len(xs), len(ys)))
    wall_id = sim.object_ids.get("wall", -1)
    down = np.array([0.0, 0.0, -1.0])
    for i, x in enumerate(xs):
        for j, y in enumerate(ys):
            dist = mujoco.mj_ray(m, d, np.array([x, y, z_top]), down, None, 1, target_body, geomid)
            if dist < 0:
                H[i, j] = 0.0
            elif sim.geom_object_id[geomid[0]] == wall_id:
                H[i, j] = np.inf
            else:
                H[i, j] = z_top - dist
    return H, xs, ys


def propose_grid(ctx: SceneContext, settings: GridSettings = GridSettings()) -> list[np.ndarray]:
    """Occupancy-grid placements around the anchor for 24 rotations, five feasible per rotation."""
    st = settings
    rng = np.random.default_rng(st.seed)
    anchor_pts = np.concatenate([h.vertices for h in ctx.anchor.collision])
    a_w = transform_points(ctx.T_wa, anchor_pts)
    lo, hi = a_w.min(axis=0) - st.margin, a_w.max(axis=0) + st.margin
    tgt_pts = np.concatenate([h.vertices for h in ctx.target.collision])
    # Dense points on the target's hulls, so thin parts leave a footprint in the grid.
    import trimesh

    dense = np.concatenate([trimesh.Trimesh(h.vertices, h.faces).sample(400, seed=st.seed)
                            for h in ctx.target.collision] + [tgt_pts])
    reach = float(np.linalg.norm(tgt_pts, axis=1).max())
    H, xs, ys = _height_map(ctx.sim, lo[:2] - reach, hi[:2] + reach, st.cell, hi[2] + 2 * reach + 0.1)
    proposals: list[np.ndarray] = []
    for R0 in cube_rotations():
        R = R0 @ ctx.target.rest_rotation
        p = dense @ R.T
        # Bottom profile of the rotated target on the grid's cells (relative to its origin).
        ci = np.round(p[:, 0] / st.cell).astype(int)
        cj = np.round(p[:, 1] / st.cell).astype(int)
        cells: dict[tuple[int, int], float] = {}
        for a, b, z in zip(ci, cj, p[:, 2], strict=True):
            cells[(a, b)] = min(cells.get((a, b), np.inf), z)
        offs = np.array(list(cells.keys()))
        bottom = np.array(list(cells.values()))
        feasible = []
        for x in np.arange(lo[0], hi[0] + 1e-9, st.spacing):
            for y in np.arange(lo[1], hi[1] + 1e-9, st.spacing):
                i0 = int(round((x - xs[0]) / st.cell))
                j0 = int(round((y - ys[0]) / st.cell))
                ii, jj = i0 + offs[:, 0], j0 + offs[:, 1]
                if ii.min() < 0 or jj.min() < 0 or ii.max() >= len(xs) or jj.max() >= len(ys):
                    continue
                z = float(np.max(H[ii, jj] - bottom)) + st.drop_clearance
                support = float(np.max(H[ii, jj]))
                # Feasible: not over the wall, and supported by the anchor rather than the bare table.
                if np.isfinite(z) and support > 0.005:
                    feasible.append(make_T(R, [x, y, z]))
        if feasible:
            pick = rng.choice(len(feasible), size=min(st.per_rotation, len(feasible)), replace=False)
            proposals.extend(feasible[k] for k in pick)
    return proposals


def _anchor_contacts(sim: SimScene, T: np.ndarray, tol: float) -> int:
    """Pairs of collision geoms (target, anchor) closer than ``tol`` [m] with the target at ``T``."""
    m, d = sim.model, sim.data
    sim.set_object_pose("target", T)
    mujoco.mj_kinematics(m, d)
    col = (m.geom_contype | m.geom_conaffinity) > 0
    tg = np.flatnonzero((sim.geom_object_id == sim.object_ids["target"]) & col)
    ag = np.flatnonzero((sim.geom_object_id == sim.object_ids["anchor"]) & col)
    return sum(mujoco.mj_geomDistance(m, d, int(a), int(b), tol, None) < tol for a in tg for b in ag)


def select_grid(ctx: SceneContext, proposals: list[np.ndarray], settings: GridSettings = GridSettings(),
                validation: GoalValidationSettings = _DEFAULT_VALIDATION) -> tuple[np.ndarray, int]:
    """Physics-checks all grid placements at once and picks one by the geometric heuristic.

    Returns:
        The chosen placement ``(4, 4)`` and the number of stable placements.

    Raises:
        ImEngineError: no placement is stable.
    """
    # Each placement is checked as it is (no perturbations, no refinement rounds): one candidate per
    # placement; the chosen one then goes through the same refinement as every method's proposals.
    check = validate_goal(ctx.sim, "target", proposals,
                          GoalValidationSettings(**{**asdict(validation), "n_candidates": len(proposals),
                                                    "refine_rounds": 0}))
    stable = [i for i, r in enumerate(check.per_candidate["reason"]) if r == ""]
    if not stable:
        raise ImEngineError(f"no grid placement is stable ({check.reason})")
    key = [(-_anchor_contacts(ctx.sim, proposals[i], settings.contact_tol), proposals[i][2, 3]) for i in stable]
    mujoco.mj_resetData(ctx.sim.model, ctx.sim.data)
    return proposals[stable[min(range(len(stable)), key=lambda k: key[k])]], len(stable)


# --------------------------------------------------------------------------- evaluation


def judge(ctx: SceneContext, result: GoalValidationResult) -> tuple[bool, bool | None, str]:
    """Success, relation verdict and reason of a refinement result (evaluation side)."""
    if not result.ok:
        return False, None, result.reason
    assert ctx.scene.relation is not None and result.T_validated is not None  # a goal scene; an accepted pose
    rel = check_relation(ctx.scene.relation, ctx.target, ctx.anchor,
                         RelationState(result.T_validated, ctx.T_wa, result.touching))
    return rel.ok, rel.ok, "" if rel.ok else f"relation does not hold: {rel.reason}"


def evaluate_method(ctx: SceneContext, method: str,
                    validation: GoalValidationSettings = _DEFAULT_VALIDATION,
                    grid: GridSettings = GridSettings()) -> GoalTrial:
    """Proposes with the baseline ``method``, refines with ``validate_goal`` and judges the settled pose.

    Raises:
        ImEngineError: unknown method.
    """
    if method == "ours":
        raise ImEngineError("method 'ours' is what the build runs: run its goal stages and read them with ours_trial")
    if method not in BASELINES:
        raise ImEngineError(f"unknown method '{method}'; known: {', '.join(METHODS)}")
    sid, task = ctx.scene.id, task_of(ctx.scene.id)
    t0 = time.perf_counter()
    tim: dict[str, float] = {}
    try:
        if method == "lift2d":
            proposals = propose_lift2d(ctx)
        else:
            placements = propose_grid(ctx, grid)
            tim["grid_search"] = time.perf_counter() - t0
            if not placements:
                raise ImEngineError("no feasible grid placement around the anchor")
            chosen, n_stable = select_grid(ctx, placements, grid, validation)
            tim["grid_check"] = time.perf_counter() - t0 - tim["grid_search"]
            tim["grid_stable"] = n_stable
            proposals = [chosen]
    except ImEngineError as e:
        return GoalTrial(sid, task, method, False, False, None, str(e), seconds=time.perf_counter() - t0, timings=tim)
    t = time.perf_counter()
    res = validate_goal(ctx.sim, "target", proposals, validation)
    tim["validation"] = time.perf_counter() - t
    tim["validation_candidates_per_s"] = res.candidates_per_s
    ok, rel_ok, reason = judge(ctx, res)
    mujoco.mj_resetData(ctx.sim.model, ctx.sim.data)
    return GoalTrial(
        sid, task, method, ok, res.ok, rel_ok, reason, len(proposals), res.accepted,
        None if res.T_validated is None else np.round(res.T_validated, 6).tolist(),
        time.perf_counter() - t0, tim, edit_calls=int(method == "lift2d"),
    )


def summarize(trials: list[GoalTrial]) -> dict[str, dict[str, tuple[int, int]]]:
    """``{method: {task or 'overall': (successes, trials)}}`` in Table 2's column order."""
    out: dict[str, dict[str, tuple[int, int]]] = {}
    for m in dict.fromkeys(t.method for t in trials):
        row = {}
        for task in list(TASKS) + sorted({t.task for t in trials} - set(TASKS)):
            sel = [t for t in trials if t.method == m and t.task == task]
            if sel:
                row[task] = (sum(t.success for t in sel), len(sel))
        mine = [t for t in trials if t.method == m]
        row["overall"] = (sum(t.success for t in mine), len(mine))
        out[m] = row
    return out


def per_call(trials: list[GoalTrial]) -> dict[str, tuple[int, int]]:
    """``{method: (successes, editor calls)}`` for the methods that call the editor."""
    out = {}
    for m in dict.fromkeys(t.method for t in trials):
        mine = [t for t in trials if t.method == m]
        calls = sum(t.edit_calls for t in mine)
        if calls:
            out[m] = (sum(t.success for t in mine), calls)
    return out


def _json_file(*candidates: Path) -> dict | None:
    """The first of ``candidates`` that exists, read as JSON."""
    for p in candidates:
        if p.exists():
            return json.loads(p.read_text())
    return None


def _last_attempt_dir(folder: Path) -> Path:
    """The archive of the scene's last rejected edit (``attempts/<k>/``), or the scene folder itself."""
    attempts = sorted((folder / "attempts").glob("*"), key=lambda p: int(p.name)) if (folder / "attempts").is_dir() \
        else []
    return attempts[-1] if attempts else folder


def ours_from_build(scene_id: str, row: dict, folder: Path) -> GoalTrial:
    """``ours``'s trial of one scene of a ``goal-generation`` build: its run-manifest row (``edits``
    parsed) and the validation and evaluation files in its scene folder."""
    val = _json_file(folder / "validation.json", _last_attempt_dir(folder) / "validation.json")
    ev = _json_file(folder / "evaluation.json") if row.get("status") == "succeeded" else None
    return ours_trial(scene_id, row, val, ev)


def first_edit(folder: Path, edits: list[dict]) -> tuple[PerceivedEdit | None, str]:
    """The perception of a scene's first edit (``PerceivedEdit``), or the reason there is none."""
    from ..dataset.scene_files import load_camera, load_image

    where = folder / "attempts" / "0" if edits and edits[0].get("attempt") == 0 and edits[0]["reason"] != "accepted" \
        and (folder / "attempts" / "0").is_dir() else folder
    mask, depth = where / "mask_target.png", where / "depth_aligned.npy"
    if not (mask.exists() and depth.exists() and (folder / "camera.json").exists()):
        return None, (edits[0]["reason"] if edits else "the first edit was not perceived")
    return PerceivedEdit(load_image(mask) > 0, np.load(depth), load_camera(folder)), ""


def rejections(rows: list[dict]) -> dict[str, int]:
    """Rejected editor calls by the stage that rejected them, over run-manifest rows."""
    out: dict[str, int] = {}
    for r in rows:
        for e in cell_list(r.get("edits")):
            if e.get("reason") != "accepted" and e.get("stage"):
                out[e["stage"]] = out.get(e["stage"], 0) + 1
    return out


def written_failing_relation(rows: list[dict]) -> int:
    """Scenes written as succeeded whose evaluation says the relation does not hold (the gate keeps this 0)."""
    return sum(1 for r in rows if r.get("status") == "succeeded" and r.get("evaluate_relation_ok") != 1.0)
