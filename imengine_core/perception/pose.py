"""Goal-pose estimation from the edited image (FoundPose-style template matching + ICP).

Pipeline (paper, appendix "Goal-pose estimation"):

1. Templates: the target mesh under the 48 rotations of the stratified Hopf grid,
   rendered with the goal image's focal length at the target's observed distance
   (a layout holding only the target; the table is moved beyond the far plane),
   each with its known ``T_co``.
2. Correspondences between each template and the goal crop from a provider:
   ``sift`` (OpenCV SIFT + Lowe ratio test), ``fpfh`` (Open3D FPFH on template and
   goal clouds + feature RANSAC; chosen automatically when SIFT finds too few
   matches, e.g. plain-coloured targets) or ``dinov3`` (dense ViT features).
3. Lifting: template pixels through the template depth into the object frame
   ``A_i = T_co⁻¹ a_c``, goal pixels through the aligned depth into the world
   ``B_i = T_wc b_c``; only depth-consistent pairs are kept (off depth edges, and
   inside a Kabsch-RANSAC consensus).
4. Kabsch per template; templates scored by correspondence recall and RMS residual.
5. The goal cloud (the mask through the aligned depth) is cleaned with DBSCAN;
   two-stage ICP (Open3D ``registration_icp``): the matched template points, then
   5000 points sampled on the mesh. The top hypotheses are kept, not only the best.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from ..assets.asset import Asset
from ..errors import ImEngineError
from ..geometry.camera import Camera, backproject
from ..geometry.hopf import hopf_grid
from ..geometry.kabsch import kabsch
from ..geometry.se3 import inv_T, make_T, transform_points
from ..sim.render import SceneRenderer
from ..sim.scene import SceneLayout, SceneObject, build_spec, compile_scene
from .search_pool import SceneMap, scene_map

_reg = o3d.pipelines.registration
o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)


@dataclass(frozen=True)
class PoseConfig:
    """Settings of the goal-pose estimator.

    Attributes:
        n_sphere: Hopf grid base points; ``n_sphere * n_inplane`` templates.
        n_inplane: Hopf grid in-plane angles.
        provider: ``auto`` (``geometric`` hypotheses always, plus, for a textured target, SIFT ones when
            SIFT finds at least ``min_matches`` (first in a spread quarter of the templates, the rest rendered
            only when one of those does); all are ranked by the same depth + silhouette score), ``geometric``,
            ``sift``, ``fpfh``, ``dinov3``.
        min_matches: SIFT matches in the best template below which ``auto`` switches to FPFH.
        ratio: Lowe ratio-test threshold.
        inlier_threshold: 3D residual [m] of a Kabsch-RANSAC inlier.
        edge_threshold: a pixel whose depth differs from its 3x3 median by more [m] is not lifted.
        ransac_iters: Kabsch-RANSAC hypotheses per template.
        top_k: hypotheses refined by ICP and returned.
        icp_distance: ICP correspondence distance [m] (stage 1; stage 2 uses half).
        n_mesh_points: mesh points of the second ICP stage.
        dbscan_eps: DBSCAN neighbourhood [m] for the goal cloud.
        dbscan_min_points: DBSCAN core-point count.
        template_margin: template image side over the projected object diameter.
        voxel: voxel size [m] of the FPFH clouds.
        dino_path: local folder of a DINOv2/DINOv3 model (``provider='dinov3'``).
        geo_points: mesh points of the ``geometric`` provider's ICP runs.
        geo_icp_iters: ICP iterations per Hopf rotation and stage (``geometric``).
        geo_n_sphere: Hopf grid base points of the ``geometric`` provider's ICP starts.
        geo_n_inplane: Hopf grid in-plane angles of those starts.
        geo_icp_scales: ICP correspondence distances of the successive stages, as multiples of
            ``icp_distance`` (a wide first stage widens the basin of each start).
        geo_silhouette_weight: weight of the silhouette IoU against the depth fit in the score.
        rc_candidates: distinct coarse hypotheses expanded by the render-and-compare search
            (0 turns render-and-compare off).
        rc_step_deg: angle step [deg] of the turns about the ``turn_axes`` tried per candidate.
        rc_colour_fraction: fraction of each candidate's turns, the best by their silhouette
            (``HypothesisRenderer.centred_silhouette``), scored in full (rendered in colour).
        rc_icp: best distinct render-scored turns refined locally (ICP, then rotation and translation
            on the render score).
        rc_final: best of those refined at the final resolution.
        rc_refine: best of the ICP-refined, slid turns searched locally in rotation and translation.
        rc_keep_ratio: a basin scoring below this fraction of the best is not searched locally
            nor refined at the final resolution (it stays a fallback hypothesis) [-].
        rc_search_side: crop side [px] of the coarse render-and-compare stages.
        rc_flip_ratio: a half turn of the best refined hypothesis is refined too when it scores at least
            this fraction of it.
        rc_slide: span [m] of the slide along the target's long axis tried per refined hypothesis.
        rc_final_side: crop side [px] of the final refinement.
        rc_local_pad: margin of the local search's window round the mask (as ``rc_final_pad``; ``None``:
            the whole crop).
        rc_final_pad: margin of the final refinement's window round the mask, as a fraction of the
            mask's larger side (``HypothesisRenderer.set_resolution``; ``None``: the whole crop). Off by
            default: the window's colour rounding (a few levels) tipped scissor-3 into its flipped basin.
        rc_final_steps_deg: rotation steps [deg] of the final refinement.
        rc_final_ratio: a locally refined basin scoring below this fraction of the best is not
            refined at the final resolution (it stays a fallback hypothesis) [-].
        rc_appearance_weight: weight of the grey-level NCC in the render score.
        rc_composite_weight: weight of the composite cue (the hypothesis rendered over ``s0``
            against the edited image) in the render score.
        rc_depth_smoothing_px: width [px] over which the depth model smooths across depth
            discontinuities, as the render score predicts it (``HypothesisRenderer.expected_depth``; 0: off).
        rc_scale_range: sizes [-] of the drawn target relative to its mesh the finalists are fitted over
            (``HypothesisRenderer.fit_scale``; ``(1, 1)``: off).
        rc_scale_steps: scales tried in ``rc_scale_range``.
        processes: processes that share the geometric and render-and-compare searches (``search_pool``);
            ``None``: ``IMENGINE_PERCEPTION_PROCESSES``, else the available cores. The pose does not depend on it.
    """

    n_sphere: int = 6
    n_inplane: int = 8
    provider: str = "auto"
    min_matches: int = 6
    ratio: float = 0.8
    inlier_threshold: float = 0.008
    edge_threshold: float = 0.01
    ransac_iters: int = 200
    top_k: int = 3
    icp_distance: float = 0.01
    n_mesh_points: int = 5000
    dbscan_eps: float = 0.008
    dbscan_min_points: int = 8
    template_margin: float = 1.15
    voxel: float = 0.004
    dino_path: str | None = None
    geo_points: int = 1000
    geo_icp_iters: int = 15
    # Deviation from the paper: the 48 templates keep the paper's grid, but the depth-geometric
    # ICP starts use 72 rotations and a wider first stage. The 48-grid leaves 10% of rotations
    # more than 48 deg from every start, beyond the ~30 deg basin of point-to-point ICP (mug-1).
    geo_n_sphere: int = 12
    geo_n_inplane: int = 6
    geo_icp_scales: tuple[float, ...] = (5.0, 2.0, 1.0)
    geo_silhouette_weight: float = 1.0
    rc_candidates: int = 3
    rc_step_deg: float = 30.0
    rc_colour_fraction: float = 0.5
    rc_icp: int = 6
    rc_final: int = 3
    rc_refine: int = 6
    rc_keep_ratio: float = 0.0
    rc_search_side: int = 112
    rc_slide: float = 0.03
    rc_flip_ratio: float = 0.7
    rc_final_side: int = 288
    rc_local_pad: float | None = 0.25
    rc_final_pad: float | None = None
    rc_final_steps_deg: tuple[float, ...] = (4.0, 2.0, 1.0)
    rc_final_ratio: float = 0.85
    rc_appearance_weight: float = 1.0
    rc_composite_weight: float = 2.0
    rc_depth_smoothing_px: float = 3.0
    rc_scale_range: tuple[float, float] = (0.95, 1.05)
    rc_scale_steps: int = 81
    processes: int | None = None


@dataclass
class Template:
    """One rendered template.

    Attributes:
        R_co: ``(3, 3)`` object-to-camera rotation of the template.
        T_co: ``(4, 4)`` object-to-template-camera transform.
        rgb: ``(S, S, 3) uint8``.
        depth: ``(S, S) float32`` z-depth [m], 0 off the object.
        mask: ``(S, S)`` bool.
        K: ``(3, 3)`` template intrinsics (goal focal length, centred principal point).
    """

    R_co: np.ndarray
    T_co: np.ndarray
    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    K: np.ndarray


@dataclass(frozen=True)
class PoseHypothesis:
    """A candidate goal pose.

    Attributes:
        T_wo: ``(4, 4)`` object-to-world pose.
        score: ranking score (ICP fitness × template recall, higher is better).
        rmse: final ICP inlier RMS [m].
        fitness: final ICP fitness (fraction of mesh points with a goal point within range).
        provider: correspondence provider of the initial pose.
        template: index of the template it started from.
        n_inliers: Kabsch-RANSAC inliers of that template.
        kabsch_rmse: residual [m] of the template's Procrustes pose.
    """

    T_wo: np.ndarray
    score: float
    rmse: float
    fitness: float
    provider: str
    template: int
    n_inliers: int
    kabsch_rmse: float

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d["T_wo"] = np.asarray(self.T_wo).tolist()
        return d


# ----------------------------------------------------------------------------- templates


class TemplateRenderer:
    """Renders the target alone under object-to-camera rotations ``R_co`` at ``distance`` on the optical axis.

    Args:
        asset: the target asset.
        focal: focal length [px] of the goal image (templates share its scale).
        distance: z of the object origin in the template camera [m].
        R_wc: camera orientation in the world (lighting as in the goal view); it must look
            downwards. Default: the paper's 45° pitch view along -x.
        margin: image side over the projected bounding-sphere diameter.
    """

    def __init__(self, asset: Asset, focal: float, distance: float, R_wc: np.ndarray | None = None,
                 margin: float = 1.15):
        self.centre = asset.mesh.bounding_sphere.primitive.center
        radius = float(asset.mesh.bounding_sphere.primitive.radius)
        S = int(np.clip(np.ceil(margin * 2 * radius * focal / max(distance - radius, 1e-3)), 32, 1024))
        self.K = np.array([[focal, 0, S / 2], [0, focal, S / 2], [0, 0, 1.0]])
        self.distance = distance
        if R_wc is None:
            from ..sim.view import view_axes

            R_wc = np.stack(view_axes(180.0, 45.0), axis=1)
        # The layout type always holds a table (top at z = 0). The template camera sits
        # 3 m below it, looking downwards as the goal view does, so the table is behind it
        # and out of view (far-away tables would stretch MuJoCo's extent-relative clip planes).
        self.T_wc = make_T(R_wc, [0.0, 0.0, -3.0])
        if R_wc[2, 2] > -0.2:
            raise ImEngineError("templates: the goal view must look downwards (R_wc forward z < -0.2)")
        self.camera = Camera(K=self.K, T_cw=inv_T(self.T_wc), width=S, height=S)
        layout = SceneLayout(objects=[SceneObject("target", asset, np.eye(4))])
        spec = build_spec(layout, offscreen=(S, S), table_texture=False)  # the table is never in view
        spec.visual.quality.shadowsize = 512  # small images need no 4k shadow map
        self.sim = compile_scene(layout, spec)
        self.renderer = SceneRenderer(self.sim)

    def render(self, R_co: np.ndarray) -> Template:
        import mujoco

        # Object origin placed so the bounding-sphere centre sits on the optical axis.
        t_co = np.array([0.0, 0.0, self.distance]) - R_co @ self.centre
        T_co = make_T(R_co, t_co)
        self.sim.set_object_pose("target", self.T_wc @ T_co)
        mujoco.mj_forward(self.sim.model, self.sim.data)
        v = self.renderer.render(self.camera)
        m = v.seg == self.sim.object_ids["target"]
        return Template(R_co, T_co, v.rgb, np.where(m, v.depth, 0.0).astype(np.float32), m, self.K)

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> "TemplateRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def render_templates(asset: Asset, focal: float, distance: float, rotations: np.ndarray,
                     R_wc: np.ndarray | None = None, margin: float = 1.15) -> list[Template]:
    """The target under each rotation ``R_co`` of ``rotations`` ``(M, 3, 3)`` (``TemplateRenderer``)."""
    with TemplateRenderer(asset, focal, distance, R_wc, margin) as r:
        return [r.render(R_co) for R_co in rotations]


# ----------------------------------------------------------------------------- correspondences


@dataclass
class GoalView:
    """The goal observation a provider matches against (a crop of the edited image).

    Attributes:
        rgb: ``(h, w, 3) uint8`` crop.
        depth: ``(h, w)`` aligned depth [m] of the crop.
        mask: ``(h, w)`` target mask of the crop.
        K: ``(3, 3)`` crop intrinsics.
        T_wc: ``(4, 4)`` camera-to-world.
        cloud_w: ``(N, 3)`` goal cloud in the world [m] (DBSCAN-cleaned).
    """

    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    K: np.ndarray
    T_wc: np.ndarray
    cloud_w: np.ndarray


class CorrespondenceProvider(Protocol):
    """Gives pixel correspondences ``(uv_template (N, 2), uv_goal (N, 2))`` [px] per template,
    or 3D pairs directly (``pairs3d``) for geometric providers."""

    name: str

    def prepare(self, goal: GoalView) -> None: ...

    def match(self, template: Template, goal: GoalView) -> tuple[np.ndarray, np.ndarray]: ...


class SiftProvider:
    """OpenCV SIFT on template and goal crop (inside masks), Lowe ratio test."""

    name = "sift"

    def __init__(self, ratio: float = 0.8):
        self.ratio = ratio
        self.sift = cv2.SIFT_create()
        self.matcher = cv2.BFMatcher(cv2.NORM_L2)
        self.n_goal = 0

    def _detect(self, rgb, mask):
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        kp, des = self.sift.detectAndCompute(gray, mask.astype(np.uint8) * 255)
        uv = np.array([k.pt for k in kp], dtype=float).reshape(-1, 2)
        return uv, des

    def prepare(self, goal: GoalView) -> None:
        self.goal_uv, self.goal_des = self._detect(goal.rgb, goal.mask)
        self.n_goal = len(self.goal_uv)

    def match(self, template: Template, goal: GoalView) -> tuple[np.ndarray, np.ndarray]:
        uv_t, des_t = self._detect(template.rgb, template.mask)
        if des_t is None or self.goal_des is None or len(uv_t) < 2 or self.n_goal < 2:
            return np.zeros((0, 2)), np.zeros((0, 2))
        knn = self.matcher.knnMatch(des_t, self.goal_des, k=2)
        good = [m[0] for m in knn if len(m) == 2 and m[0].distance < self.ratio * m[1].distance]
        it = np.array([m.queryIdx for m in good], dtype=int)
        ig = np.array([m.trainIdx for m in good], dtype=int)
        return uv_t[it].reshape(-1, 2), self.goal_uv[ig].reshape(-1, 2)


class DinoProvider:
    """Dense ViT patch features (DINOv2/DINOv3 via ``transformers``), mutual nearest neighbours in masks."""

    name = "dinov3"

    def __init__(self, model_path: str | Path, device: str = "cpu", side: int = 224):
        from transformers import AutoModel

        path = Path(model_path)
        if not path.is_dir():
            raise ImEngineError(f"dinov3 provider: model_path '{path}' is not a folder")
        self.model = AutoModel.from_pretrained(path, local_files_only=True).to(device).eval()
        cfg = self.model.config
        self.patch = int(cfg.patch_size)
        self.n_reg = int(getattr(cfg, "num_register_tokens", 0) or 0)
        self.side = side - side % self.patch
        self.device = device
        self.n_goal = 0

    def features(self, rgb: np.ndarray) -> tuple[np.ndarray, int, float, float]:
        """Unit-norm patch features ``(g*g, C)``, the grid side ``g`` and the pixel scales."""
        import torch

        h, w = rgb.shape[:2]
        x = cv2.resize(rgb, (self.side, self.side), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
        x = (x - np.array([0.485, 0.456, 0.406], np.float32)) / np.array([0.229, 0.224, 0.225], np.float32)
        t = torch.from_numpy(x.transpose(2, 0, 1)[None]).to(self.device)
        with torch.no_grad():
            hs = self.model(pixel_values=t).last_hidden_state[0]
        g = self.side // self.patch
        f = hs[-g * g:].float().cpu().numpy()
        f /= np.linalg.norm(f, axis=1, keepdims=True) + 1e-9
        return f, g, w / self.side, h / self.side

    def _masked(self, rgb, mask):
        f, g, sx, sy = self.features(rgb)
        ii, jj = np.meshgrid(np.arange(g), np.arange(g), indexing="ij")
        uv = np.stack([(jj.ravel() + 0.5) * self.patch * sx, (ii.ravel() + 0.5) * self.patch * sy], axis=1)
        inside = mask[np.clip(uv[:, 1].astype(int), 0, mask.shape[0] - 1), np.clip(uv[:, 0].astype(int), 0, mask.shape[1] - 1)]
        return f[inside], uv[inside]

    def prepare(self, goal: GoalView) -> None:
        self.goal_f, self.goal_uv = self._masked(goal.rgb, goal.mask)
        self.n_goal = len(self.goal_uv)

    def match(self, template: Template, goal: GoalView) -> tuple[np.ndarray, np.ndarray]:
        f_t, uv_t = self._masked(template.rgb, template.mask)
        if len(f_t) == 0 or self.n_goal == 0:
            return np.zeros((0, 2)), np.zeros((0, 2))
        sim = f_t @ self.goal_f.T
        a = sim.argmax(axis=1)
        b = sim.argmax(axis=0)
        mutual = b[a] == np.arange(len(f_t))
        return uv_t[mutual], self.goal_uv[a[mutual]]


def _o3d_cloud(p: np.ndarray) -> o3d.geometry.PointCloud:
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(p, dtype=np.float64)))


def _fpfh(pc: o3d.geometry.PointCloud, voxel: float):
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=voxel * 3, max_nn=30))
    return _reg.compute_fpfh_feature(pc, o3d.geometry.KDTreeSearchParamHybrid(radius=voxel * 6, max_nn=100))


def fpfh_pairs(template: Template, goal: GoalView, voxel: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """3D pairs ``(A_obj (N, 3), B_world (N, 3))`` from FPFH + feature RANSAC (Open3D)."""
    a = transform_points(inv_T(template.T_co), backproject(template.depth, template.K, template.mask))
    if len(a) < 10 or len(goal.cloud_w) < 10:
        return np.zeros((0, 3)), np.zeros((0, 3))
    src = _o3d_cloud(a).voxel_down_sample(voxel)
    dst = _o3d_cloud(goal.cloud_w).voxel_down_sample(voxel)
    fs, fd = _fpfh(src, voxel), _fpfh(dst, voxel)
    o3d.utility.random.seed(seed)
    res = _reg.registration_ransac_based_on_feature_matching(
        src, dst, fs, fd, True, 2.0 * voxel, _reg.TransformationEstimationPointToPoint(False), 3,
        [_reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), _reg.CorrespondenceCheckerBasedOnDistance(2.0 * voxel)],
        _reg.RANSACConvergenceCriteria(3000, 0.999),
    )
    c = np.asarray(res.correspondence_set, dtype=int).reshape(-1, 2)
    return np.asarray(src.points)[c[:, 0]], np.asarray(dst.points)[c[:, 1]]


# ----------------------------------------------------------------------------- registration


def _edge_free(depth: np.ndarray, mask: np.ndarray, thr: float) -> np.ndarray:
    med = cv2.medianBlur(depth.astype(np.float32), 3)
    return mask & (depth > 0) & (np.abs(depth - med) < thr)


def _lift(uv: np.ndarray, depth: np.ndarray, ok: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera points ``(N, 3)`` of pixels ``uv`` and a validity flag ``(N,)``."""
    c = np.clip(np.floor(uv[:, 0]).astype(int), 0, depth.shape[1] - 1)
    r = np.clip(np.floor(uv[:, 1]).astype(int), 0, depth.shape[0] - 1)
    z = depth[r, c].astype(float)
    valid = ok[r, c]
    p = np.stack([(uv[:, 0] - K[0, 2]) * z / K[0, 0], (uv[:, 1] - K[1, 2]) * z / K[1, 1], z], axis=1)
    return p, valid


