"""The goal-pose estimator's entry point: the goal cloud, then the template-matching and geometric searches."""

from __future__ import annotations

import time

import numpy as np

from ...assets.asset import Asset
from ...errors import ImEngineError
from ...geometry.camera import Camera
from ...geometry.hopf import hopf_grid
from ..search_pool import SceneMap, scene_map
from . import render_compare
from .cloud import goal_cloud, o3d_cloud, visible_points
from .config import PoseConfig
from .correspondence import DinoProvider, fpfh_pairs, lifted_pairs
from .geometric import geometric_search
from .hypothesis import PoseHypothesis, PoseResult
from .registration import icp, ransac_kabsch
from .state import PoseSearchInputs, PoseSearchState
from .templates import Template, render_templates

_DEFAULT_CONFIG = PoseConfig()  # frozen: one instance serves every call


def estimate_pose(
    image: np.ndarray,
    mask: np.ndarray,
    depth: np.ndarray,
    camera: Camera,
    asset: Asset,
    config: PoseConfig = _DEFAULT_CONFIG,
    seed: int = 0,
    scene_depth: np.ndarray | None = None,
    scene_rgb: np.ndarray | None = None,
) -> PoseResult:
    """World pose of the target from the edited image, its mask and the aligned depth.

    Args:
        image: ``(H, W, 3) uint8`` edited image.
        mask: ``(H, W)`` bool target mask in the edited image.
        depth: ``(H, W)`` aligned metric depth [m].
        camera: the goal view (the render's ``K``, ``T_cw``).
        asset: the target asset (mesh in its object frame).
        config: estimator settings.
        seed: random seed of the RANSAC stages.
        scene_depth: ``(H, W)`` z-depth [m] of the original render, for the occlusion-aware silhouette score.
        scene_rgb: ``(H, W, 3) uint8`` original render, the background of the render-and-compare composite.

    Returns:
        ``PoseResult`` whose ``hypotheses`` (at most ``top_k``) are sorted by score.
    """
    t0 = time.perf_counter()
    tim: dict[str, float] = {}
    rng = np.random.default_rng(seed)
    mask = np.asarray(mask, bool)
    if mask.shape != depth.shape or mask.shape != image.shape[:2]:
        raise ImEngineError(f"pose: image {image.shape}, mask {mask.shape} and depth {depth.shape} must match")
    if mask.sum() < 30:
        raise ImEngineError(f"pose: target mask has only {int(mask.sum())} pixels")
    cloud = goal_cloud(depth, mask, camera, config.dbscan_eps, config.dbscan_min_points, config.edge_threshold)
    tim["goal_cloud"] = time.perf_counter() - t0
    inputs = PoseSearchInputs(cloud, mask, camera, asset, config, scene_depth, seed, image, depth, scene_rgb)
    with scene_map(inputs, config.processes) as pmap:
        return _estimate_pose(pmap, rng, tim, t0)


def _textured(asset: Asset) -> bool:
    """Whether any visual part of ``asset`` carries a texture image."""
    return any(part.texture is not None for part in asset.visual)


