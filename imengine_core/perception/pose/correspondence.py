"""Correspondences between a template and the goal crop, from image features or 3D features.

Pixel providers (``sift``: OpenCV SIFT + Lowe ratio test; ``dinov3``: dense ViT features) give
matched pixels, which are lifted through the template depth into the object frame and through
the aligned depth into the world; ``fpfh`` (Open3D FPFH + feature RANSAC) pairs 3D points directly.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np
import open3d as o3d

from ...errors import ImEngineError
from ...geometry.camera import Camera, backproject
from ...geometry.se3 import inv_T, transform_points
from .cloud import edge_free, o3d_cloud
from .registration import REG
from .templates import Template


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
    """Gives pixel correspondences ``(uv_template (N, 2), uv_goal (N, 2))`` [px] per template
    (``fpfh_pairs`` gives 3D pairs instead)."""

    name: str

    def prepare(self, goal: GoalView) -> None: ...

    def match(self, template: Template, goal: GoalView) -> tuple[np.ndarray, np.ndarray]: ...


class SiftProvider:
    """OpenCV SIFT on template and goal crop (inside masks), Lowe ratio test."""

    name = "sift"

    def __init__(self, ratio: float = 0.8):
        self.ratio = ratio
        self.sift = cv2.SIFT_create()  # type: ignore[attr-defined]  # cv2 stub lacks SIFT_create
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
        inside = mask[np.clip(uv[:, 1].astype(int), 0, mask.shape[0] - 1),
                      np.clip(uv[:, 0].astype(int), 0, mask.shape[1] - 1)]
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


def _fpfh(pc: o3d.geometry.PointCloud, voxel: float):
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=voxel * 3, max_nn=30))
    search = o3d.geometry.KDTreeSearchParamHybrid(radius=voxel * 6, max_nn=100)
    return REG.compute_fpfh_feature(pc, search)  # type: ignore[call-arg]  # open3d stub: ``indices`` is optional


def fpfh_pairs(template: Template, goal: GoalView, voxel: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """3D pairs ``(A_obj (N, 3), B_world (N, 3))`` from FPFH + feature RANSAC (Open3D)."""
    a = transform_points(inv_T(template.T_co), backproject(template.depth, template.K, template.mask))
    if len(a) < 10 or len(goal.cloud_w) < 10:
        return np.zeros((0, 3)), np.zeros((0, 3))
    src = o3d_cloud(a).voxel_down_sample(voxel)
    dst = o3d_cloud(goal.cloud_w).voxel_down_sample(voxel)
    fs, fd = _fpfh(src, voxel), _fpfh(dst, voxel)
    o3d.utility.random.seed(seed)
    res = REG.registration_ransac_based_on_feature_matching(
        src, dst, fs, fd, True, 2.0 * voxel, REG.TransformationEstimationPointToPoint(False), 3,
        [REG.CorrespondenceCheckerBasedOnEdgeLength(0.9), REG.CorrespondenceCheckerBasedOnDistance(2.0 * voxel)],
        REG.RANSACConvergenceCriteria(3000, 0.999),
    )
    c = np.asarray(res.correspondence_set, dtype=int).reshape(-1, 2)
    return np.asarray(src.points)[c[:, 0]], np.asarray(dst.points)[c[:, 1]]


def _lift(uv: np.ndarray, depth: np.ndarray, ok: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera points ``(N, 3)`` of pixels ``uv`` and a validity flag ``(N,)``."""
    c = np.clip(np.floor(uv[:, 0]).astype(int), 0, depth.shape[1] - 1)
    r = np.clip(np.floor(uv[:, 1]).astype(int), 0, depth.shape[0] - 1)
    z = depth[r, c].astype(float)
    valid = ok[r, c]
    p = np.stack([(uv[:, 0] - K[0, 2]) * z / K[0, 0], (uv[:, 1] - K[1, 2]) * z / K[1, 1], z], axis=1)
    return p, valid


def crop_goal_view(image: np.ndarray, mask: np.ndarray, depth: np.ndarray, camera: Camera, cloud_w: np.ndarray,
                   edge_threshold: float) -> tuple[GoalView, np.ndarray]:
    """The goal crop round the mask a provider matches against, and its pixels off depth edges (``edge_free``)."""
    ys, xs = np.nonzero(mask)
    pad = 4
    y0, y1 = max(ys.min() - pad, 0), min(ys.max() + pad + 1, mask.shape[0])
    x0, x1 = max(xs.min() - pad, 0), min(xs.max() + pad + 1, mask.shape[1])
    Kc = camera.K.copy()
    Kc[0, 2] -= x0
    Kc[1, 2] -= y0
    gv = GoalView(np.ascontiguousarray(image[y0:y1, x0:x1]), depth[y0:y1, x0:x1], mask[y0:y1, x0:x1], Kc,
                  camera.T_wc, cloud_w)
    return gv, edge_free(gv.depth, gv.mask, edge_threshold)


def lifted_pairs(prov: CorrespondenceProvider, tpl: Template, gv: GoalView, ok_goal: np.ndarray,
                 edge_threshold: float, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """``(A (N, 3) object frame, B (N, 3) world)``: the provider's matches of ``tpl`` lifted through both depths."""
    uv_t, uv_g = prov.match(tpl, gv)
    ok_t = edge_free(tpl.depth, tpl.mask, edge_threshold)
    a_c, va = _lift(uv_t, tpl.depth, ok_t, tpl.K)
    b_c, vb = _lift(uv_g, gv.depth, ok_goal, gv.K)
    v = va & vb
    return transform_points(inv_T(tpl.T_co), a_c[v]), transform_points(camera.T_wc, b_c[v])