def ransac_kabsch(A: np.ndarray, B: np.ndarray, thr: float, iters: int, rng: np.random.Generator):
    """Kabsch inside a 3-point RANSAC; returns ``(RigidFit | None, inlier mask)``.

    The minimal-sample hypotheses are solved together (batched SVD, same
    reflection guard as ``geometry.kabsch``); the consensus set is refit with ``kabsch``.
    """
    n = len(A)
    if n < 3:
        return None, np.zeros(n, bool)
    idx = np.stack([rng.choice(n, 3, replace=False) for _ in range(iters)])
    a, b = A[idx], B[idx]  # (I, 3, 3)
    a0, b0 = a - a.mean(1, keepdims=True), b - b.mean(1, keepdims=True)
    H = a0.transpose(0, 2, 1) @ b0
    U, _, Vt = np.linalg.svd(H)
    V = Vt.transpose(0, 2, 1)
    d = np.sign(np.linalg.det(V @ U.transpose(0, 2, 1)))
    D = np.zeros((iters, 3, 3))
    D[:, 0, 0] = D[:, 1, 1] = 1.0
    D[:, 2, 2] = np.where(d == 0, 1.0, d)
    R = V @ D @ U.transpose(0, 2, 1)
    t = b.mean(1) - np.einsum("kij,kj->ki", R, a.mean(1))
    res = np.linalg.norm(np.einsum("kij,nj->kni", R, A) + t[:, None] - B[None], axis=2)
    counts = (res < thr).sum(1)
    best = res[int(np.argmax(counts))] < thr
    if best.sum() < 3:
        return None, best
    for _ in range(2):
        f = kabsch(A[best], B[best])
        inl = np.linalg.norm(transform_points(f.T, A) - B, axis=1) < thr
        if inl.sum() < 3:
            break
        best = inl
    return kabsch(A[best], B[best]), best


