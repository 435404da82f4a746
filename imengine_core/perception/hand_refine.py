"""Grounding a hand estimate in the simulator frame: ``T_Δ ∈ SE(3)`` by hand–object optimisation.

The paper's refinement (Appendix A, grasp-pose estimation) minimises

    L_hand(T_Δ) = λ_ch·L_ch + λ_sdf·L_sdf + λ_con·L_con

over a rigid transform from the estimate's frame to the world: a symmetric
Chamfer term between the visible estimated hand vertices and the aligned
world-frame hand cloud, a penetration term ``max(0, -φ_o)²`` over all hand
vertices, and a contact term pulling the near-contact vertices onto the object
surface. It runs in torch on the CPU with L-BFGS, after a Chamfer-only stage.

``ObjectSDF`` is the object's signed distance in the world: inside, the depth
into the deepest containing collision piece (the pieces are convex, so that is
a plane maximum); outside, Open3D's exact distance to the pieces' surfaces. It is
precomputed on a grid and sampled trilinearly with ``torch.nn.functional.grid_sample``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import open3d as o3d
import torch
import trimesh

from ..assets.asset import Asset
from ..assets.primitives import concatenate
from ..geometry.se3 import make_T, transform_points


def _hull_planes(hull: trimesh.Trimesh) -> np.ndarray:
    """``(F, 4)`` outward plane equations ``n·p - d`` of a convex piece (one per unique facet)."""
    h = hull.convex_hull
    n = h.face_normals
    d = np.sum(n * h.triangles[:, 0], axis=1)
    eq = np.concatenate([n, -d[:, None]], axis=1)
    return np.unique(np.round(eq, 9), axis=0)


# Start of the robust Chamfer kernel's annealing, in multiples of ``RefineConfig.robust_scale``.
GNC_START = 4.0
# Convex pieces with more facets than this get their own raycasting scene (``ObjectSDF``).
MANY_PLANES = 64


class ObjectSDF:
    """Signed distance [m] to an asset's collision pieces posed at ``T_wo`` (negative inside).

    Args:
        asset: the object (its ``collision`` pieces are convex).
        T_wo: ``(4, 4)`` object pose in the world.
        grid_res: grid spacing [m] of the torch lookup.
        pad: grid margin around the object [m].
    """

    def __init__(self, asset: Asset, T_wo: np.ndarray, grid_res: float = 0.004, pad: float = 0.03):
        self.T_wo = np.asarray(T_wo, dtype=float)
        hulls = [h.copy().apply_transform(self.T_wo) for h in asset.collision]
        if not hulls:
            raise ValueError(f"asset '{asset.kind}' has no collision pieces to define its surface")
        self._planes = [_hull_planes(h) for h in hulls]
        mesh = concatenate(hulls)
        self.surface_mesh = mesh
        scene = o3d.t.geometry.RaycastingScene()
        # ``type: ignore``s on ``o3d.core.Tensor(array)``: open3d's stub makes its optional dtype and device required.
        scene.add_triangles(
            o3d.core.Tensor(np.asarray(mesh.vertices, dtype=np.float32)),  # type: ignore[call-overload]
            o3d.core.Tensor(np.asarray(mesh.faces, dtype=np.uint32)),  # type: ignore[call-overload]
        )
        self._scene = scene
        # Pieces with many facets (smooth hulls): their inside depth from a raycasting scene of
        # the (convex, watertight) piece alone, cheaper than the plane test.
        self._piece_scenes = {}
        for i, h in enumerate(hulls):
            if len(self._planes[i]) > MANY_PLANES:
                ps = o3d.t.geometry.RaycastingScene()
                ps.add_triangles(
                    o3d.core.Tensor(np.asarray(h.vertices, dtype=np.float32)),  # type: ignore[call-overload]
                    o3d.core.Tensor(np.asarray(h.faces, dtype=np.uint32)),  # type: ignore[call-overload]
                )
                self._piece_scenes[i] = ps
        lo, hi = mesh.bounds[0] - pad, mesh.bounds[1] + pad
        n = np.ceil((hi - lo) / grid_res).astype(int) + 1
        self.lo, self.res, self.shape = lo, grid_res, n
        axes = [lo[i] + grid_res * np.arange(n[i]) for i in range(3)]
        g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        vals = self.query(g).reshape(n)
        # grid_sample wants (N, C, D, H, W) with the last grid coordinate indexing W: store as (z, y, x).
        self._grid = torch.tensor(np.transpose(vals, (2, 1, 0))[None, None], dtype=torch.float32)
        self._far = float(np.max(vals))

    def inside_depth(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` [m] min over the pieces of each piece's signed distance bound: exact inside (the
        plane-max of a convex piece, or its raycast signed distance for many-faceted pieces), a
        lower bound outside."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        ph = np.concatenate([p, np.ones((len(p), 1))], axis=1)
        pt = None
        out = []
        for i, P in enumerate(self._planes):
            if i in self._piece_scenes:
                pt = o3d.core.Tensor(p.astype(np.float32)) if pt is None else pt  # type: ignore[call-overload]
                out.append(self._piece_scenes[i].compute_signed_distance(pt).numpy().astype(float))
            else:
                out.append(np.max(ph @ P.T, axis=1))
        return np.min(out, axis=0)

    def query(self, points: np.ndarray) -> np.ndarray:
        """Exact signed distance ``(N,)`` [m] of world points ``(N, 3)``."""
        p = np.asarray(points, dtype=float)
        sd_in = self.inside_depth(p)
        q = o3d.core.Tensor(p.astype(np.float32))  # type: ignore[call-overload]
        dist = self._scene.compute_distance(q).numpy().astype(float)
        return np.where(sd_in < 0, sd_in, dist)

    def torch_query(self, points: torch.Tensor) -> torch.Tensor:
        """Trilinear grid lookup of ``points`` ``(N, 3)`` (differentiable); far value outside the grid."""
        ext = torch.tensor((self.shape - 1) * self.res, dtype=points.dtype)
        u = 2.0 * (points - torch.tensor(self.lo, dtype=points.dtype)) / ext - 1.0
        out = torch.nn.functional.grid_sample(
            self._grid.to(points.dtype), u.view(1, 1, 1, -1, 3), mode="bilinear", padding_mode="border",
            align_corners=True,
        ).view(-1)
        return out

    def sample_surface(self, n: int, seed: int = 0) -> np.ndarray:
        """``(n, 3)`` world points on the pieces' outer surface (points inside another piece dropped)."""
        pts, _ = trimesh.sample.sample_surface(self.surface_mesh, 3 * n, seed=seed)
        keep = self.inside_depth(pts) > -1e-4
        return np.asarray(pts[keep][:n])


