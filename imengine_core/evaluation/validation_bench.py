"""Physics-validation throughput and ceiling on the goal benchmark's scenes.

For each scene the simulated editor depicts its goal; the depicted pose (what a
perfect perception would return, 7-12 mm from the valid goal through the
editor's depiction error) is refined by ``validate_goal``. Reported per scene:
candidates, rounds, wall time, candidates/s, the raw single-``MjData``
``mj_step`` rate of the same scene for comparison, and whether the settled pose
satisfies the relation — the success ceiling that perception errors eat into.

Evaluation side: it reads the sealed record (the depicted pose) by design; no
part of the pipeline does.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from ..geometry.se3 import pose_error
from ..manifest.scene_manifest import Scene
from ..physics.goal_validation import GoalValidationSettings, validate_goal
from ..sealed.record import read_record
from .goal_benchmark import judge, prepare_scene

# The validation settings a scene is benched with unless given others (frozen, so one shared instance).
_DEFAULT_VALIDATION = GoalValidationSettings()


@dataclass
class ValidationBenchRow:
    """One scene: the depicted pose through physics validation.

    Attributes:
        scene: scene id.
        depicted_error_mm / depicted_error_deg: depicted pose vs the valid sampled goal.
        ok: a candidate was accepted; ``relation_ok`` the predicate on its settled pose.
        accepted, candidates, rounds: validation counts; ``rejections`` per reason.
        seconds: validation wall time [s]; ``candidates_per_s`` its throughput.
        first_round_seconds: wall time of the first round of ``n_candidates`` [s].
        mj_step_per_s: raw ``mj_step`` rate of the scene with one ``MjData`` [steps/s].
        steps_per_candidate: simulated steps per candidate (``seconds / timestep``).
    """

    scene: str
    depicted_error_mm: float
    depicted_error_deg: float
    ok: bool
    relation_ok: bool | None
    accepted: int
    candidates: int
    rounds: int
    rejections: dict
    seconds: float
    candidates_per_s: float
    first_round_seconds: float
    mj_step_per_s: float
    steps_per_candidate: int

    def to_dict(self) -> dict:
        return asdict(self)


def mj_step_rate(model: mujoco.MjModel, data: mujoco.MjData, steps: int = 2000) -> float:
    """Raw ``mj_step`` rate [steps/s] from the current state (restored afterwards)."""
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state, spec)
    t = time.perf_counter()
    mujoco.mj_step(model, data, nstep=steps)
    rate = steps / (time.perf_counter() - t)
    mujoco.mj_setState(model, data, state, spec)
    return rate


def bench_scene(scene: Scene, settings: GoalValidationSettings = _DEFAULT_VALIDATION,
                cache_dir: str | None = None) -> ValidationBenchRow:
    """Depicts the scene's goal, validates the depicted pose, times it against raw stepping."""
    from ..backends import make_editor
    from ..edit.prompts import goal_prompt
    from ..sim.render import SceneRenderer
    from ..sim.view import objects_aabb, select_view

    ctx = prepare_scene(scene, cache_dir=cache_dir)
    with SceneRenderer(ctx.sim) as r:
        s0 = r.render(select_view(objects_aabb(ctx.layout)))
    with tempfile.TemporaryDirectory(prefix="imengine-valbench-") as d:
        make_editor(layout=ctx.layout, relation=scene.relation, record_dir=d).edit(
            s0, goal_prompt(scene.description), np.random.default_rng(scene.seed))
        rec = read_record(d)
    m, dat = ctx.sim.model, ctx.sim.data
    mujoco.mj_resetData(m, dat)
    res = validate_goal(ctx.sim, "target", [rec.T_wo_depicted], settings)
    ok, rel_ok, _ = judge(ctx, res)
    first = res.seconds * min(1.0, settings.n_candidates / max(res.n_candidates, 1))
    mujoco.mj_resetData(m, dat)
    ctx.sim.set_object_pose("target", rec.T_wo_goal)
    rate = mj_step_rate(m, dat)
    dt, dr = pose_error(rec.T_wo_goal, rec.T_wo_depicted)
    return ValidationBenchRow(
        scene.id, round(dt * 1000.0, 2), round(dr, 2), bool(res.ok), rel_ok, res.accepted, res.n_candidates,
        res.rounds, res.rejections, round(res.seconds, 3), round(res.candidates_per_s, 1), round(first, 3),
        round(rate, 0), int(round(settings.seconds / m.opt.timestep)),
    )