def goal_cloud(depth: np.ndarray, mask: np.ndarray, camera: Camera, eps: float, min_points: int,
               edge_threshold: float) -> np.ndarray:
    """World points ``(N, 3)`` of the mask through the aligned depth, largest DBSCAN cluster kept."""
    ok = _edge_free(depth, mask, edge_threshold)
    p = transform_points(camera.T_wc, backproject(depth, camera.K, ok))
    if len(p) < min_points:
        raise ImEngineError("pose: the target mask has too few pixels with depth")
    labels = np.asarray(_o3d_cloud(p).cluster_dbscan(eps=eps, min_points=min_points))
    if (labels >= 0).any():
        p = p[labels == np.bincount(labels[labels >= 0]).argmax()]
    return p


def icp(source: np.ndarray, target: np.ndarray, T_init: np.ndarray, dist: float, iters: int = 50):
    """Point-to-point ICP (Open3D); returns the ``RegistrationResult``."""
    return _reg.registration_icp(
        _o3d_cloud(source), _o3d_cloud(target), dist, T_init,
        _reg.TransformationEstimationPointToPoint(), _reg.ICPConvergenceCriteria(max_iteration=iters),
    )


def visible_points(points_o: np.ndarray, T_wo: np.ndarray, camera_pos_w: np.ndarray) -> np.ndarray:
    """Object-frame points ``(N, 3)`` facing the camera under ``T_wo`` (Open3D hidden-point removal)."""
    pw = transform_points(T_wo, points_o)
    diam = float(np.linalg.norm(pw.max(0) - pw.min(0)))
    dist = float(np.linalg.norm(pw.mean(0) - camera_pos_w))
    _, idx = _o3d_cloud(pw).hidden_point_removal(camera_pos_w.astype(float), 100.0 * max(diam, dist))
    return points_o[np.asarray(idx, dtype=int)]


