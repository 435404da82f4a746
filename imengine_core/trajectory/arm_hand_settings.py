"""Knobs of the arm-hand grasp rollout (xArm7 with the ShadowHand): plan, IK, timing and replay."""

from __future__ import annotations

from dataclasses import dataclass

from .hand_approach import ApproachSettings
from .ik import IKSettings

# Stiffness factor of the arm's position servos in the arm-hand scene (damping scaled by its square
# root). Deliberate change to the robot model's gains, which are sized for the light gripper: with the
# ShadowHand squeezing an object 0.3 m past the flange they let the palm yield during the close, and the
# object slips out in the lift, where stiffer servos lift it like the floating hand.
ARM_SERVO_SCALE = 20.0


@dataclass(frozen=True)
class ArmHandSettings:
    """Plan, timing and replay knobs (lengths [m], angles [deg] unless noted, times [s]).

    Attributes:
        standoff: stand-off distance back along the palm normal before the final approach.
        hover: height above the stand-off of the via pose tried when the straight path to it stalls.
        free_step, free_step_rot_deg: waypoint spacing from home to the stand-off.
        step, step_rot_deg: waypoint spacing of the final approach.
        lift: straight lift height; lift_waypoints: its number of waypoints.
        pos_tol, rot_tol_deg: IK tolerance of the pre-grasp and lift waypoints (twice that on the approach).
        free_pos_tol, free_rot_tol_deg: IK tolerance of the waypoints before the stand-off.
        ik: the IK loop (it aims for the tighter of its own tolerances and each waypoint's, and accepts the
            waypoint's).
        max_step: [rad] largest arm joint change per IK iteration.
        arm_min_distance: closest allowed distance between arm links and table/object (on the final
            approach and the lift: arm links and object).
        arm_table_min_distance: closest allowed distance of arm links and forearm to the table on the
            final approach and the lift.
        hand_min_distance: closest allowed distance between hand and table/object before the stand-off.
        detection_distance: distance at which the collision limits become active.
        speed: fraction of the arm's velocity, acceleration and jerk limits used by Ruckig.
        lift_speed: the same for the lift (the floating-hand validation lifts 0.2 m in 0.6 s; a grasp
            that holds that long may slip in a slower lift).
        dt: trajectory sampling period.
        preshape_open: [rad] the fingers' opening against their closing direction while approaching.
        preshape_s: time to go from the approach pre-shape to ``q_pre`` at the pre-grasp.
        close_s: time of the ramp ``q_pre -> q_post``; hold_s: hold before lifting.
        final_hold_s: hold at the top of the lift before the lift is measured.
        lift_min: the lift threshold.
        disturb_pos_tol, disturb_rot_tol_deg: object motion by the start of the close that counts as
            disturbed.
        base_distances: horizontal distances of candidate bases behind the flange.
        base_yaws_deg: turns of the base direction about the flange (0 first).
        max_bases: base placements tried.
        servo_scale: stiffness factor of the arm's position servos (``ARM_SERVO_SCALE``).
        path_penetration_tol: deepest arm/hand penetration into the object along the timed path
            to the pre-grasp (kinematics, ``approach_penetration``) before a plan is dropped unreplayed
            (the approach waypoints are solved to 4 mm, so the swept straight line can graze by a
            millimetre or two without disturbing the object; the replay still judges it).
        plan_approach: choose the approach direction and finger pre-shape by kinematic sweeps
            (``hand_approach``); off: straight in along the palm normal with every finger opened by
            ``preshape_open``.
        max_approaches: approaches tried per base placement (the clear ones, best first).
        approach: knobs of the sweeps (they choose the stand-off distance; ``standoff`` is the one
            without them).
    """

    standoff: float = 0.12
    hover: float = 0.15
    free_step: float = 0.04
    free_step_rot_deg: float = 10.0
    step: float = 0.01
    step_rot_deg: float = 3.0
    lift: float = 0.2
    lift_waypoints: int = 10
    pos_tol: float = 2e-3
    rot_tol_deg: float = 2.0
    free_pos_tol: float = 0.02
    free_rot_tol_deg: float = 10.0
    ik: IKSettings = IKSettings(pos_tol=1e-3, rot_tol_deg=0.5, max_iters=300, dt=0.2, floor_call_tol=False,
                                zero_frozen=False, iterations_in_reason=False)
    max_step: float = 0.03
    arm_min_distance: float = 0.01
    arm_table_min_distance: float = 0.003
    hand_min_distance: float = 0.005
    detection_distance: float = 0.05
    speed: float = 0.5
    lift_speed: float = 1.0
    dt: float = 0.02
    preshape_open: float = 0.3
    preshape_s: float = 0.3
    close_s: float = 0.4
    hold_s: float = 0.3
    final_hold_s: float = 0.5
    lift_min: float = 0.15
    disturb_pos_tol: float = 0.005
    disturb_rot_tol_deg: float = 5.0
    base_distances: tuple = (0.3, 0.4, 0.2)
    base_yaws_deg: tuple = (0.0, 30.0, -30.0)
    max_bases: int = 4
    servo_scale: float = ARM_SERVO_SCALE
    path_penetration_tol: float = 0.0025
    plan_approach: bool = True
    max_approaches: int = 3
    approach: ApproachSettings = ApproachSettings()
