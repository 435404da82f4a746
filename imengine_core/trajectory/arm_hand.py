"""xArm7 with the ShadowHand mounted: arm-hand grasp rollouts (grasp synthesis, stage (d)).

A validated grasp of the floating hand (wrist/palm pose ``T_wr``, joints ``q_pre`` and
``q_post``, ``physics.grasp_search``) becomes an executed arm-hand trajectory:

1. Scene (``arm_hand_scene``): the object on the table, the xArm7 at a base pose behind the
   forearm (``base_placement.candidate_bases``), the ShadowHand at its flange.
2. Approach (``hand_approach.plan_hand_approach``): the back-off direction, stand-off distance
   and finger pre-shape are chosen by kinematic sweeps of the floating hand, so that neither
   the translation to the pre-grasp nor the fingers' move to ``q_pre`` touches the object
   (the validated hand sits within millimetres of it, fingers wrapped round a handle).
3. Plan (``arm_hand_plan``): chain-seeded mink IK of the palm frame home -> stand-off ->
   pre-grasp -> lift under joint and collision limits. The timed joint path up to the
   pre-grasp is swept kinematically against the object (``approach_penetration``): a plan whose
   joints cut through it between two waypoints is dropped before it is replayed.
4. Timing (``arm_hand_timing``): Ruckig, rest to rest per waypoint up to the pre-grasp, the lift
   as one smooth motion.
5. Replay (``arm_hand_replay``) in MuJoCo: the object's lift height, and whether the approach
   disturbed it before the fingers closed.

``plan_arm_hand_grasp`` tries base placements, and on each the clear approaches best first,
until one plans and lifts. Deliberate difference from the paper: the approach is chosen by these
sweeps and falls back to another approach or base placement, not to cuRobo, when the IK fails or
the object is disturbed (cuRobo needs a CUDA GPU).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..assets.asset import Asset
from ..errors import ImEngineError
from ..robots.shadow_hand import ShadowHand, load_shadow_hand
from ..robots.xarm7 import RobotModel, load_xarm7
from ..sim.scene import Table
from .arm_hand_plan import ArmHandPlan, HandGrasp, plan_arm_hand
from .arm_hand_replay import ArmHandReplay, replay_arm_hand
from .arm_hand_scene import T_FLANGE_ROOT, build_arm_hand_scene
from .arm_hand_settings import ArmHandSettings
from .arm_hand_timing import approach_penetration, time_plan
from .base_placement import candidate_bases
from .hand_approach import HandApproach, HandClearance, plan_hand_approach
from .timing import TimedTrajectory

_DEFAULT_SETTINGS = ArmHandSettings()  # frozen: one instance serves every call


@dataclass
class ArmHandResult:
    """Outcome of ``plan_arm_hand_grasp``.

    Attributes:
        ok: a base placement planned, and its replay lifted the object ``>= lift_min`` without
            disturbing it before the close.
        failed_step: ``bases``, ``ik``, ``disturbed`` or ``lift`` (of the last base tried) when not ok.
        reason: why not, else ``""``.
        lift_height: object rise of the returned replay [m] (0 without one).
        disturbed: the returned replay's approach moved the object before the close.
        T_wb: ``(4, 4)`` the base placement of the returned plan (``None`` if none planned).
        plan, trajectory, replay: the returned attempt's plan, Ruckig trajectory and replay
            (the episode's arrays); ``None`` where not reached.
        approach: the returned attempt's approach (``None``: the fixed palm-normal one).
        bases_tried: base placements tried.
        attempts: one line per base and approach tried (what happened).
        seconds: wall time per step, summed over the bases [s].
    """

    ok: bool
    failed_step: str | None
    reason: str
    lift_height: float
    disturbed: bool
    T_wb: np.ndarray | None
    plan: ArmHandPlan | None
    trajectory: TimedTrajectory | None
    replay: ArmHandReplay | None
    bases_tried: int
    approach: HandApproach | None = None
    attempts: list[str] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)


def plan_arm_hand_grasp(asset: Asset, T_wo: np.ndarray, grasp, settings: ArmHandSettings = _DEFAULT_SETTINGS,
                        robot: RobotModel | None = None, hand: ShadowHand | None = None,
                        bases: list[np.ndarray] | None = None) -> ArmHandResult:
    """Plans, times and replays the xArm7 + ShadowHand executing ``grasp`` of ``asset`` at ``T_wo``.

    Args:
        asset: the object; T_wo: ``(4, 4)`` its pose (resting on the table).
        grasp: a ``HandGrasp`` or anything with ``T_wr``, ``q_pre``, ``q_post`` (a search ``Rollout``).
        settings: knobs.
        robot, hand: models (loaded when not given).
        bases: base poses to try (default ``candidate_bases``, at most ``max_bases``).

    Returns:
        ``ArmHandResult``; a failure is data (``failed_step``, ``reason``), not an exception.
    """
    st = settings
    g = grasp if isinstance(grasp, HandGrasp) else HandGrasp.from_rollout(grasp)
    hand = load_shadow_hand() if hand is None else hand
    robot = load_xarm7() if robot is None else robot
    if g.T_wr.shape != (4, 4) or g.q_pre.shape != (hand.nq,) or g.q_post.shape != (hand.nq,):
        raise ImEngineError(f"grasp: T_wr must be (4, 4) and q_pre, q_post ({hand.nq},), got "
                            f"{g.T_wr.shape}, {g.q_pre.shape}, {g.q_post.shape}")
    T_wo = np.asarray(T_wo, float)
    T_flange_r = T_FLANGE_ROOT @ hand.T_root_r
    if bases is None:
        bases = candidate_bases(g, T_flange_r, Table(), st, keep_out=T_wo[:3, 3])[:st.max_bases]
    secs = {"build": 0.0, "approach": 0.0, "ik": 0.0, "timing": 0.0, "replay": 0.0}
    attempts: list[str] = []
    last = ArmHandResult(False, "bases", "no base placement behind the grasp fits on the table", 0.0, False, None,
                         None, None, None, 0)
    approaches: Sequence[HandApproach | None] = [None]
    if st.plan_approach and bases:
        t0 = time.perf_counter()
        ranked = plan_hand_approach(HandClearance(hand, asset, T_wo, st.approach.detect), g.T_wr, g.q_pre,
                                    st.approach)
        # The clear ones, best first; when none is clear, the one that comes closest to it.
        approaches = [a for a in ranked if a.clear][:max(1, st.max_approaches)] or ranked[:1]
        secs["approach"] += time.perf_counter() - t0
    done, n_bases = False, 0
    for i, T_wb in enumerate(bases):
        n_bases = i + 1
        t0 = time.perf_counter()
        sc = build_arm_hand_scene(asset, T_wo, T_wb, robot, hand, servo_scale=st.servo_scale)
        secs["build"] += time.perf_counter() - t0
        for app in approaches:
            tag = f"base {i}" + ("" if app is None else f" ({app.label}{'' if app.clear else ', not clear'})")
            t1 = time.perf_counter()
            plan = plan_arm_hand(sc, g, st, approach=app)
            t2 = time.perf_counter()
            secs["ik"] += t2 - t1
            if not plan.ok:
                attempts.append(f"{tag}: {plan.reason}")
                last = ArmHandResult(False, "ik", plan.reason, 0.0, False, T_wb, plan, None, None, i + 1, app)
                continue
            traj = time_plan(sc, plan, st)
            pen, t_pen = approach_penetration(sc, plan, traj, T_wo)
            if pen > st.path_penetration_tol:
                reason = f"the timed path passes {pen * 1e3:.1f} mm into the object at t = {t_pen:.2f} s"
                attempts.append(f"{tag}: {reason}")
                last = ArmHandResult(False, "ik", reason, 0.0, False, T_wb, plan, traj, None, i + 1, app)
                secs["timing"] += time.perf_counter() - t2
                continue
            t3 = time.perf_counter()
            rep = replay_arm_hand(sc, plan, traj, g, T_wo, st)
            secs["timing"] += t3 - t2
            secs["replay"] += time.perf_counter() - t3
            if rep.disturbed:
                step = "disturbed"
                reason = (f"the approach moved the object {rep.disturbance_m * 1e3:.1f} mm / "
                          f"{rep.disturbance_deg:.1f} deg before the close")
            elif rep.lift_height < st.lift_min:
                step, reason = "lift", f"object lifted {rep.lift_height:.3f} m < {st.lift_min} m"
            else:
                step, reason = None, ""
            attempts.append(f"{tag}: {reason or f'lifted {rep.lift_height:.3f} m'}")
            last = ArmHandResult(step is None, step, reason, rep.lift_height, rep.disturbed, T_wb, plan, traj, rep,
                                 i + 1, app)
            if step is None:
                done = True
                break
        if done:
            break
    last.attempts, last.seconds = attempts, {k: round(v, 3) for k, v in secs.items()}
    last.bases_tried = n_bases
    return last