def unoccluded_points(points_o: np.ndarray, T_wo: np.ndarray, camera: Camera, scene_depth: np.ndarray | None,
                      tolerance: float = 0.01) -> np.ndarray:
    """Object-frame points ``(N, 3)`` that face the camera and lie in front of the static scene.

    Hidden-point removal handles self-occlusion; a point that projects where the
    original render (``scene_depth``) has a surface nearer than the point by more than
    ``tolerance`` [m] is hidden by the scene (a bottle's body inside its rack cell) and has
    no partner in the goal cloud. Points outside the image are dropped.
    """
    vis = visible_points(points_o, T_wo, camera.T_wc[:3, 3])
    if scene_depth is None or len(vis) == 0:
        return vis
    pc = transform_points(camera.T_cw @ T_wo, vis)
    z = np.maximum(pc[:, 2], 1e-6)
    u = np.round(camera.K[0, 0] * pc[:, 0] / z + camera.K[0, 2]).astype(int)
    v = np.round(camera.K[1, 1] * pc[:, 1] / z + camera.K[1, 2]).astype(int)
    H, W = scene_depth.shape
    inside = (pc[:, 2] > 1e-3) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    keep = np.zeros(len(vis), bool)
    sd = scene_depth[v[inside], u[inside]]
    keep[inside] = (sd <= 0) | (pc[inside, 2] < sd + tolerance)
    return vis[keep]


@dataclass
class PoseResult:
    """Output of ``estimate_pose``: hypotheses best-first plus diagnostics.

    Attributes:
        hypotheses: the pose hypotheses, best first.
        provider: correspondence provider of the best.
        timings: seconds per step.
        n_goal_points: points of the goal cloud.
        cloud_w: ``(N, 3)`` the DBSCAN-cleaned goal cloud in the world [m] the poses were fitted to.
    """

    hypotheses: list[PoseHypothesis]
    provider: str
    timings: dict[str, float] = field(default_factory=dict)
    n_goal_points: int = 0
    cloud_w: np.ndarray | None = None

    @property
    def best(self) -> PoseHypothesis:
        return self.hypotheses[0]