def _sift_template(st: PoseSearchState, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Template ``m`` of the Hopf grid rendered, SIFT-matched to the goal crop and lifted (``lifted_pairs``)."""
    return lifted_pairs(st.sift, st.template(m), st.goal_view, st.ok_goal, st.config.edge_threshold, st.camera)


def _estimate_pose(pmap: SceneMap[PoseSearchState], rng: np.random.Generator, tim: dict, t0: float) -> PoseResult:
    st: PoseSearchState = pmap.state
    inp, config, camera, asset, cloud = st.inputs, st.config, st.camera, st.inputs.asset, st.inputs.cloud_w
    tc = config.templates
    if config.provider == "geometric" or (config.provider == "auto" and not _textured(asset)):
        # A plain-coloured target gives image features nothing to hold on to: ``auto`` leaves
        # out the templates and their matching.
        return _geometric_result(pmap, [], tim, t0)
    t = time.perf_counter()
    rotations = hopf_grid(tc.n_sphere, tc.n_inplane)
    every = np.arange(len(rotations))
    provider_name = config.provider
    found: dict[int, tuple] = {}
    templates: list[Template] = []
    if provider_name in ("auto", "sift"):
        # Rendered and matched template by template on the search's processes. ``auto`` matches a
        # spread quarter of the grid first and renders the rest only when one of those templates
        # finds ``min_matches``: a textured target seen from where its texture barely shows
        # costs a quarter of the templates.
        first = every[::4] if provider_name == "auto" else every
        n_goal = max(st.sift.n_goal, 1)

        def match(idx: np.ndarray) -> None:
            for m, (A, B) in zip(idx.tolist(), pmap.map(_sift_template, idx.tolist()), strict=True):
                found[m] = (m, A, B, n_goal)

        match(first)
        if len(first) < len(every) and max((len(c[1]) for c in found.values()), default=0) >= tc.min_matches:
            match(np.setdiff1d(every, first))
        tim["templates"] = time.perf_counter() - t  # rendering and matching, interleaved
        t = time.perf_counter()
        if provider_name == "auto":
            provider_name = "sift"
            if max((len(c[1]) for c in found.values()), default=0) < tc.min_matches:
                found = {}
    elif provider_name in ("dinov3", "fpfh"):
        templates = render_templates(asset, float(camera.K[0, 0]), st.template_distance, rotations,
                                     R_wc=camera.T_wc[:3, :3], margin=tc.margin)
        tim["templates"] = time.perf_counter() - t
        t = time.perf_counter()
        gv, ok_goal = st.goal_view, st.ok_goal
        if provider_name == "dinov3":
            prov = DinoProvider(tc.dino_path or "")
            prov.prepare(gv)
            n_goal = max(prov.n_goal, 1)
            for m, tpl in enumerate(templates):
                found[m] = (m, *lifted_pairs(prov, tpl, gv, ok_goal, config.edge_threshold, camera), n_goal)
        else:
            n_goal = max(len(o3d_cloud(cloud).voxel_down_sample(tc.voxel).points), 1)
            for m, tpl in enumerate(templates):
                A, B = fpfh_pairs(tpl, gv, tc.voxel, inp.seed + m)
                found[m] = (m, A, B, n_goal)
    else:
        raise ImEngineError(f"pose: unknown correspondence provider '{config.provider}'")
    cands = [found[m] for m in sorted(found)]  # template order: RANSAC draws its samples in it

    if config.provider == "auto":
        # Feature poses become extra starts of the geometric search; one score ranks all.
        inits = []
        for _m, A, B, _n_goal in cands:
            if len(A) < tc.min_matches:
                continue
            fit, inl = ransac_kabsch(A, B, tc.inlier_threshold, tc.ransac_iters, rng)
            if fit is not None and inl.sum() >= tc.min_matches:
                inits.append((int(inl.sum()), fit.T))
        inits.sort(key=lambda x: -x[0])
        tim["matching"] = time.perf_counter() - t
        return _geometric_result(pmap, [T for _, T in inits[: config.top_k]], tim, t0)
    scored = []
    for m, A, B, n_goal in cands:
        fit, inl = ransac_kabsch(A, B, tc.inlier_threshold, tc.ransac_iters, rng)
        if fit is None:
            continue
        recall = inl.sum() / n_goal
        score = recall * np.exp(-fit.rmse / tc.inlier_threshold)
        scored.append((score, m, fit, A[inl], int(inl.sum())))
    tim["matching"] = time.perf_counter() - t
    if not scored:
        raise ImEngineError(f"pose: no template gave a consistent registration (provider {provider_name})")
    scored.sort(key=lambda s: -s[0])

    t = time.perf_counter()
    mesh_pts = asset.sample_surface(config.n_mesh_points, seed=inp.seed)
    cam_pos = camera.T_wc[:3, 3]
    hyps = []
    for score, m, fit, A_in, n_in in scored[: config.top_k]:
        r1 = icp(A_in, cloud, fit.T, config.icp_distance)
        T = r1.transformation
        # Deviation from the paper: of the 5000 mesh points only those visible from the
        # camera at the stage-1 pose take part, since the goal cloud holds one side only.
        vis = visible_points(mesh_pts, T, cam_pos)
        r2 = icp(vis, cloud, T, 0.5 * config.icp_distance)
        T = r2.transformation
        hyps.append(PoseHypothesis(np.asarray(T).copy(),
                                   float(r2.fitness * (0.5 + 0.5 * min(score / scored[0][0], 1.0))),
                                   float(r2.inlier_rmse), float(r2.fitness), provider_name, m, n_in, fit.rmse))
    hyps.sort(key=lambda h: -h.score)
    tim["icp"] = time.perf_counter() - t
    tim["total"] = time.perf_counter() - t0
    return PoseResult(hyps, provider_name, tim, len(cloud), cloud)


def _geometric_result(pmap: SceneMap[PoseSearchState], initial: list[np.ndarray], tim: dict, t0: float) -> PoseResult:
    """The geometric search from the Hopf grid and ``initial``, then render-and-compare (given an image)."""
    st: PoseSearchState = pmap.state
    inp, config = st.inputs, st.config
    t = time.perf_counter()
    hyps = geometric_search(pmap, initial)
    n_grid = config.geometric.n_sphere * config.geometric.n_inplane
    out = [PoseHypothesis(h.T_wo, h.score, h.rmse, h.fitness, "geometric" if h.start < n_grid else "sift", h.start, 0,
                          float("nan")) for h in hyps]
    out.sort(key=lambda h: -h.score)
    tim["geometric"] = time.perf_counter() - t
    if inp.image is not None and inp.depth is not None and config.render_compare.candidates > 0:
        t = time.perf_counter()
        # Render scores rank first; the geometric ones follow as fallbacks.
        out = [PoseHypothesis(h.T_wo, 10.0 + h.score, float("nan"), h.silhouette, "render_compare", -1, 0, float("nan"))
               for h in render_compare.search(pmap, hyps)] + out
        tim["render_compare"] = time.perf_counter() - t
    tim["total"] = time.perf_counter() - t0
    return PoseResult(out[: config.top_k], out[0].provider, tim, len(inp.cloud_w), inp.cloud_w)
