"""Settings of the goal-pose estimator: the shared ones, and one nested config per search."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class TemplateConfig:
    """The template-matching search: the template grid, its correspondences and their Kabsch-RANSAC fit.

    Attributes:
        n_sphere: Hopf grid base points; ``n_sphere * n_inplane`` templates.
        n_inplane: Hopf grid in-plane angles.
        margin: template image side over the projected object diameter.
        min_matches: SIFT matches in the best template below which ``auto`` keeps no SIFT start.
        ratio: Lowe ratio-test threshold.
        inlier_threshold: 3D residual [m] of a Kabsch-RANSAC inlier.
        ransac_iters: Kabsch-RANSAC hypotheses per template.
        voxel: voxel size [m] of the FPFH clouds.
        dino_path: local folder of a DINOv2/DINOv3 model (``provider='dinov3'``).
    """

    n_sphere: int = 6
    n_inplane: int = 8
    margin: float = 1.15
    min_matches: int = 6
    ratio: float = 0.8
    inlier_threshold: float = 0.008
    ransac_iters: int = 200
    voxel: float = 0.004
    dino_path: str | None = None


@dataclass(frozen=True)
class GeometricConfig:
    """The depth-geometric search: ICP from a grid of rotations, scored by depth and silhouette.

    The templates keep the paper's 48-rotation grid, but the ICP starts use 72 rotations and a
    wider first stage: the 48-grid leaves 10% of rotations more than 48 deg from every start,
    beyond the ~30 deg basin of point-to-point ICP (a deviation from the paper).

    Attributes:
        points: mesh points of the ICP runs.
        icp_iters: ICP iterations per start and stage.
        n_sphere: Hopf grid base points of the ICP starts.
        n_inplane: Hopf grid in-plane angles of those starts.
        icp_scales: ICP correspondence distances of the successive stages, as multiples of
            ``PoseConfig.icp_distance`` (a wide first stage widens the basin of each start).
        silhouette_weight: weight of the silhouette IoU against the depth fit in the score.
    """

    points: int = 1000
    icp_iters: int = 15
    n_sphere: int = 12
    n_inplane: int = 6
    icp_scales: tuple[float, ...] = (5.0, 2.0, 1.0)
    silhouette_weight: float = 1.0


@dataclass(frozen=True)
class RenderCompareConfig:
    """The render-and-compare search round the best geometric hypotheses.

    Attributes:
        candidates: distinct coarse hypotheses expanded by the search (0 turns render-and-compare off).
        step_deg: angle step [deg] of the turns about the ``turn_axes`` tried per candidate.
        colour_fraction: fraction of each candidate's turns, the best by their silhouette
            (``HypothesisRenderer.centred_silhouette``), scored in full (rendered in colour).
        icp: best distinct render-scored turns refined locally (ICP, then rotation and translation
            on the render score).
        final: best of those refined at the final resolution.
        refine: best of the ICP-refined, slid turns searched locally in rotation and translation.
        keep_ratio: a basin scoring below this fraction of the best is not searched locally
            nor refined at the final resolution (it stays a fallback hypothesis) [-].
        search_side: crop side [px] of the coarse stages.
        slide: span [m] of the slide along the target's long axis tried per refined hypothesis.
        flip_ratio: a half turn of the best refined hypothesis is refined too when it scores at least
            this fraction of it.
        final_side: crop side [px] of the final refinement.
        local_pad: margin of the local search's window round the mask (as ``final_pad``; ``None``:
            the whole crop).
        final_pad: margin of the final refinement's window round the mask, as a fraction of the
            mask's larger side (``HypothesisRenderer.set_resolution``; ``None``: the whole crop). Off by
            default: the window's colour rounding (a few levels) can tip a pose into a flipped basin.
        final_steps_deg: rotation steps [deg] of the final refinement.
        final_ratio: a locally refined basin scoring below this fraction of the best is not
            refined at the final resolution (it stays a fallback hypothesis) [-].
        appearance_weight: weight of the grey-level NCC in the render score.
        composite_weight: weight of the composite cue (the hypothesis rendered over ``s0``
            against the edited image) in the render score.
        depth_smoothing_px: width [px] over which the depth model smooths across depth
            discontinuities, as the render score predicts it (``HypothesisRenderer.expected_depth``; 0: off).
        scale_range: sizes [-] of the drawn target relative to its mesh the finalists are fitted over
            (``HypothesisRenderer.fit_scale``; ``(1, 1)``: off).
        scale_steps: scales tried in ``scale_range``.
    """

    candidates: int = 3
    step_deg: float = 30.0
    colour_fraction: float = 0.5
    icp: int = 6
    final: int = 3
    refine: int = 6
    keep_ratio: float = 0.0
    search_side: int = 112
    slide: float = 0.03
    flip_ratio: float = 0.7
    final_side: int = 288
    local_pad: float | None = 0.25
    final_pad: float | None = None
    final_steps_deg: tuple[float, ...] = (4.0, 2.0, 1.0)
    final_ratio: float = 0.85
    appearance_weight: float = 1.0
    composite_weight: float = 2.0
    depth_smoothing_px: float = 3.0
    scale_range: tuple[float, float] = (0.95, 1.05)
    scale_steps: int = 81


@dataclass(frozen=True)
class PoseConfig:
    """Settings of the goal-pose estimator.

    Attributes:
        provider: ``auto`` (``geometric`` hypotheses always, plus, for a textured target, SIFT ones when
            SIFT finds at least ``templates.min_matches`` (first in a spread quarter of the templates, the
            rest rendered only when one of those does); all are ranked by the same depth + silhouette
            score), ``geometric``, ``sift``, ``fpfh``, ``dinov3``.
        top_k: hypotheses refined by ICP and returned.
        icp_distance: ICP correspondence distance [m] (the last stage uses half).
        n_mesh_points: mesh points of the feature poses' second ICP stage.
        dbscan_eps: DBSCAN neighbourhood [m] for the goal cloud.
        dbscan_min_points: DBSCAN core-point count.
        edge_threshold: a pixel whose depth differs from its 3x3 median by more [m] is not lifted.
        processes: processes that share the geometric and render-and-compare searches (``search_pool``);
            ``None``: ``IMENGINE_PERCEPTION_PROCESSES``, else the available cores. The pose does not depend on it.
        templates: the template-matching search.
        geometric: the depth-geometric search.
        render_compare: the render-and-compare search.
    """

    provider: str = "auto"
    top_k: int = 3
    icp_distance: float = 0.01
    n_mesh_points: int = 5000
    dbscan_eps: float = 0.008
    dbscan_min_points: int = 8
    edge_threshold: float = 0.01
    processes: int | None = None
    templates: TemplateConfig = field(default_factory=TemplateConfig)
    geometric: GeometricConfig = field(default_factory=GeometricConfig)
    render_compare: RenderCompareConfig = field(default_factory=RenderCompareConfig)