def estimate_pose(
    image: np.ndarray,
    mask: np.ndarray,
    depth: np.ndarray,
    camera: Camera,
    asset: Asset,
    config: PoseConfig = PoseConfig(),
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


def _goal_view(inputs: "PoseSearchInputs") -> tuple[GoalView, np.ndarray]:
    """The goal crop a provider matches against, and its pixels off depth edges (``_edge_free``)."""
    image, mask, depth, camera, config = inputs.image, inputs.mask, inputs.depth, inputs.camera, inputs.config
    ys, xs = np.nonzero(mask)
    pad = 4
    y0, y1 = max(ys.min() - pad, 0), min(ys.max() + pad + 1, mask.shape[0])
    x0, x1 = max(xs.min() - pad, 0), min(xs.max() + pad + 1, mask.shape[1])
    Kc = camera.K.copy()
    Kc[0, 2] -= x0
    Kc[1, 2] -= y0
    gv = GoalView(np.ascontiguousarray(image[y0:y1, x0:x1]), depth[y0:y1, x0:x1], mask[y0:y1, x0:x1], Kc,
                  camera.T_wc, inputs.cloud_w)
    return gv, _edge_free(gv.depth, gv.mask, config.edge_threshold)


def _lifted_pairs(prov, tpl: Template, gv: GoalView, ok_goal: np.ndarray, config: PoseConfig,
                  camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """``(A (N, 3) object frame, B (N, 3) world)``: the provider's matches of ``tpl`` lifted through both depths."""
    uv_t, uv_g = prov.match(tpl, gv)
    ok_t = _edge_free(tpl.depth, tpl.mask, config.edge_threshold)
    a_c, va = _lift(uv_t, tpl.depth, ok_t, tpl.K)
    b_c, vb = _lift(uv_g, gv.depth, ok_goal, gv.K)
    v = va & vb
    return transform_points(inv_T(tpl.T_co), a_c[v]), transform_points(camera.T_wc, b_c[v])


def _sift_template(st: "PoseSearchState", m: int) -> tuple[np.ndarray, np.ndarray]:
    """Template ``m`` of the Hopf grid rendered, SIFT-matched to the goal crop and lifted (``_lifted_pairs``)."""
    return _lifted_pairs(st.sift, st.template(m), st.goal_view, st.ok_goal, st.config, st.camera)


def _estimate_pose(pmap: SceneMap, rng: np.random.Generator, tim: dict, t0: float) -> PoseResult:
    st: PoseSearchState = pmap.state
    inp, config, camera, asset, cloud = st.inputs, st.config, st.camera, st.inputs.asset, st.inputs.cloud_w
    if config.provider == "geometric" or (config.provider == "auto" and not _textured(asset)):
        # A plain-coloured target gives image features nothing to hold on to: ``auto`` leaves
        # out the templates and their matching (0.6 s a scene; on the goal benchmark's plates,
        # hanger and tubes its SIFT starts never changed a result).
        return _geometric_result(pmap, [], tim, t0)
    t = time.perf_counter()
    rotations = hopf_grid(config.n_sphere, config.n_inplane)
    every = np.arange(len(rotations))
    provider_name = config.provider
    found: dict[int, tuple] = {}
    templates: list[Template] = []
    if provider_name in ("auto", "sift"):
        # Rendered and matched template by template on the search's processes. ``auto`` matches a
        # spread quarter of the grid first and renders the rest only when one of those templates
        # finds ``min_matches``: a textured target seen from where its texture barely shows (most
        # of the goal benchmark's scenes) costs a quarter of the templates.
        first = every[::4] if provider_name == "auto" else every
        n_goal = max(st.sift.n_goal, 1)

        def match(idx: np.ndarray) -> None:
            for m, (A, B) in zip(idx.tolist(), pmap.map(_sift_template, idx.tolist())):
                found[m] = (m, A, B, n_goal)

        match(first)
        if len(first) < len(every) and max((len(c[1]) for c in found.values()), default=0) >= config.min_matches:
            match(np.setdiff1d(every, first))
        tim["templates"] = time.perf_counter() - t  # rendering and matching, interleaved
        t = time.perf_counter()
        if provider_name == "auto":
            provider_name = "sift"
            if max((len(c[1]) for c in found.values()), default=0) < config.min_matches:
                found = {}
    elif provider_name in ("dinov3", "fpfh"):
        templates = render_templates(asset, float(camera.K[0, 0]), st.template_distance, rotations,
                                     R_wc=camera.T_wc[:3, :3], margin=config.template_margin)
        tim["templates"] = time.perf_counter() - t
        t = time.perf_counter()
        gv, ok_goal = st.goal_view, st.ok_goal
        if provider_name == "dinov3":
            prov = DinoProvider(config.dino_path or "")
            prov.prepare(gv)
            n_goal = max(prov.n_goal, 1)
            for m, tpl in enumerate(templates):
                found[m] = (m, *_lifted_pairs(prov, tpl, gv, ok_goal, config, camera), n_goal)
        else:
            n_goal = max(len(_o3d_cloud(cloud).voxel_down_sample(config.voxel).points), 1)
            for m, tpl in enumerate(templates):
                A, B = fpfh_pairs(tpl, gv, config.voxel, inp.seed + m)
                found[m] = (m, A, B, n_goal)
    else:
        raise ImEngineError(f"pose: unknown correspondence provider '{config.provider}'")
    cands = [found[m] for m in sorted(found)]  # template order: RANSAC draws its samples in it

    if config.provider == "auto":
        # Feature poses become extra starts of the geometric search; one score ranks all.
        inits = []
        for m, A, B, n_goal in cands:
            if len(A) < config.min_matches:
                continue
            fit, inl = ransac_kabsch(A, B, config.inlier_threshold, config.ransac_iters, rng)
            if fit is not None and inl.sum() >= config.min_matches:
                inits.append((int(inl.sum()), fit.T))
        inits.sort(key=lambda x: -x[0])
        tim["matching"] = time.perf_counter() - t
        return _geometric_result(pmap, [T for _, T in inits[: config.top_k]], tim, t0)
    scored = []
    for m, A, B, n_goal in cands:
        fit, inl = ransac_kabsch(A, B, config.inlier_threshold, config.ransac_iters, rng)
        if fit is None:
            continue
        recall = inl.sum() / n_goal
        score = recall * np.exp(-fit.rmse / config.inlier_threshold)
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
        hyps.append(PoseHypothesis(np.asarray(T).copy(), float(r2.fitness * (0.5 + 0.5 * min(score / scored[0][0], 1.0))),
                                   float(r2.inlier_rmse), float(r2.fitness), provider_name, m, n_in, fit.rmse))
    hyps.sort(key=lambda h: -h.score)
    tim["icp"] = time.perf_counter() - t
    tim["total"] = time.perf_counter() - t0
    return PoseResult(hyps, provider_name, tim, len(cloud), cloud)


# ----------------------------------------------------------------------------- depth-geometric provider


def silhouette_iou(points_o: np.ndarray, T_wo: np.ndarray, camera: Camera, mask: np.ndarray,
                   scene_depth: np.ndarray | None = None, radius_px: int = 1, tolerance: float = 0.01) -> float:
    """IoU of the posed object's projected silhouette with ``mask``, aware of occlusion.

    The silhouette is the dense surface samples projected into the image and dilated by
    ``radius_px``. A silhouette pixel outside the mask counts against the pose only if a
    surface point there lies in front of the static scene (``scene_depth`` minus
    ``tolerance``): behind the anchor the target may be hidden, in front of it it would be seen.

    Args:
        points_o: ``(N, 3)`` dense surface points in the object frame [m].
        T_wo: ``(4, 4)`` pose.
        camera: the goal view.
        mask: ``(H, W)`` bool target mask.
        scene_depth: ``(H, W)`` z-depth [m] of the scene without the target (``s0``), or ``None``
            (then every silhouette pixel counts).
        radius_px: splat radius [px].
        tolerance: depth margin [m] of the occlusion test.
    """
    H, W = mask.shape
    pc = transform_points(camera.T_cw @ T_wo, points_o)
    pc = pc[pc[:, 2] > 1e-3]
    uv = (camera.K @ (pc / pc[:, 2:3]).T).T[:, :2]
    ys, xs = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))  # the mask's rows and columns
    pad = 30 + radius_px
    y0, y1 = max(ys[0] - pad, 0), min(ys[-1] + pad + 1, H)
    x0, x1 = max(xs[0] - pad, 0), min(xs[-1] + pad + 1, W)
    c = np.round(uv[:, 0]).astype(int)
    r = np.round(uv[:, 1]).astype(int)
    inside = (c >= x0) & (c < x1) & (r >= y0) & (r < y1)
    outside = int(((~inside) & (c >= 0) & (c < W) & (r >= 0) & (r < H)).sum() > 0) * int((~inside).sum())
    c, r, z = c[inside], r[inside], pc[inside, 2]
    front = np.ones(len(z), bool) if scene_depth is None else z < scene_depth[r, c] - tolerance
    k = np.ones((2 * radius_px + 1,) * 2, np.uint8)
    sil = np.zeros((y1 - y0, x1 - x0), np.uint8)
    sil[r - y0, c - x0] = 1
    seen = np.zeros_like(sil)
    seen[r[front] - y0, c[front] - x0] = 1
    sil = cv2.dilate(sil, k).astype(bool)
    seen = cv2.dilate(seen, k).astype(bool)
    m = mask[y0:y1, x0:x1]
    inter = int((sil & m).sum())
    union = int(m.sum()) + int((seen & ~m).sum()) + outside
    return inter / union if union else 0.0


@dataclass
class PoseSearchInputs:
    """One scene's inputs to the geometric and render-and-compare searches.

    Picklable: every process that takes part in the search (``search_pool``) opens its own
    ``PoseSearchState`` from them. ``image`` and ``depth`` are needed by render-and-compare only.
    """

    cloud_w: np.ndarray
    mask: np.ndarray
    camera: Camera
    asset: Asset
    config: PoseConfig
    scene_depth: np.ndarray | None = None
    seed: int = 0
    image: np.ndarray | None = None
    depth: np.ndarray | None = None
    scene_rgb: np.ndarray | None = None

    def open(self) -> "PoseSearchState":
        return PoseSearchState(self)


