"""The grasp search's plain data: its settings, what it stays close to, one rollout, its outcome.

Shared by the simulator (``grasp_sim``), the search's start (``pregrasp``) and the search
(``grasp_search``). Contacts name their finger: 0 thumb .. 4 little, ``PALM`` palm, wrist or forearm.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry.camera import Camera
from ..robots.retarget import RetargetResult

KEY_FINGERS = (0, 1, 2)  # thumb, index, middle
THUMB = 0
PALM = 5  # finger id of palm / wrist / forearm contacts


@dataclass(frozen=True)
class GraspSearchConfig:
    """Search and rollout settings (times [s], lengths [m], angles [rad])."""

    n_envs: int = 24
    n_iters: int = 6
    n_elite: int = 6
    sigma_pos: float = 0.01
    sigma_rot: float = 0.08
    sigma_q: float = 0.08
    sigma_dq: float = 0.1
    anneal: float = 0.8
    dq0: float = 0.35
    pre_gap: float = 0.012
    seek_rate: float = 3.0
    pre_open: float = 0.15
    seek_max: float = 1.2
    squeeze_depth: float = 0.015
    squeeze_min: float = 0.003
    close_s: float = 0.4
    hold_s: float = 0.15
    lift_height: float = 0.2
    n_waypoints: int = 10
    waypoint_s: float = 0.06
    lift_min: float = 0.15
    held_speed: float = 0.05
    contact_dist: float = 0.002
    penetration_tol: float = 0.002
    lambda_per: float = 0.5
    w_c: float = 0.20
    tip_weights: tuple = (3.0, 3.0, 1.0, 1.0, 1.0)
    collision_shrink_above: float = 0.75
    shrink_min: float = 0.125
    n_threads: int = 2
    chunk: int = 10
    # The initial mean's wrist solve also closes the fingers onto their contacts (not in the
    # paper); the closed fingertips' weights put the thumb first: the ShadowHand's thumb has the
    # least reach, and the key-finger filter needs it touching.
    reach_aware: bool = True
    close_tip_weights: tuple = (100.0, 10.0, 10.0, 1.0, 1.0)


@dataclass(frozen=True)
class GraspTarget:
    """What the search should stay close to (all world frame).

    Attributes:
        retarget: the retargeted wrist pose and joints.
        human_tips_w: ``(5, 3)`` human fingertips [m], thumb..little.
        contacts_w: optional ``(5, 3)`` predicted fingertip contact points [m].
        contact_normals_w: optional ``(5, 3)`` outward unit surface normals at ``contacts_w``;
            with them the search starts from fingertip-targeted pre-grasp and closing joints
            (``initial_mean``).
        camera: optional camera for ``r_2D``.
        tips_2d: optional ``(5, 2)`` 2D fingertip keypoints [px] for ``r_2D``.
    """

    retarget: RetargetResult
    human_tips_w: np.ndarray
    contacts_w: np.ndarray | None = None
    contact_normals_w: np.ndarray | None = None
    camera: Camera | None = None
    tips_2d: np.ndarray | None = None


@dataclass
class Rollout:
    """One evaluated candidate.

    Attributes:
        x: the (clipped) candidate vector.
        T_wr: wrist pose of the candidate; q_pre, q_post: joints [rad] (``q_post``: the servo
            targets the guarded closing ended at, ``q_pre + Δq`` where no fingertip had to seek).
        C, L, K: collision-free, lifted, key-fingertip contact.
        z_lift: object rise [m] at the end of the lift.
        reward: ``R(x)``; terms: its parts.
        tip_touch: ``(5,)`` fingertip touches object; tip_dist: ``(5,)`` ``d_f`` [m] (inf if not).
        contact_points_o: ``(N, 3)`` hand-object contact points in the object frame [m]
            at the end of the lift; contact_finger: ``(N,)`` finger 0..4 or 5 (palm).
        tip_points_o: ``(5, 3)`` fingertip positions in the object frame at the end [m].
    """

    x: np.ndarray
    T_wr: np.ndarray
    q_pre: np.ndarray
    q_post: np.ndarray
    C: bool
    L: bool
    K: bool
    z_lift: float
    reward: float
    terms: dict
    tip_touch: np.ndarray
    tip_dist: np.ndarray
    contact_points_o: np.ndarray
    contact_finger: np.ndarray
    tip_points_o: np.ndarray

    @property
    def banked(self) -> bool:
        return bool(self.C and self.L and self.K)


@dataclass
class GraspSearchResult:
    """Outcome of a search: best banked grasp (or None) and counts."""

    best: Rollout | None
    banked: list[Rollout]
    n_candidates: int
    n_collision: int
    n_lift: int
    n_lift_without_contacts: int
    candidates_per_s: float
    mean_rewards: list[float] = field(default_factory=list)
