"""Physics validation of a perceived goal pose (paper: "Physics validation").

Building the problem is separate from solving it: ``build_goal_validation``
samples local perturbations around the perceived pose and its alternative
hypotheses (each estimate itself included); ``solve_goal_validation`` rejects
candidates that start in collision, rolls the rest out under gravity and
contact for ``seconds`` in parallel with ``mujoco.rollout`` (threads), and
accepts those whose drift stays under the thresholds. The accepted candidate
nearest the estimate wins.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import mujoco
import numpy as np
from mujoco import rollout
from scipy.spatial.transform import Rotation

from ..geometry.se3 import make_T, pose_error, quat_wxyz_from_R, R_from_quat_wxyz
from ..sim.contacts import max_penetration, touching
from ..sim.scene import SimScene

REJECT_REASONS = ("initial_collision", "unstable", "fell_off")


@dataclass(frozen=True)
class GoalValidationSettings:
    """Knobs of goal validation (defaults follow the paper's appendix).

    Attributes:
        n_candidates: candidates in total, the estimates included.
        sigma_translation: std of the translation perturbation [m].
        sigma_rotation_deg: std of the rotation perturbation angle [deg].
        max_initial_penetration: deeper initial contact rejects a candidate [m].
        seconds: simulated settle time [s].
        max_translation_drift: accept threshold [m].
        max_rotation_drift_deg: accept threshold [deg].
        fell_off_drop: a candidate whose height drops more than this fell off [m].
        threads: rollout threads.
        seed: perturbation seed.
    """

    n_candidates: int = 64
    sigma_translation: float = 0.01
    sigma_rotation_deg: float = 5.0
    max_initial_penetration: float = 0.001
    seconds: float = 2.0
    max_translation_drift: float = 0.01
    max_rotation_drift_deg: float = 5.0
    fell_off_drop: float = 0.03
    threads: int = 2
    seed: int = 0


@dataclass
class GoalValidationProblem:
    """Candidates to simulate: ``candidates[i]`` is a ``(4, 4)`` start pose of ``target``."""

    scene: SimScene
    target: str
    estimates: np.ndarray  # (H, 4, 4) the perceived pose and its alternatives
    candidates: np.ndarray  # (N, 4, 4)
    source: np.ndarray  # (N,) index of the estimate a candidate was drawn around
    settings: GoalValidationSettings


@dataclass
class GoalValidationResult:
    """Outcome of goal validation.

    Attributes:
        ok: whether any candidate was accepted.
        T_validated: settled pose ``(4, 4)`` of the chosen candidate (``None`` when none).
        T_start: start pose of the chosen candidate.
        translation_drift: of the chosen candidate [m].
        rotation_drift: of the chosen candidate [deg].
        rejections: counts per reason (``initial_collision``, ``unstable``, ``fell_off``).
        accepted: number of accepted candidates.
        n_candidates: number simulated or rejected.
        chosen: index of the chosen candidate (or -1).
        touching: what the chosen settled target touches.
        seconds: wall time [s]; ``candidates_per_s`` throughput.
    """

    ok: bool
    T_validated: np.ndarray | None
    T_start: np.ndarray | None
    translation_drift: float
    rotation_drift: float
    rejections: dict[str, int]
    accepted: int
    n_candidates: int
    chosen: int
    touching: frozenset[str] = frozenset()
    seconds: float = 0.0
    candidates_per_s: float = 0.0
    per_candidate: dict = field(default_factory=dict)

    @property
    def reason(self) -> str:
        if self.ok:
            return ""
        parts = ", ".join(f"{k}={v}" for k, v in self.rejections.items())
        return f"no candidate survived physics validation ({parts})"


def build_goal_validation(
    scene: SimScene,
    target: str,
    estimates: list[np.ndarray] | np.ndarray,
    settings: GoalValidationSettings = GoalValidationSettings(),
) -> GoalValidationProblem:
    """States the problem: each estimate plus Gaussian perturbations around them (round-robin)."""
    est = np.asarray(estimates, dtype=float).reshape(-1, 4, 4)
    rng = np.random.default_rng(settings.seed)
    n = max(settings.n_candidates, len(est))
    cands, src = [e for e in est], list(range(len(est)))
    i = 0
    while len(cands) < n:
        h = i % len(est)
        i += 1
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = np.radians(rng.normal(0.0, settings.sigma_rotation_deg))
        dR = Rotation.from_rotvec(axis * angle).as_matrix()
        dt = rng.normal(0.0, settings.sigma_translation, size=3)
        T = est[h].copy()
        # Rotate about the object's own origin, then translate in the world.
        T[:3, :3] = dR @ est[h][:3, :3]
        T[:3, 3] = est[h][:3, 3] + dt
        cands.append(T)
        src.append(h)
    return GoalValidationProblem(scene, target, est, np.stack(cands), np.asarray(src), settings)


def _free_qpos_adr(scene: SimScene, name: str) -> int:
    bid = scene.body_id(name)
    return int(scene.model.jnt_qposadr[scene.model.body_jntadr[bid]])


def solve_goal_validation(problem: GoalValidationProblem) -> GoalValidationResult:
    """Rejects initial collisions, rolls out the rest in parallel, accepts low-drift candidates."""
    t0 = time.perf_counter()
    s, sc, st = problem.scene, problem.scene, problem.settings
    m, d = sc.model, sc.data
    qadr = _free_qpos_adr(sc, problem.target)
    n = len(problem.candidates)

    # 1. initial collision
    mujoco.mj_resetData(m, d)
    penetration = np.zeros(n)
    for i, T in enumerate(problem.candidates):
        sc.set_object_pose(problem.target, T)
        penetration[i] = max_penetration(sc, problem.target)
    free = penetration <= st.max_initial_penetration

    # 2. batched settle rollouts from rest
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nstate = mujoco.mj_stateSize(m, spec)
    idx = np.flatnonzero(free)
    end_T = np.full((n, 4, 4), np.nan)
    if len(idx):
        states = np.empty((len(idx), nstate))
        for k, i in enumerate(idx):
            mujoco.mj_resetData(m, d)
            sc.set_object_pose(problem.target, problem.candidates[i])
            mujoco.mj_getState(m, d, states[k], spec)
        nstep = int(round(st.seconds / m.opt.timestep))
        datas = [mujoco.MjData(m) for _ in range(max(1, st.threads))]
        out, _ = rollout.rollout(m, datas, states, nstep=nstep)
        final = out[:, -1, :]
        # FULLPHYSICS state = [time, qpos, qvel, act, ...]
        for k, i in enumerate(idx):
            q = final[k, 1 + qadr: 1 + qadr + 7]
            end_T[i] = make_T(R_from_quat_wxyz(q[3:] / np.linalg.norm(q[3:])), q[:3])

    # 3. classify
    t_drift = np.full(n, np.inf)
    r_drift = np.full(n, np.inf)
    reason = np.array(["initial_collision"] * n, dtype=object)
    for i in idx:
        t_drift[i], r_drift[i] = pose_error(problem.candidates[i], end_T[i])
        drop = problem.candidates[i][2, 3] - end_T[i][2, 3]
        if t_drift[i] < st.max_translation_drift and r_drift[i] < st.max_rotation_drift_deg:
            reason[i] = ""
        elif drop > st.fell_off_drop or not np.all(np.isfinite(end_T[i])):
            reason[i] = "fell_off"
        else:
            reason[i] = "unstable"
    accepted = np.flatnonzero(reason == "")
    rejections = {r: int(np.sum(reason == r)) for r in REJECT_REASONS}
    elapsed = time.perf_counter() - t0
    per = {"penetration": penetration, "translation_drift": t_drift, "rotation_drift": r_drift,
           "reason": reason.tolist(), "source": problem.source}
    if len(accepted) == 0:
        return GoalValidationResult(False, None, None, float("nan"), float("nan"), rejections, 0, n, -1,
                                    seconds=elapsed, candidates_per_s=n / elapsed, per_candidate=per)

    # 4. nearest accepted candidate to the (first) estimate, in σ-normalised pose distance
    ref = problem.estimates[0]
    dist = []
    for i in accepted:
        dt, dr = pose_error(ref, problem.candidates[i])
        dist.append(dt / st.sigma_translation + dr / st.sigma_rotation_deg)
    best = int(accepted[int(np.argmin(dist))])
    mujoco.mj_resetData(m, d)
    sc.set_object_pose(problem.target, end_T[best])
    return GoalValidationResult(
        True, end_T[best], problem.candidates[best].copy(), float(t_drift[best]), float(r_drift[best]),
        rejections, int(len(accepted)), n, best, touching(sc, problem.target),
        seconds=elapsed, candidates_per_s=n / elapsed, per_candidate=per,
    )


def validate_goal(scene: SimScene, target: str, estimates, settings: GoalValidationSettings = GoalValidationSettings()):
    """``build_goal_validation`` then ``solve_goal_validation``."""
    return solve_goal_validation(build_goal_validation(scene, target, estimates, settings))