class PoseSearchState:
    """What the searches' steps work with in one process: surface samples, the goal cloud's
    Open3D cloud and KD-tree, and (given an image) the render-and-compare renderer."""

    def __init__(self, inputs: PoseSearchInputs):
        from scipy.spatial.transform import Rotation

        self.inputs = inputs
        self.config, self.camera, self.mask = inputs.config, inputs.camera, inputs.mask
        self.scene_depth = inputs.scene_depth
        config, asset = inputs.config, inputs.asset
        self.pts = asset.sample_surface(config.geo_points, seed=inputs.seed)
        self.dense = asset.sample_surface(4 * config.geo_points, seed=inputs.seed + 1)
        self.centroid = inputs.cloud_w.mean(axis=0)
        self.tgt = _o3d_cloud(inputs.cloud_w)
        self.tree = cKDTree(inputs.cloud_w)  # built once: every start's model-to-goal distances query it
        if inputs.image is not None and inputs.depth is not None:
            self.c_o, self.axes_o = turn_axes(asset)
            self.long_axis = principal_axes(asset)[1][:, -1]
            angles = np.radians(np.arange(config.rc_step_deg, 360.0 - 1e-6, config.rc_step_deg))
            rot = Rotation.from_rotvec
            self.turns = [make_T()] + [make_T(R, self.c_o[:, k] - R @ self.c_o[:, k])
                                       for k in range(self.axes_o.shape[1]) for a in angles
                                       for R in [rot(a * self.axes_o[:, k]).as_matrix()]]
            self.half_turns = [(rot(np.pi * self.axes_o[:, k]).as_matrix(), self.c_o[:, k])
                               for k in range(self.axes_o.shape[1])]
        self._rotations = hopf_grid(config.n_sphere, config.n_inplane)  # the templates' grid
        self._hr = None
        self._resolution = None
        self._templates = None
        self._goal_view = None
        self._sift = None

    @property
    def template_distance(self) -> float:
        """z [m] of the templates' object origin: the goal cloud's median depth plus half the target's radius."""
        radius = float(self.inputs.asset.mesh.bounding_sphere.primitive.radius)
        c_c = transform_points(self.camera.T_cw, self.inputs.cloud_w)
        return float(np.median(c_c[:, 2])) + 0.5 * radius

    def template(self, m: int) -> Template:
        """Template ``m`` of the Hopf grid (``n_sphere`` x ``n_inplane``), lit as the goal view."""
        config = self.config
        if self._templates is None:
            self._templates = TemplateRenderer(self.inputs.asset, float(self.camera.K[0, 0]), self.template_distance,
                                               R_wc=self.camera.T_wc[:3, :3], margin=config.template_margin)
        return self._templates.render(self._rotations[m])

    def _view(self) -> tuple[GoalView, np.ndarray]:
        if self._goal_view is None:
            self._goal_view = _goal_view(self.inputs)
        return self._goal_view

    @property
    def goal_view(self) -> GoalView:
        """The goal crop providers match against."""
        return self._view()[0]

    @property
    def ok_goal(self) -> np.ndarray:
        """The goal crop's pixels off depth edges (``_edge_free``)."""
        return self._view()[1]

    @property
    def sift(self) -> SiftProvider:
        """SIFT prepared on the goal crop."""
        if self._sift is None:
            self._sift = SiftProvider(self.config.ratio)
            self._sift.prepare(self.goal_view)
        return self._sift

    @property
    def hr(self):
        """The render-and-compare renderer (``render_compare.HypothesisRenderer``), built on first use:
        the geometric search does not wait for it."""
        if self._hr is None:
            from .render_compare import HypothesisRenderer

            inp, config = self.inputs, self.config
            if inp.image is None or inp.depth is None:
                raise ImEngineError("pose search: render-and-compare needs the image and its depth")
            self._hr = HypothesisRenderer(inp.asset, self.camera, inp.image, self.mask, inp.depth, self.scene_depth,
                                          max_side=config.rc_final_side, appearance_weight=config.rc_appearance_weight,
                                          scene_rgb=inp.scene_rgb, composite_weight=config.rc_composite_weight,
                                          depth_smoothing_px=config.rc_depth_smoothing_px)
            self._resolution = (config.rc_final_side, None)  # the renderer's own
        return self._hr

    def at(self, side: int, pad: float | None = None) -> None:
        """Renders and compares at ``side`` [px] in the window ``pad`` from now on (``HypothesisRenderer.set_resolution``)."""
        if (side, pad) != self._resolution:
            self.hr.set_resolution(side, pad=pad)
            self._resolution = (side, pad)

    def icp_refine(self, T: np.ndarray) -> np.ndarray:
        """The pose registered to the goal cloud: its unoccluded points, point-to-point ICP at twice, then once the ICP distance."""
        config = self.config
        for dist in (2 * config.icp_distance, config.icp_distance):
            vis = unoccluded_points(self.pts, T, self.camera, self.scene_depth)
            if len(vis) < 10:
                break
            r = _reg.registration_icp(_o3d_cloud(vis), self.tgt, dist, T, _reg.TransformationEstimationPointToPoint(),
                                      _reg.ICPConvergenceCriteria(max_iteration=config.geo_icp_iters))
            T = np.asarray(r.transformation).copy()
        return T

    def recentre(self, T: np.ndarray) -> np.ndarray:
        """The pose moved so that its unoccluded points' mean lies on the goal cloud's centroid."""
        vis = unoccluded_points(self.pts, T, self.camera, self.scene_depth)
        if len(vis):
            T = T.copy()
            T[:3, 3] += self.centroid - transform_points(T, vis).mean(axis=0)
        return T

    def close(self) -> None:
        if self._hr is not None:
            self._hr.close()
        if self._templates is not None:
            self._templates.close()


def geometric_hypotheses(
    cloud_w: np.ndarray,
    mask: np.ndarray,
    camera: Camera,
    asset: Asset,
    config: PoseConfig = PoseConfig(),
    scene_depth: np.ndarray | None = None,
    seed: int = 0,
    initial: list[np.ndarray] | None = None,
) -> list[tuple[float, np.ndarray, float, float, float]]:
    """Depth-geometric pose hypotheses: ICP from every Hopf rotation, scored by depth and silhouette.

    For each rotation of a Hopf grid (``geo_n_sphere`` x ``geo_n_inplane``, as object-to-camera
    rotations like the templates') the object's camera-facing points are centred on the
    goal cloud and registered with point-to-point ICP (Open3D) at the ``geo_icp_scales``
    correspondence distances in turn; each result is
    scored by ``f_model · f_goal · exp(-rmse / d) · (1 + w · IoU_silhouette)``
    where ``f_model`` and ``f_goal`` are the fractions of visible model and goal points
    with a partner within ``d`` (half the ICP distance). This needs no texture, so it
    serves plain-coloured and thin targets where image features fail.

    Args:
        cloud_w: ``(N, 3)`` goal cloud in the world [m].
        mask: ``(H, W)`` bool target mask.
        camera: the goal view.
        asset: the target asset.
        config: settings (``n_sphere``, ``n_inplane``, ``geo_*``, ``icp_distance``).
        scene_depth: ``(H, W)`` z-depth [m] of the scene without the target (occlusion-aware silhouette).
        seed: surface sampling seed.
        initial: extra ``(4, 4)`` initial poses (e.g. from image features) refined and scored alike.

    Returns:
        ``(start index, (score, T_wo, rmse, fitness, silhouette_iou))`` tuples, best first
        (indices past the grid are the ``initial`` poses).
    """
    inputs = PoseSearchInputs(cloud_w, mask, camera, asset, config, scene_depth, seed)
    with scene_map(inputs, config.processes) as pmap:
        return _geometric_search(pmap, initial)


def _geometric_search(pmap: SceneMap, initial: list[np.ndarray] | None) -> list:
    """``geometric_hypotheses`` on an opened scene: the ICP starts mapped over its processes."""
    starts = [("grid", R_co) for R_co in hopf_grid(pmap.state.config.geo_n_sphere, pmap.state.config.geo_n_inplane)]
    starts += [("initial", T0) for T0 in initial or []]
    coarse = list(enumerate(pmap.map(_geo_run, starts)))
    coarse.sort(key=lambda h: -h[1][0])
    return coarse


