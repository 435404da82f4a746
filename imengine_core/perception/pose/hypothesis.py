"""Pose hypotheses: the searches' working record, and the estimator's output."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Hypothesis:
    """A candidate pose inside the searches.

    Attributes:
        T_wo: ``(4, 4)`` object-to-world pose.
        score: the stage's score (higher is better).
        rmse: ICP residual [m] (geometric search).
        fitness: fraction of the visible model points with a goal point within range (geometric search).
        silhouette: silhouette IoU of the pose.
        start: index of the geometric search's start it came from (``-1``: none).
    """

    T_wo: np.ndarray
    score: float
    rmse: float = float("nan")
    fitness: float = float("nan")
    silhouette: float = float("nan")
    start: int = -1


def distinct(hyps: list[Hypothesis], min_deg: float = 20.0, min_dist: float = 0.02) -> list[Hypothesis]:
    """Hypotheses (best first) with pairwise rotation or translation differences above the limits."""
    out: list[Hypothesis] = []
    for h in hyps:
        T = h.T_wo
        if all(np.linalg.norm(T[:3, 3] - o.T_wo[:3, 3]) > min_dist
               or np.degrees(np.arccos(np.clip((np.trace(T[:3, :3].T @ o.T_wo[:3, :3]) - 1) / 2, -1, 1))) > min_deg
               for o in out):
            out.append(h)
    return out


@dataclass(frozen=True)
class PoseHypothesis:
    """A candidate goal pose, as the estimator returns it.

    Attributes:
        T_wo: ``(4, 4)`` object-to-world pose.
        score: ranking score (ICP fitness × template recall for the feature providers; higher is better).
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
