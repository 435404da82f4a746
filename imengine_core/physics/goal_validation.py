"""Physics validation of a perceived goal pose (paper: "Physics validation").

Building the problem is separate from solving it: ``build_goal_validation``
samples local perturbations around the perceived pose and its alternative
hypotheses (each estimate itself included); ``solve_goal_validation`` rejects
candidates that start in collision, rolls the rest out under gravity and
contact for ``seconds`` in parallel with ``mujoco.rollout`` (threads), and
accepts those whose drift stays under the thresholds. The accepted candidate
nearest the estimate wins.

Deliberate extension of the paper's single round of local sampling: when no
candidate of a round drawn around the primary hypothesis is accepted,
``refine_rounds`` further rounds sample around the round's best candidates of
the primary (least over a threshold: shallowest initial penetration, smallest
drift) with the spread shrunk by 0.7 each round; accepted alternatives (e.g. a
symmetric flip) are the fallback, not a reason to stop. An edit that
depicts the target a few millimetres off a tight rack slot (the editor's
depiction error alone is σ = 5 mm per axis) otherwise starts in collision in
all 64 candidates, although a valid pose lies within a centimetre.

A second extension, also in the refinement rounds only (the first round is the
paper's): a candidate that starts at most ``depenetrate_max`` deep in contact is
first pushed out by the contact forces (``depenetrate``: gravity off, the target
heavily damped) and judged from where it comes to rest. Random perturbations rarely
hit the narrow collision-free set of a tight fit (a test tube a few millimetres off
its hole and tilted by the depiction error), which the contacts themselves point to.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np
from mujoco import rollout
from scipy.spatial.transform import Rotation

from ..geometry.se3 import R_from_quat_wxyz, make_T, pose_error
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
        refine_rounds: further sampling rounds when a round accepts nothing (0: the paper's single round).
        refine_elites: candidates of a round the next round samples around.
        refine_shrink: factor on both spreads from one round to the next.
        depenetrate_max: in refinement rounds, candidates starting at most this deep in contact [m] are
            first pushed out by the contact forces (``depenetrate``); 0 switches it off.
        depenetrate_seconds: simulated time of the push-out [s].
        depenetrate_damping: the push-out's damping rate on the target [1/s] (velocity decays as ``exp(-rate·t)``).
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
    refine_rounds: int = 3
    refine_elites: int = 4
    refine_shrink: float = 0.7
    depenetrate_max: float = 0.005
    depenetrate_seconds: float = 0.15
    depenetrate_damping: float = 60.0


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
        rejections: counts per reason (``initial_collision``, ``unstable``, ``fell_off``), all rounds.
        accepted: number of accepted candidates.
        n_candidates: number simulated or rejected, all rounds.
        chosen: index of the chosen candidate (or -1) in ``per_candidate`` (all rounds, in order).
        rounds: sampling rounds run (1 when the first round accepted a candidate).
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
    rounds: int = 1

    @property
    def reason(self) -> str:
        if self.ok:
            return ""
        parts = ", ".join(f"{k}={v}" for k, v in self.rejections.items())
        return f"no candidate survived physics validation ({parts})"


def _perturb(centres: np.ndarray, n: int, sigma_t: float, sigma_r_deg: float,
             rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` Gaussian perturbations of ``centres`` ``(H, 4, 4)``, round-robin; returns poses and centre index."""
    out, src = np.empty((n, 4, 4)), np.arange(n) % len(centres)
    for k in range(n):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = np.radians(rng.normal(0.0, sigma_r_deg))
        dR = Rotation.from_rotvec(axis * angle).as_matrix()
        T = centres[src[k]].copy()
        # Rotate about the object's own origin, then translate in the world.
        T[:3, :3] = dR @ T[:3, :3]
        T[:3, 3] += rng.normal(0.0, sigma_t, size=3)
        out[k] = T
    return out, src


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
    pert, src = _perturb(est, n - len(est), settings.sigma_translation, settings.sigma_rotation_deg, rng)
    cands = np.concatenate([est, pert]) if len(pert) else est.copy()
    return GoalValidationProblem(scene, target, est, cands,
                                 np.concatenate([np.arange(len(est)), src]).astype(int), settings)


def _free_qpos_adr(scene: SimScene, name: str) -> int:
    bid = scene.body_id(name)
    return int(scene.model.jnt_qposadr[scene.model.body_jntadr[bid]])