def _geo_run(st: "PoseSearchState", start: tuple) -> tuple[float, np.ndarray, float, float, float]:
    """One ICP start of the geometric search, registered and scored (``geometric_hypotheses``)."""
    config, camera, scene_depth, pts = st.config, st.camera, st.scene_depth, st.pts
    kind, X = start
    if kind == "grid":
        # The rotation's camera-facing points centred on the goal cloud.
        R_wo = camera.T_wc[:3, :3] @ X
        T = make_T(R_wo, np.zeros(3))
        vis = unoccluded_points(pts, make_T(R_wo, st.centroid), camera, scene_depth)
        if len(vis) < 10:
            vis = visible_points(pts, make_T(R_wo, st.centroid), camera.T_wc[:3, 3])
        T[:3, 3] = st.centroid - R_wo @ vis.mean(axis=0)
    else:
        T = X
    for dist, iters in ((f * config.icp_distance, config.geo_icp_iters) for f in config.geo_icp_scales):
        vis = unoccluded_points(pts, T, camera, scene_depth)
        if len(vis) < 10:
            return 0.0, T, np.inf, 0.0, 0.0
        r = _reg.registration_icp(_o3d_cloud(vis), st.tgt, dist, T, _reg.TransformationEstimationPointToPoint(),
                                  _reg.ICPConvergenceCriteria(max_iteration=iters))
        T = np.asarray(r.transformation).copy()
    vis_w = transform_points(T, unoccluded_points(pts, T, camera, scene_depth))
    if len(vis_w) < 10:
        return 0.0, T, np.inf, 0.0, 0.0
    d_in = 0.5 * config.icp_distance
    d_model = st.tree.query(vis_w)[0]
    d_goal = np.asarray(st.tgt.compute_point_cloud_distance(_o3d_cloud(vis_w)))
    f_m, f_g = float((d_model < d_in).mean()), float((d_goal < d_in).mean())
    rmse = float(np.sqrt(np.mean(np.minimum(d_model, 3 * d_in) ** 2)))
    iou = silhouette_iou(st.dense, T, camera, st.mask, scene_depth)
    score = f_m * f_g * np.exp(-rmse / d_in) * (1.0 + config.geo_silhouette_weight * iou)
    return float(score), T, rmse, f_m, iou


def _distinct(hyps: list, min_deg: float = 20.0, min_dist: float = 0.02) -> list:
    """Hypotheses (best first) with pairwise rotation or translation differences above the limits."""
    out = []
    for h in hyps:
        T = h[1][1]
        if all(np.linalg.norm(T[:3, 3] - o[1][1][:3, 3]) > min_dist
               or np.degrees(np.arccos(np.clip((np.trace(T[:3, :3].T @ o[1][1][:3, :3]) - 1) / 2, -1, 1))) > min_deg
               for o in out):
            out.append(h)
    return out


def principal_axes(asset: Asset) -> tuple[np.ndarray, np.ndarray]:
    """``(centre (3,), axes (3, 3) columns)``: mean and principal directions of the target's surface (object frame)."""
    p = asset.sample_surface(4000, seed=0)
    _, v = np.linalg.eigh(np.cov(p.T))
    return p.mean(axis=0), v


def turn_axes(asset: Asset, min_deg: float = 10.0, min_offset: float = 0.005) -> tuple[np.ndarray, np.ndarray]:
    """``(centres (3, K), axes (3, K))`` columns: the object frame's axes (through its origin) and the
    surface's principal axes (through the surface centre).

    Asset frames put axes of (near-)symmetry on x, y or z through the origin (a mug's cup
    axis), but not always: the principal axes add the shape's own. A principal axis is left
    out only where it repeats an object axis: within ``min_deg`` of it and through a centre
    within ``min_offset`` [m] of that axis (a tube's origin is its bottom, so a half turn
    about its x axis through the origin is not the end-over-end flip about its middle).
    """
    c, v = principal_axes(asset)
    axes = [np.eye(3)[:, k] for k in range(3)]
    centres = [np.zeros(3)] * 3
    for k in range(3):
        a = v[:, k]
        repeats = [abs(float(a @ b)) >= np.cos(np.radians(min_deg))
                   and np.linalg.norm(np.cross(c - o, b)) < min_offset for b, o in zip(axes, centres)]
        if not any(repeats):
            axes.append(a)
            centres.append(c)
    return np.stack(centres, axis=1), np.stack(axes, axis=1)




def render_compare_search(
    hyps: list,
    image: np.ndarray,
    mask: np.ndarray,
    depth: np.ndarray,
    cloud_w: np.ndarray,
    camera: Camera,
    asset: Asset,
    config: PoseConfig,
    scene_depth: np.ndarray | None,
    seed: int = 0,
    scene_rgb: np.ndarray | None = None,
) -> list[tuple[float, np.ndarray, float]]:
    """Render-and-compare search round the best geometric hypotheses.

    The ICP hypotheses fit the depth, but poses related by a (near-)symmetry of the
    shape fit it equally (a mug turned about its body axis, a tube flipped end over end,
    a bottle reversed). The search, coarse to fine (``render_compare.HypothesisRenderer``,
    one GL context):

    1. *Turns* (at ``rc_search_side`` px): each of the ``rc_candidates`` best distinct
       hypotheses is turned by multiples of ``rc_step_deg`` about the ``turn_axes``,
       re-centred on the goal cloud, then across the view on the observed mask
       (``centre_on_mask``: the cloud's centroid carries the depth's bias, and a few
       millimetres off, a right turn scores below wrong ones), and scored on silhouette,
       depth, appearance and the composite over ``s0``.
    2. *Local refinement* of the ``rc_icp`` best distinct turns: ICP on the goal cloud and
       centring on the mask, then a
       coarse rotation and translation search on the render score, so that every basin
       (the true pose and its symmetric alternatives) is compared at its own optimum.
    3. *Final* (at ``rc_final_side`` px): the ``rc_final`` best are refined in translation
       (along the ray and in the image plane; thin targets' depth is biased by edge
       bleeding) and in rotation (texture fixes the angle about a symmetry axis), then
       moved along the view to the distance the depth shows for a drawn size within
       ``rc_scale_range`` (``fit_scale``).

    Deviation from the paper: the paper ranks template matches and refines one pose by
    ICP; this adds a render-and-compare stage, since with simulated depth the plain
    ICP score cannot tell apart the shape's symmetric poses. The paper does not fit the
    drawn size either; the edit's few percent of scale would otherwise show as a
    translation error along the view (about 30 mm for a hanger a metre away).

    Returns:
        ``(render score, T_wo, silhouette IoU)`` best first: the refined finalists, then the
        other locally refined basins (the top hypotheses later stages may fall back on).
    """
    inputs = PoseSearchInputs(cloud_w, mask, camera, asset, config, scene_depth, seed, image, depth, scene_rgb)
    with scene_map(inputs, config.processes) as pmap:
        return _render_compare(pmap, hyps)