@dataclass(frozen=True)
class RefineConfig:
    """Weights and schedule of the hand refinement.

    Attributes:
        lambda_ch: weight of the Chamfer term (units m²).
        lambda_sdf: weight of the penetration term.
        lambda_con: weight of the contact term.
        contact_radius: estimate vertices within this distance [m] of the object after the
            Chamfer stage are the near-contact set ``C_h``.
        chamfer_iters: L-BFGS steps of the Chamfer-only stage.
        full_iters: L-BFGS steps of the full objective.
        max_points: cloud and vertex subsample sizes for the Chamfer term.
        seed: subsampling seed.
        robust_scale: scale ``s`` [m] of the Geman-McClure kernel ``s² d² / (d² + s²)`` applied
            to each squared Chamfer distance; ``None`` gives the paper's plain squared distances.
            (A deliberate difference from the paper: the aligned hand cloud carries depth
            bleeding at the hand's silhouette and the estimate's articulation noise moves
            whole fingers, so a few-centimetre tail of both directions otherwise outweighs the
            well-matched bulk and pulls the fit off by centimetres.)
    """

    lambda_ch: float = 1.0
    lambda_sdf: float = 10.0
    lambda_con: float = 0.05
    contact_radius: float = 0.008
    chamfer_iters: int = 40
    full_iters: int = 40
    max_points: int = 1200
    seed: int = 0
    robust_scale: float | None = 0.005


@dataclass
class RefineResult:
    """Outcome of ``refine_hand``.

    Attributes:
        T_delta: ``(4, 4)`` estimate frame → world.
        losses: final values of the terms (``ch``, ``sdf``, ``con``, ``total``) [m²].
        n_contact: size of the near-contact set.
        history: total loss per outer step.
    """

    T_delta: np.ndarray
    losses: dict
    n_contact: int
    history: list = field(default_factory=list)


def _so3_exp(w: torch.Tensor) -> torch.Tensor:
    z = torch.zeros((), dtype=w.dtype)
    K = torch.stack([torch.stack([z, -w[2], w[1]]), torch.stack([w[2], z, -w[0]]), torch.stack([-w[1], w[0], z])])
    return torch.linalg.matrix_exp(K)