@dataclass
class _Round:
    """Per-candidate outcome of one batch."""

    penetration: np.ndarray  # (n,) [m]
    end_T: np.ndarray  # (n, 4, 4) settled poses (NaN where not simulated)
    t_drift: np.ndarray  # (n,) [m] (inf where not simulated)
    r_drift: np.ndarray  # (n,) [deg]
    reason: np.ndarray  # (n,) "" when accepted
    pushed_out: np.ndarray  # (n,) bool: the start pose is the push-out of a shallow contact

    def cost(self, st: GoalValidationSettings) -> np.ndarray:
        """How far over its threshold each candidate is (<= 1: accepted); colliding ones by depth."""
        sim = np.isfinite(self.t_drift)
        over = np.where(sim, np.maximum(self.t_drift / st.max_translation_drift,
                                        self.r_drift / st.max_rotation_drift_deg),
                        self.penetration / max(st.max_initial_penetration, 1e-6))
        return np.where(np.isfinite(over), over, np.inf)


def _poses_from_states(final: np.ndarray, qadr: int) -> np.ndarray:
    """``(n, 4, 4)`` poses of a free body from ``mjSTATE_FULLPHYSICS`` states ``(n, nstate)``."""
    out = np.empty((len(final), 4, 4))
    for k, x in enumerate(final):
        # FULLPHYSICS state = [time, qpos, qvel, act, ...]
        q = x[1 + qadr: 1 + qadr + 7]
        out[k] = make_T(R_from_quat_wxyz(q[3:] / np.linalg.norm(q[3:])), q[:3])
    return out


def _start_states(sc: SimScene, target: str, poses: np.ndarray) -> np.ndarray:
    """``(n, nstate)`` full-physics start states with the target at ``poses``, at rest."""
    m, d = sc.model, sc.data
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    states = np.empty((len(poses), mujoco.mj_stateSize(m, spec)))
    for k, T in enumerate(poses):
        mujoco.mj_resetData(m, d)
        sc.set_object_pose(target, T)
        mujoco.mj_getState(m, d, states[k], spec)
    return states


def depenetrate(sc: SimScene, target: str, poses: np.ndarray, st: GoalValidationSettings) -> np.ndarray:
    """Pushes slightly penetrating start poses out of contact; returns the new poses ``(n, 4, 4)``.

    The contact forces themselves do it: a batched rollout of ``depenetrate_seconds`` in a copy
    of the model without gravity, with the target's free joint damped at ``depenetrate_damping``
    (implicit integration), so the target creeps out along the contact normals, translating and
    turning as the contacts dictate, and comes to rest instead of being ejected.
    """
    m = copy.copy(sc.model)
    m.opt.gravity[:] = 0.0
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    bid = sc.body_id(target)
    dof = int(m.jnt_dofadr[m.body_jntadr[bid]])
    rate = st.depenetrate_damping
    m.dof_damping[dof: dof + 3] = rate * float(m.body_mass[bid])
    m.dof_damping[dof + 3: dof + 6] = rate * float(np.max(m.body_inertia[bid]))
    nstep = max(1, round(st.depenetrate_seconds / m.opt.timestep))
    datas = [mujoco.MjData(m) for _ in range(max(1, st.threads))]
    out, _ = rollout.rollout(m, datas, _start_states(sc, target, poses), nstep=nstep)
    return _poses_from_states(out[:, -1, :], _free_qpos_adr(sc, target))


def _simulate(sc: SimScene, target: str, candidates: np.ndarray, st: GoalValidationSettings,
              push_out: bool = False) -> _Round:
    """Initial-collision check (with ``push_out``: after ``depenetrate``), then the batched settle rollouts.

    ``candidates`` is updated in place where a candidate was pushed out of contact.
    """
    m, d = sc.model, sc.data
    qadr = _free_qpos_adr(sc, target)
    n = len(candidates)
    mujoco.mj_resetData(m, d)
    penetration = np.zeros(n)
    for j, T in enumerate(candidates):
        sc.set_object_pose(target, T)
        penetration[j] = max_penetration(sc, target)
    shallow = np.flatnonzero((penetration > st.max_initial_penetration) & (penetration <= st.depenetrate_max))
    pushed = np.zeros(n, bool)
    if push_out and len(shallow):
        moved = depenetrate(sc, target, candidates[shallow], st)
        for k, i in enumerate(shallow):
            dt, dr = pose_error(candidates[i], moved[k])
            sc.set_object_pose(target, moved[k])
            pen = max_penetration(sc, target)
            # A push-out is a local correction: no larger than the depth it resolves allows.
            if pen <= st.max_initial_penetration and dt <= 2 * st.depenetrate_max + 1e-9 \
                    and dr <= st.max_rotation_drift_deg:
                candidates[i], penetration[i], pushed[i] = moved[k], pen, True
        mujoco.mj_resetData(m, d)
    idx = np.flatnonzero(penetration <= st.max_initial_penetration)

    end_T = np.full((n, 4, 4), np.nan)
    if len(idx):
        nstep = round(st.seconds / m.opt.timestep)
        datas = [mujoco.MjData(m) for _ in range(max(1, st.threads))]
        out, _ = rollout.rollout(m, datas, _start_states(sc, target, candidates[idx]), nstep=nstep)
        end_T[idx] = _poses_from_states(out[:, -1, :], qadr)

    t_drift = np.full(n, np.inf)
    r_drift = np.full(n, np.inf)
    reason = np.array(["initial_collision"] * n, dtype=object)
    for i in idx:
        t_drift[i], r_drift[i] = pose_error(candidates[i], end_T[i])
        drop = candidates[i][2, 3] - end_T[i][2, 3]
        if t_drift[i] < st.max_translation_drift and r_drift[i] < st.max_rotation_drift_deg:
            reason[i] = ""
        elif drop > st.fell_off_drop or not np.all(np.isfinite(end_T[i])):
            reason[i] = "fell_off"
        else:
            reason[i] = "unstable"
    return _Round(penetration, end_T, t_drift, r_drift, reason, pushed)