def _render_compare(pmap: SceneMap, hyps: list) -> list[tuple[float, np.ndarray, float]]:
    """``render_compare_search`` on an opened scene, each stage's independent poses mapped over its processes."""
    st: PoseSearchState = pmap.state
    config = st.config
    # 1. Turns: a turn about an axis through c is T · [R | c - R c].
    bases = [h[1][1] for h in _distinct(hyps)[: config.rc_candidates]]
    turned = pmap.map(_rc_turn, [T @ D for T in bases for D in st.turns])
    n_turns = len(st.turns)
    n_colour = max(int(np.ceil(config.rc_colour_fraction * n_turns)), 1)
    chosen = []
    for b in range(len(bases)):
        sils = [-sil for _, sil in turned[b * n_turns:(b + 1) * n_turns]]
        # The silhouette (a depth render) ranks the turns; the best are scored in full (colour).
        chosen += [turned[b * n_turns + i][0] for i in np.argsort(sils, kind="stable")[:n_colour]]
    cands = list(zip(pmap.map(_rc_score, chosen), chosen))
    cands.sort(key=lambda x: -x[0])
    # 2. Each distinct basin on the goal cloud (ICP), centred on the mask and slid along its long axis.
    slid = pmap.map(_rc_basin, [h[1][1] for h in _distinct([(0, (0, T)) for _, T in cands])[: config.rc_icp]])
    slid.sort(key=lambda x: -x[0])
    # Only basins that come close to the best one are worth the local search; the
    # others stay as they are, as fallback hypotheses.
    searched = [i for i, (sc0, _) in enumerate(slid) if i < config.rc_refine and sc0 >= config.rc_keep_ratio * slid[0][0]]
    local = list(slid)
    for i, r in zip(searched, pmap.map(_rc_local, [slid[i][1] for i in searched])):
        local[i] = r
    local.sort(key=lambda x: -x[0])
    # Symmetric alternatives of the best: its half turns about the turn axes, each
    # refined like the rest, so a flip is judged at its own optimum.
    if local:
        T0, limit = local[0][1], config.rc_flip_ratio * local[0][0]
        flips = [(T0 @ make_T(R, c - R @ c), limit) for R, c in st.half_turns]
        local += [r for r in pmap.map(_rc_flip, flips) if r is not None]
        local.sort(key=lambda x: -x[0])
    local = [(h[1][0], h[1][1]) for h in _distinct([(0, h) for h in local])]
    # 3. Final: the finalists refined at the final resolution; the other basins follow, scored there.
    keep = max(config.rc_keep_ratio, config.rc_final_ratio)
    finalists = [T for i, (sc0, T) in enumerate(local) if i < config.rc_final and sc0 >= keep * local[0][0]]
    # Finalists take the processes one each; those left over (3 on 2 processes) are refined here,
    # each sweep's poses scored on all of them (``HypothesisRenderer.score_many``).
    n_each = len(finalists) - len(finalists) % pmap.processes
    out = pmap.map(_rc_final, finalists[:n_each])
    if n_each < len(finalists):
        st.at(config.rc_final_side, config.rc_final_pad)
        st.hr.score_many = lambda poses: pmap.map(_rc_final_render_score, poses)
        try:
            out += [_rc_final(st, T) for T in finalists[n_each:]]
        finally:
            st.hr.score_many = None
    out.sort(key=lambda x: -x[0])
    for (_, T), (total, sil) in zip(local[len(finalists):], pmap.map(_rc_final_score, [T for _, T in local[len(finalists):]])):
        out.append((min(total, out[-1][0] - 1e-6) if out else total, T, sil))
    return out


# The render-and-compare search's steps: each takes the process's opened scene and one pose.

def _rc_turn(st: "PoseSearchState", T: np.ndarray) -> tuple[np.ndarray, float]:
    """A turned candidate re-centred on the goal cloud, then across the view on the mask, and its silhouette cue."""
    st.at(st.config.rc_search_side)
    return st.hr.centred_silhouette(st.recentre(T))


def _rc_score(st: "PoseSearchState", T: np.ndarray) -> float:
    st.at(st.config.rc_search_side)
    return st.hr.score(T).total


def _rc_basin(st: "PoseSearchState", T: np.ndarray) -> tuple[float, np.ndarray]:
    """ICP on the goal cloud, centring on the mask, then the best slide along the long axis."""
    st.at(st.config.rc_search_side)
    hr, config = st.hr, st.config
    T = hr.centre_on_mask(st.icp_refine(T))
    # Slide along the long axis: a partly hidden, elongated target (a tube in its rack)
    # fits the depth about as well shifted along itself; the silhouette ends decide.
    axis_w = T[:3, :3] @ st.long_axis
    best = (hr.score(T).total, T)
    for off in np.linspace(-config.rc_slide, config.rc_slide, 13):
        Ts = T.copy()
        Ts[:3, 3] += off * axis_w
        sc_s = hr.score(Ts).total
        if sc_s > best[0]:
            best = (sc_s, Ts)
    return best


def _rc_local(st: "PoseSearchState", T: np.ndarray, steps_deg: tuple[float, ...] = (10.0, 5.0)) -> tuple[float, np.ndarray]:
    """The coarse local search of a basin in rotation, then translation."""
    # The basins' poses now lie on the mask: the local search needs only the pixels round it.
    st.at(st.config.rc_search_side, st.config.rc_local_pad)
    T, _ = st.hr.refine_rotation(T, st.c_o, st.axes_o, steps_deg=steps_deg)
    T, sc = st.hr.refine_translation(T, rounds=1)
    return sc.total, T


def _rc_flip(st: "PoseSearchState", item: tuple[np.ndarray, float]) -> tuple[float, np.ndarray] | None:
    """A half turn of the best basin, searched locally when it scores at least the limit (``None``: it does not)."""
    T, limit = item
    st.at(st.config.rc_search_side, st.config.rc_local_pad)
    if st.hr.score(T).total < limit:
        return None
    return _rc_local(st, T, steps_deg=(5.0,))


def _rc_final(st: "PoseSearchState", T: np.ndarray) -> tuple[float, np.ndarray, float]:
    """A finalist refined at the final resolution in translation and rotation, then fitted in size."""
    st.at(st.config.rc_final_side, st.config.rc_final_pad)
    config, hr = st.config, st.hr
    T, _ = hr.refine_translation(T)
    T, sc = hr.refine_rotation(T, st.c_o, st.axes_o, steps_deg=config.rc_final_steps_deg)
    # The edit may draw the target slightly larger or smaller than its mesh: the
    # silhouette fits the size over the distance, the depth decides the distance.
    scales = np.linspace(*config.rc_scale_range, max(config.rc_scale_steps, 1))
    T, _, _ = hr.fit_scale(T, scales)
    return sc.total, T, sc.silhouette


def _rc_final_render_score(st: "PoseSearchState", T: np.ndarray):
    """``RenderScore`` of a pose at the final resolution."""
    st.at(st.config.rc_final_side, st.config.rc_final_pad)
    return st.hr.score(T)


def _rc_final_score(st: "PoseSearchState", T: np.ndarray) -> tuple[float, float]:
    st.at(st.config.rc_final_side, st.config.rc_final_pad)
    sc = st.hr.score(T)
    return sc.total, sc.silhouette


def _textured(asset: Asset) -> bool:
    """Whether any visual part of ``asset`` carries a texture image."""
    return any(part.texture is not None for part in asset.visual)


def _geometric_result(pmap: SceneMap, initial: list[np.ndarray], tim: dict, t0: float) -> PoseResult:
    """The geometric search from the Hopf grid and ``initial``, then render-and-compare (given an image)."""
    st: PoseSearchState = pmap.state
    inp, config = st.inputs, st.config
    t = time.perf_counter()
    hyps = _geometric_search(pmap, initial)
    n_grid = config.geo_n_sphere * config.geo_n_inplane
    out = [PoseHypothesis(T, sc, rmse, fit, "geometric" if i_start < n_grid else "sift", i_start, 0, float("nan"))
           for i_start, (sc, T, rmse, fit, iou) in hyps]
    out.sort(key=lambda h: -h.score)
    tim["geometric"] = time.perf_counter() - t
    if inp.image is not None and inp.depth is not None and config.rc_candidates > 0:
        t = time.perf_counter()
        # Render scores rank first; the geometric ones follow as fallbacks.
        out = [PoseHypothesis(T, 10.0 + sc, float("nan"), iou, "render_compare", -1, 0, float("nan"))
               for sc, T, iou in _render_compare(pmap, hyps)] + out
        tim["render_compare"] = time.perf_counter() - t
    tim["total"] = time.perf_counter() - t0
    return PoseResult(out[: config.top_k], out[0].provider, tim, len(inp.cloud_w), inp.cloud_w)
