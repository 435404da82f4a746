"""Knobs of stage (d), goal trajectories: escape, insertion MPC, grasps and bases, arm plan, timing, replay."""

from __future__ import annotations

from dataclasses import dataclass, field

from .arm_plan import PlanSettings
from .escape import EscapeSettings
from .insertion import InsertionSettings
from .replay import ReplaySettings


@dataclass(frozen=True)
class GoalTrajectorySettings:
    """Knobs of stage (d).

    Attributes:
        escape: escape MPC settings.
        insertion: forward MPC settings.
        plan: pick-and-place geometry and IK.
        replay: replay settings.
        speed: fraction of the arm's velocity and acceleration limits used.
        grasp_dwell: time the arm waits while the gripper closes or opens [s].
        settle_dwell: time the arm waits at the grasp (and at the goal) before the gripper closes (opens)
            [s]: the position servos still lag a few mm on arrival, and jaws closing then shove the object
            that far in the hand, enough to miss a branch at the goal.
        dt: trajectory sampling period [s].
        max_grasps: grasp candidates tried, best first.
        max_bases: base placements tried per grasp (``grasp_base_poses`` order).
        spare_bases: further placements that stand in for those whose home posture collides.
        ik_without_collision_avoidance: when the IK with the collision limit fails for a grasp, plan
            it again without the limit and let the replay judge.
        escape_clearances: escape path clearances tried in turn (``escape_and_insert``) [m].
        escape_seeds: escape sampling seeds tried in turn, each with every clearance.
        replan_in_hand: when a replay fails after a grasp, re-plan the carry, insertion and release for the
            in-hand pose measured after the lift (``arm_attempts.in_hand_pose``) and replay again.
        replan_pos_tol: re-plan only when the in-hand pose differs from the planned grasp by more than
            this [m] ...
        replan_rot_tol_deg: ... or this [deg].
        held_gripper_escape: when the collision-avoiding IK cannot follow the insertion path with a grasp,
            plan the escape again with that grasp's gripper held on the object (``held_gripper_path``) and
            follow that path instead.
        held_direction_weight: reward per metre that path moves away from the anchor (``EscapeSettings.w_direction``).
        escape_directions: world directions (unit vectors) the escape is drawn towards, each at every clearance
            with the first seed, when no undirected try clears the anchor. A loop threaded on a bar must leave
            by the bar's free end, which an undirected search, pushing the loop against the post, need not
            find.
        escape_direction_weight: reward per metre along such a direction (``EscapeSettings.w_direction``).
        hopeless_path_depth: when the gripper proxy of every grasp gets deeper than this [m] into the anchor
            along the object's insertion path (``path_anchor_clearance``) and no path of object and gripper
            together (``held_gripper_path``) exists for the least deep one, the arm plan fails at once (step
            ``grasp``) instead of trying every grasp and base; ``None`` turns the check off. The default lies
            between the depths of the least deep grasps of scenes that succeed and of those that cannot.
        symmetric_roll: for a target with a rotational symmetry axis (annotations ``symmetry_axis``), when the
            arm fails on the validated goal, plan again for the goal turned about that axis so that the side
            that is up at the start is up at the goal (``symmetric_goal_roll``, checked by ``rolled_goal``).
        min_roll_deg: ... only when that turn is at least this large [deg].
        roll_settle: simulated time the turned goal must rest within the replay's tolerances [s].
    """

    escape: EscapeSettings = field(default_factory=EscapeSettings)
    insertion: InsertionSettings = field(default_factory=InsertionSettings)
    plan: PlanSettings = field(default_factory=PlanSettings)
    replay: ReplaySettings = field(default_factory=ReplaySettings)
    speed: float = 0.5
    grasp_dwell: float = 0.6
    settle_dwell: float = 0.4
    dt: float = 0.02
    max_grasps: int = 6
    max_bases: int = 2
    spare_bases: int = 4
    ik_without_collision_avoidance: bool = True
    replan_in_hand: bool = True
    escape_clearances: tuple = (0.002, 0.0)
    escape_seeds: tuple = (0, 1)
    replan_pos_tol: float = 0.001
    replan_rot_tol_deg: float = 1.0
    held_gripper_escape: bool = True
    held_direction_weight: float = 1.0
    escape_directions: tuple = ((1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, 1.0))
    escape_direction_weight: float = 1.0
    hopeless_path_depth: float | None = 0.01
    symmetric_roll: bool = True
    min_roll_deg: float = 30.0
    roll_settle: float = 2.0
