"""Goal-pose estimation from the edited image (FoundPose-style template matching + ICP).

Pipeline (paper, appendix "Goal-pose estimation"):

1. Templates (``templates``): the target mesh under the 48 rotations of the stratified Hopf grid,
   rendered with the goal image's focal length at the target's observed distance
   (a layout holding only the target; the table is moved beyond the far plane),
   each with its known ``T_co``.
2. Correspondences (``correspondence``) between each template and the goal crop from a provider:
   ``sift`` (OpenCV SIFT + Lowe ratio test), ``fpfh`` (Open3D FPFH on template and
   goal clouds + feature RANSAC) or ``dinov3`` (dense ViT features).
3. Lifting: template pixels through the template depth into the object frame
   ``A_i = T_co⁻¹ a_c``, goal pixels through the aligned depth into the world
   ``B_i = T_wc b_c``; only depth-consistent pairs are kept (off depth edges, and
   inside a Kabsch-RANSAC consensus).
4. Kabsch per template (``registration``); templates scored by correspondence recall and RMS residual.
5. The goal cloud (``cloud``: the mask through the aligned depth) is cleaned with DBSCAN;
   two-stage ICP (Open3D ``registration_icp``): the matched template points, then
   5000 points sampled on the mesh. The top hypotheses are kept, not only the best.

The default provider, ``auto``, adds a depth-geometric search (``geometric``: ICP from a grid of
rotations, the feature poses as extra starts) and a render-and-compare search round its best
hypotheses (``render_compare``). ``estimate_pose`` (``estimate``) is the entry point.
"""

from .config import GeometricConfig, PoseConfig, RenderCompareConfig, TemplateConfig
from .correspondence import (
    CorrespondenceProvider,
    DinoProvider,
    GoalView,
    SiftProvider,
    fpfh_pairs,
)
from .estimate import estimate_pose
from .geometric import geometric_hypotheses, silhouette_iou
from .hypothesis import Hypothesis, PoseHypothesis, PoseResult
from .render_compare import render_compare_search
from .render_refine import BatchScorer, HypothesisRenderer
from .render_score import RenderScore
from .state import PoseSearchInputs, PoseSearchState
from .templates import Template, TemplateRenderer, render_templates
from .turns import principal_axes, turn_axes

__all__ = [
    "BatchScorer",
    "CorrespondenceProvider",
    "DinoProvider",
    "GeometricConfig",
    "GoalView",
    "Hypothesis",
    "HypothesisRenderer",
    "PoseConfig",
    "PoseHypothesis",
    "PoseResult",
    "PoseSearchInputs",
    "PoseSearchState",
    "RenderCompareConfig",
    "RenderScore",
    "SiftProvider",
    "Template",
    "TemplateConfig",
    "TemplateRenderer",
    "estimate_pose",
    "fpfh_pairs",
    "geometric_hypotheses",
    "principal_axes",
    "render_compare_search",
    "render_templates",
    "silhouette_iou",
    "turn_axes",
]
