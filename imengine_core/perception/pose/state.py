"""One scene's search state: what every process that takes part in the pose searches opens from the inputs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ...assets.asset import Asset
from ...errors import ImEngineError
from ...geometry.camera import Camera
from ...geometry.hopf import hopf_grid
from ...geometry.se3 import transform_points
from .cloud import o3d_cloud, unoccluded_points
from .config import PoseConfig
from .correspondence import GoalView, SiftProvider, crop_goal_view
from .registration import icp_to
from .render_refine import HypothesisRenderer
from .templates import Template, TemplateRenderer
from .turns import half_turns, principal_axes, turn_axes, turns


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

    def open(self) -> PoseSearchState:
        return PoseSearchState(self)


class PoseSearchState:
    """What the searches' steps work with in one process: surface samples, the goal cloud's
    Open3D cloud and KD-tree, and (given an image) the render-and-compare renderer."""

    def __init__(self, inputs: PoseSearchInputs):
        self.inputs = inputs
        self.config, self.camera, self.mask = inputs.config, inputs.camera, inputs.mask
        self.scene_depth = inputs.scene_depth
        config, asset = inputs.config, inputs.asset
        self.pts = asset.sample_surface(config.geometric.points, seed=inputs.seed)
        self.dense = asset.sample_surface(4 * config.geometric.points, seed=inputs.seed + 1)
        self.centroid = inputs.cloud_w.mean(axis=0)
        self.tgt = o3d_cloud(inputs.cloud_w)
        self.tree = cKDTree(inputs.cloud_w)  # built once: every start's model-to-goal distances query it
        if inputs.image is not None and inputs.depth is not None:
            self.c_o, self.axes_o = turn_axes(asset)
            self.long_axis = principal_axes(asset)[1][:, -1]
            self.turns = turns(self.c_o, self.axes_o, config.render_compare.step_deg)
            self.half_turns = half_turns(self.c_o, self.axes_o)
        self._rotations = hopf_grid(config.templates.n_sphere, config.templates.n_inplane)  # the templates' grid
        self._hr: HypothesisRenderer | None = None
        self._resolution: tuple[int, float | None] | None = None
        self._templates: TemplateRenderer | None = None
        self._goal_view: tuple[GoalView, np.ndarray] | None = None
        self._sift: SiftProvider | None = None

    @property
    def template_distance(self) -> float:
        """z [m] of the templates' object origin: the goal cloud's median depth plus half the target's radius."""
        radius = float(self.inputs.asset.mesh.bounding_sphere.primitive.radius)
        c_c = transform_points(self.camera.T_cw, self.inputs.cloud_w)
        return float(np.median(c_c[:, 2])) + 0.5 * radius

    def template(self, m: int) -> Template:
        """Template ``m`` of the Hopf grid (``templates.n_sphere`` x ``templates.n_inplane``), lit as the goal view."""
        if self._templates is None:
            self._templates = TemplateRenderer(self.inputs.asset, float(self.camera.K[0, 0]), self.template_distance,
                                               R_wc=self.camera.T_wc[:3, :3], margin=self.config.templates.margin)
        return self._templates.render(self._rotations[m])

    def _view(self) -> tuple[GoalView, np.ndarray]:
        if self._goal_view is None:
            inp = self.inputs
            assert inp.image is not None and inp.depth is not None  # render-and-compare inputs
            self._goal_view = crop_goal_view(inp.image, inp.mask, inp.depth, inp.camera, inp.cloud_w,
                                             self.config.edge_threshold)
        return self._goal_view

    @property
    def goal_view(self) -> GoalView:
        """The goal crop providers match against."""
        return self._view()[0]

    @property
    def ok_goal(self) -> np.ndarray:
        """The goal crop's pixels off depth edges (``edge_free``)."""
        return self._view()[1]

    @property
    def sift(self) -> SiftProvider:
        """SIFT prepared on the goal crop."""
        if self._sift is None:
            self._sift = SiftProvider(self.config.templates.ratio)
            self._sift.prepare(self.goal_view)
        return self._sift

    @property
    def hr(self) -> HypothesisRenderer:
        """The render-and-compare renderer, built on first use: the geometric search does not wait for it."""
        if self._hr is None:
            inp, rc = self.inputs, self.config.render_compare
            if inp.image is None or inp.depth is None:
                raise ImEngineError("pose search: render-and-compare needs the image and its depth")
            self._hr = HypothesisRenderer(inp.asset, self.camera, inp.image, self.mask, inp.depth, self.scene_depth,
                                          max_side=rc.final_side, appearance_weight=rc.appearance_weight,
                                          scene_rgb=inp.scene_rgb, composite_weight=rc.composite_weight,
                                          depth_smoothing_px=rc.depth_smoothing_px)
            self._resolution = (rc.final_side, None)  # the renderer's own
        return self._hr

    def at(self, side: int, pad: float | None = None) -> None:
        """Renders and compares at ``side`` [px] in the window ``pad`` from now on
        (``HypothesisRenderer.set_resolution``)."""
        if (side, pad) != self._resolution:
            self.hr.set_resolution(side, pad=pad)
            self._resolution = (side, pad)

    def icp_refine(self, T: np.ndarray) -> np.ndarray:
        """The pose registered to the goal cloud: its unoccluded points, point-to-point ICP at twice,
        then once the ICP distance."""
        config = self.config
        for dist in (2 * config.icp_distance, config.icp_distance):
            vis = unoccluded_points(self.pts, T, self.camera, self.scene_depth)
            if len(vis) < 10:
                break
            T = icp_to(vis, self.tgt, T, dist, config.geometric.icp_iters)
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