def _subsample(p: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    return p if len(p) <= n else p[rng.choice(len(p), n, replace=False)]


def initial_translation(vis_vertices: np.ndarray, cloud_w: np.ndarray, T_init: np.ndarray) -> np.ndarray:
    """``T_init`` followed by the translation that matches the vertex centroid to the cloud's median."""
    v = transform_points(T_init, vis_vertices)
    T = np.array(T_init, dtype=float)
    T[:3, 3] += np.median(cloud_w, axis=0) - v.mean(axis=0)
    return T


def refine_hand(
    vis_vertices: np.ndarray,
    all_vertices: np.ndarray,
    cloud_w: np.ndarray,
    sdf: ObjectSDF | None,
    T_init: np.ndarray,
    config: RefineConfig = RefineConfig(),
    contact_candidates: np.ndarray | None = None,
) -> RefineResult:
    """Finds ``T_Δ`` minimising ``λ_ch L_ch + λ_sdf L_sdf + λ_con L_con``.

    Args:
        vis_vertices: ``(Nv, 3)`` visible estimate vertices in the estimate frame [m].
        all_vertices: ``(Na, 3)`` all estimate vertices in the estimate frame [m].
        cloud_w: ``(Np, 3)`` aligned world-frame hand points [m].
        sdf: the object's SDF (``None``: Chamfer only).
        T_init: ``(4, 4)`` initial estimate → world transform.
        config: weights and schedule.
        contact_candidates: optional ``(Na,)`` bool, vertices that may be in contact (fingertips…).

    Returns:
        The refined transform and the final loss terms.
    """
    rng = np.random.default_rng(config.seed)
    vis = torch.tensor(_subsample(np.asarray(vis_vertices), config.max_points, rng), dtype=torch.float64)
    cloud = torch.tensor(_subsample(np.asarray(cloud_w), config.max_points, rng), dtype=torch.float64)
    allv = torch.tensor(np.asarray(all_vertices), dtype=torch.float64)
    T0 = torch.tensor(np.asarray(T_init, dtype=float))
    # Parametrise T_Δ = [exp(w) | t] ∘ T0 about the centroid of the visible vertices, so w and t are decoupled.
    c = (T0[:3, :3] @ vis.mean(0) + T0[:3, 3]).detach()
    w = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    t = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    surf = torch.tensor(sdf.sample_surface(4000, seed=config.seed), dtype=torch.float64) if sdf is not None else None

    def transform(v: torch.Tensor) -> torch.Tensor:
        R = _so3_exp(w)
        p = v @ T0[:3, :3].T + T0[:3, 3]
        return (p - c) @ R.T + c + t

    # Kernel scale [m]; the Chamfer stage anneals it from ``GNC_START`` times the final scale
    # (graduated non-convexity: a start centimetres off still sees a gradient).
    scale = {"s2": None if config.robust_scale is None else float(config.robust_scale) ** 2}

    def chamfer() -> torch.Tensor:
        d = torch.cdist(transform(vis), cloud) ** 2
        a, b = d.min(dim=1).values, d.min(dim=0).values
        s2 = scale["s2"]
        if s2 is not None:
            a, b = s2 * a / (a + s2), s2 * b / (b + s2)
        return a.mean() + b.mean()

    history: list = []

    def run(closure_terms, iters: int):
        opt = torch.optim.LBFGS([w, t], lr=1.0, max_iter=iters, line_search_fn="strong_wolfe",
                                tolerance_grad=1e-12, tolerance_change=1e-14)

        def closure():
            opt.zero_grad()
            loss = closure_terms()[0]
            loss.backward()
            return loss

        opt.step(closure)
        history.append(float(closure_terms()[0].detach()))

    if config.robust_scale is not None and config.chamfer_iters >= 2:
        scale["s2"] = (GNC_START * config.robust_scale) ** 2
        run(lambda: (config.lambda_ch * chamfer(),), config.chamfer_iters // 2)
        scale["s2"] = config.robust_scale ** 2
        run(lambda: (config.lambda_ch * chamfer(),), config.chamfer_iters - config.chamfer_iters // 2)
    else:
        run(lambda: (config.lambda_ch * chamfer(),), config.chamfer_iters)
    n_contact = 0
    if sdf is not None:
        with torch.no_grad():
            phi0 = sdf.torch_query(transform(allv).float()).double()
        con = phi0.abs() < config.contact_radius
        if contact_candidates is not None:
            con &= torch.tensor(np.asarray(contact_candidates, dtype=bool))
        con_idx = torch.nonzero(con).view(-1)
        n_contact = int(con_idx.numel())

        def full():
            pa = transform(allv)
            phi = sdf.torch_query(pa.float()).double()
            l_sdf = torch.clamp(-phi, min=0.0).pow(2).mean()
            if n_contact:
                l_con = torch.cdist(pa[con_idx], surf).min(dim=1).values.pow(2).mean()
            else:
                l_con = torch.zeros((), dtype=torch.float64)
            l_ch = chamfer()
            tot = config.lambda_ch * l_ch + config.lambda_sdf * l_sdf + config.lambda_con * l_con
            return tot, l_ch, l_sdf, l_con

        run(full, config.full_iters)
        with torch.no_grad():
            tot, l_ch, l_sdf, l_con = full()
        losses = {"ch": float(l_ch), "sdf": float(l_sdf), "con": float(l_con), "total": float(tot)}
    else:
        with torch.no_grad():
            l_ch = chamfer()
        losses = {"ch": float(l_ch), "sdf": 0.0, "con": 0.0, "total": float(config.lambda_ch * l_ch)}
    with torch.no_grad():
        R = _so3_exp(w).numpy()
        cn, tn = c.numpy(), t.numpy()
    T_delta = make_T(R, cn - R @ cn + tn) @ np.asarray(T_init, dtype=float)
    return RefineResult(T_delta, losses, n_contact, history)