def solve_goal_validation(problem: GoalValidationProblem) -> GoalValidationResult:
    """Rejects initial collisions, rolls out the rest in parallel, accepts low-drift candidates.

    When a round accepts no candidate of the primary (first) hypothesis, up to
    ``settings.refine_rounds`` more rounds of ``n_candidates`` sample around that round's
    ``refine_elites`` best candidates of the primary. The winner comes from the best-ranked
    hypothesis with an accepted candidate (the primary unless it never got one).
    """
    t0 = time.perf_counter()
    sc, st = problem.scene, problem.settings
    m, d = sc.model, sc.data
    rng = np.random.default_rng(st.seed + 1)
    cands, src = problem.candidates, problem.source
    all_c, all_src, rounds = [], [], []
    sig_t, sig_r = st.sigma_translation, st.sigma_rotation_deg
    for r in range(1 + max(0, st.refine_rounds)):
        res = _simulate(sc, problem.target, cands, st, push_out=r > 0)
        all_c.append(cands)
        all_src.append(src)
        rounds.append(res)
        # Refinement serves the best-ranked hypothesis: an accepted alternative (a symmetric
        # flip, say) is the fallback once the primary has had every round, not a reason to stop.
        if np.any((res.reason == "") & (src == 0)) or r == st.refine_rounds:
            break
        cost = np.where(src == 0, res.cost(st), np.inf)
        elite = np.argsort(cost, kind="stable")[: max(1, st.refine_elites)]
        elite = elite[np.isfinite(cost[elite])]
        if len(elite) == 0:
            break
        sig_t, sig_r = sig_t * st.refine_shrink, sig_r * st.refine_shrink
        cands, k = _perturb(cands[elite], st.n_candidates, sig_t, sig_r, rng)
        src = src[elite][k]

    C = np.concatenate(all_c)
    source = np.concatenate(all_src)
    reason = np.concatenate([x.reason for x in rounds])
    t_drift = np.concatenate([x.t_drift for x in rounds])
    r_drift = np.concatenate([x.r_drift for x in rounds])
    end_T = np.concatenate([x.end_T for x in rounds])
    n = len(C)
    accepted = np.flatnonzero(reason == "")
    rejections = {k: int(np.sum(reason == k)) for k in REJECT_REASONS}
    elapsed = time.perf_counter() - t0
    per = {"penetration": np.concatenate([x.penetration for x in rounds]), "translation_drift": t_drift,
           "rotation_drift": r_drift, "reason": reason.tolist(), "source": source,
           "pushed_out": np.concatenate([x.pushed_out for x in rounds]),
           "round": np.concatenate([np.full(len(c), i) for i, c in enumerate(all_c)])}
    if len(accepted) == 0:
        return GoalValidationResult(False, None, None, float("nan"), float("nan"), rejections, 0, n, -1,
                                    seconds=elapsed, candidates_per_s=n / elapsed, per_candidate=per,
                                    rounds=len(rounds))

    # 4. the best-ranked hypothesis with an accepted candidate; its accepted candidate nearest
    # to it in σ-normalised pose distance
    rank = int(source[accepted].min())
    accepted_r = accepted[source[accepted] == rank]
    ref = problem.estimates[rank]
    dist = []
    for i in accepted_r:
        dt, dr = pose_error(ref, C[i])
        dist.append(dt / st.sigma_translation + dr / st.sigma_rotation_deg)
    best = int(accepted_r[int(np.argmin(dist))])
    mujoco.mj_resetData(m, d)
    sc.set_object_pose(problem.target, end_T[best])
    return GoalValidationResult(
        True, end_T[best], C[best].copy(), float(t_drift[best]), float(r_drift[best]),
        rejections, len(accepted), n, best, touching(sc, problem.target),
        seconds=elapsed, candidates_per_s=n / elapsed, per_candidate=per, rounds=len(rounds),
    )


def validate_goal(scene: SimScene, target: str, estimates, settings: GoalValidationSettings = GoalValidationSettings()):
    """``build_goal_validation`` then ``solve_goal_validation``."""
    return solve_goal_validation(build_goal_validation(scene, target, estimates, settings))
