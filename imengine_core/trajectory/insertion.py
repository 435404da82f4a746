"""Forward insertion MPC in simulation (paper: "Trajectory generation").

The target is carried by a floating grasp: a mocap body welded (equality weld)
to the target at a fixed relative grasp pose, with dynamics and contacts on, so
the anchor, table and wall push back on the carried object. Each MPC step,
predictive sampling proposes short sequences of mocap pose increments around a
reference, rolls them out in parallel with ``mujoco.rollout`` and executes the
first action of the sequence whose object poses track the reference best. When
the object reaches the goal, the weld is deactivated (release) and the object
settles under gravity; the insertion succeeds when it settles within tolerance
of the goal (and, if the caller gives one, its acceptance check holds).

Warm start: the reference is the reversed kinematic escape path
(``EscapePath.insertion()``). Without it, ``straight_reference`` gives the same
search a goal-directed reference (a straight line in pose space from the same
free-space start), which is what a forward search has to go on alone.

Building the problem (``build_insertion``: scene with grasp body and weld,
reference resampled) is separate from solving it (``solve_insertion``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Callable

import mujoco
import numpy as np
from mujoco import rollout
from scipy.spatial.transform import Rotation, Slerp

from ..errors import SimulationError
from ..geometry.se3 import make_T, pose_error
from ..sim.contacts import touching
from ..sim.scene import SceneLayout, SimScene, build_spec, compile_scene

GRASP_BODY = "grasp"
GRASP_WELD = "grasp_weld"
CONTACT_SENSOR = "target_contact"

# (T_settled (4, 4), touching) -> whether the settled configuration is acceptable.
AcceptFn = Callable[[np.ndarray, frozenset], bool]


@dataclass(frozen=True)
class InsertionSettings:
    """Knobs of the forward insertion MPC.

    Attributes:
        n_samples: action sequences per MPC step.
        horizon: actions per sequence.
        control_dt: duration of one action (mocap waypoint) [s].
        step_translation: std of a sampled translation increment [m].
        step_rotation_deg: std of a sampled rotation increment [deg].
        reference_step: the reference is resampled to at most this translation per action [m].
        reference_step_rotation_deg: and at most this rotation per action [deg].
        lookahead: reference poses searched ahead when updating progress.
        stall_widen: while progress stalls, the sampling std grows by this much per stalled step, up to
            ``max_widen`` (off by default: on the benchmark scenes it did not unblock the mug, hanger or
            scissors and cost the wine-rack insertion its accuracy).
        max_widen: largest factor on the sampling std.
        rotation_length: metres per radian in the pose distance [m/rad].
        release_translation: release when the object is this close to the goal [m].
        release_rotation_deg: and this close in rotation [deg].
        max_extra_steps: MPC steps allowed beyond the reference length.
        settle_seconds: simulated time after release [s].
        success_translation: settled-to-goal tolerance [m].
        success_rotation_deg: settled-to-goal tolerance [deg].
        weld_solref: ``(timeconst [s], dampratio)`` of the grasp weld.
        penetration_allowance: contact depth tolerated without cost [m].
        penetration_weight: cost per metre of deeper contact (tracking cost is in metres).
        max_path_penetration: an executed path deeper in contact than this fails [m].
        threads: rollout threads.
        seed: sampling seed.
    """

    n_samples: int = 16
    horizon: int = 3
    control_dt: float = 0.02
    step_translation: float = 0.002
    step_rotation_deg: float = 1.0
    reference_step: float = 0.004
    reference_step_rotation_deg: float = 3.0
    lookahead: int = 6
    stall_widen: float = 0.0
    max_widen: float = 4.0
    rotation_length: float = 0.05
    release_translation: float = 0.004
    release_rotation_deg: float = 3.0
    max_extra_steps: int = 40
    settle_seconds: float = 1.0
    success_translation: float = 0.01
    success_rotation_deg: float = 5.0
    weld_solref: tuple[float, float] = (0.02, 1.0)
    penetration_allowance: float = 0.001
    penetration_weight: float = 50.0
    max_path_penetration: float = 0.004
    threads: int = 2
    seed: int = 0


@dataclass
class InsertionProblem:
    """A scene with the floating grasp, and what to track.

    Attributes:
        scene: compiled scene holding the ``grasp`` mocap body welded to ``target``.
        target: name of the carried object.
        T_goal: ``(4, 4)`` validated goal pose of the target.
        reference: ``(K, 4, 4)`` target poses from the start (``reference[0]``) to the goal.
        T_og: ``(4, 4)`` grasp frame in the object frame.
        warm_start: whether ``reference`` comes from the escape path.
        settings: MPC settings.
    """

    scene: SimScene
    target: str
    T_goal: np.ndarray
    reference: np.ndarray
    T_og: np.ndarray
    warm_start: bool
    settings: InsertionSettings


@dataclass
class InsertionResult:
    """Outcome of ``solve_insertion``.

    Attributes:
        ok: settled within tolerance of the goal (and accepted, when a check was given).
        reached: the carried object came within release tolerance of the goal.
        settled_near_goal: the released object settled within the success tolerance.
        accepted: the caller's acceptance check (``None`` when none was given).
        T_settled: ``(4, 4)`` target pose after release and settling.
        translation_error: settled-to-goal distance [m].
        rotation_error: settled-to-goal angle [deg].
        poses: ``(S, 4, 4)`` executed target poses, one per action (start first).
        grasp_poses: ``(S, 4, 4)`` commanded mocap poses.
        touching: what the settled target touches.
        steps: MPC steps executed.
        max_penetration: deepest contact along the executed path [m].
        seconds: wall time [s].
        reason: why it failed (empty on success).
    """

    ok: bool
    reached: bool
    settled_near_goal: bool
    accepted: bool | None
    T_settled: np.ndarray
    translation_error: float
    rotation_error: float
    poses: np.ndarray
    grasp_poses: np.ndarray
    touching: frozenset[str] = frozenset()
    steps: int = 0
    max_penetration: float = 0.0
    seconds: float = 0.0
    reason: str = ""
    timings: dict = field(default_factory=dict)


def resample_path(poses: np.ndarray, max_step: float, max_step_rotation_deg: float) -> np.ndarray:
    """Inserts interpolated poses so no segment moves more than the given steps.

    Args:
        poses: ``(K, 4, 4)`` path.
        max_step: largest translation per segment [m].
        max_step_rotation_deg: largest rotation per segment [deg].

    Returns:
        ``(K', 4, 4)`` path with the same end points (linear in position, slerp in rotation).
    """
    poses = np.asarray(poses, float)
    out = [poses[0]]
    for a, b in zip(poses[:-1], poses[1:], strict=True):
        dt, dr = pose_error(a, b)
        n = max(1, int(np.ceil(max(dt / max_step, dr / max_step_rotation_deg))))
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([a[:3, :3], b[:3, :3]])))
        for s in np.arange(1, n + 1) / n:
            out.append(make_T(slerp([s]).as_matrix()[0], (1 - s) * a[:3, 3] + s * b[:3, 3]))
    return np.stack(out)


def straight_reference(T_start: np.ndarray, T_goal: np.ndarray) -> np.ndarray:
    """The goal-directed reference without warm start: ``(2, 4, 4)`` start and goal (resampled later)."""
    return np.stack([np.asarray(T_start, float), np.asarray(T_goal, float)])


def _T_from_qpos7(q: np.ndarray) -> np.ndarray:
    quat = q[3:7] / np.linalg.norm(q[3:7])
    return make_T(Rotation.from_quat(quat[[1, 2, 3, 0]]).as_matrix(), q[:3])


def _pose_distance(T_a: np.ndarray, T_b: np.ndarray, rotation_length: float) -> float:
    dt, dr = pose_error(T_a, T_b)
    return dt + rotation_length * np.radians(dr)


def _apply_offset(T: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Translates by ``offset[:3]`` [m] and rotates by the rotation vector ``offset[3:]`` about the pose's origin."""
    out = T.copy()
    out[:3, :3] = Rotation.from_rotvec(offset[3:]).as_matrix() @ T[:3, :3]
    out[:3, 3] = T[:3, 3] + offset[:3]
    return out


def build_insertion(
    layout: SceneLayout,
    T_goal: np.ndarray,
    reference: np.ndarray,
    target: str = "target",
    T_og: np.ndarray | None = None,
    warm_start: bool = True,
    settings: InsertionSettings = InsertionSettings(),
) -> InsertionProblem:
    """States the insertion problem: a scene with the target at ``reference[0]`` held by the grasp.

    Args:
        layout: the scene (anchor fixed, target free); the target's layout pose is replaced.
        T_goal: ``(4, 4)`` validated goal pose.
        reference: ``(K, 4, 4)`` target poses from a free-space start to the goal
            (``EscapePath.insertion()``, or ``straight_reference`` without warm start).
        target: the carried object.
        T_og: grasp frame in the object frame (identity: grasped at the object's origin).
        warm_start: recorded with the problem (whether the reference is the escape path).
        settings: MPC settings.

    Raises:
        SimulationError: unknown target, or a reference that is not ``(K>=2, 4, 4)``.
    """
    ref = np.asarray(reference, float)
    if ref.ndim != 3 or ref.shape[1:] != (4, 4) or len(ref) < 2:
        raise SimulationError(f"insertion reference must be (K>=2, 4, 4), got {ref.shape}")
    names = [o.name for o in layout.objects]
    if target not in names:
        raise SimulationError(f"no object '{target}' in the scene; objects: {names}")
    T_goal = np.asarray(T_goal, float)
    # The reference must end at the goal exactly; the escape path starts there.
    ref = ref.copy()
    ref[-1] = T_goal
    ref = resample_path(ref, settings.reference_step, settings.reference_step_rotation_deg)
    T_og = np.eye(4) if T_og is None else np.asarray(T_og, float)

    objs = [replace(o, T_wo=ref[0].copy()) if o.name == target else o for o in layout.objects]
    start_layout = replace(layout, objects=objs)
    spec = build_spec(start_layout)
    T_wg = ref[0] @ T_og
    q = Rotation.from_matrix(T_wg[:3, :3]).as_quat()
    grasp = spec.worldbody.add_body(name=GRASP_BODY, mocap=True, pos=T_wg[:3, 3].tolist(),
                                    quat=[q[3], q[0], q[1], q[2]])
    grasp.add_site(name="grasp_site", size=[0.005, 0.005, 0.005], rgba=[0.1, 0.8, 0.1, 1.0], group=4)
    eq = spec.add_equality(name=GRASP_WELD, type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                           name1=GRASP_BODY, name2=target)
    # A zero relpose quaternion makes MuJoCo take the relative pose from qpos0, which is
    # the grasp pose T_og by construction of the start layout above.
    eq.data = np.array([0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1.0, 0])  # anchor, relpose (pos, quat), torquescale
    eq.solref = list(settings.weld_solref)
    # Deepest contact of the target with anything, per step (found count, min distance).
    spec.add_sensor(name=CONTACT_SENSOR, type=mujoco.mjtSensor.mjSENS_CONTACT, objtype=mujoco.mjtObj.mjOBJ_BODY,
                    objname=target, intprm=[1 | 8, 1, 1])
    scene = compile_scene(start_layout, spec)
    return InsertionProblem(scene, target, T_goal, ref, T_og, warm_start, settings)


class _Sim:
    """State indexing for the carried target and the grasp mocap in ``mujoco.rollout`` states."""

    def __init__(self, problem: InsertionProblem):
        sc = problem.scene
        self.m, self.d = sc.model, sc.data
        bid = sc.body_id(problem.target)
        self.qadr = int(self.m.jnt_qposadr[self.m.body_jntadr[bid]])
        self.mocap = int(self.m.body_mocapid[sc.body_id(GRASP_BODY)])
        self.eq = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_EQUALITY, GRASP_WELD)
        self.spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.ctrl_spec = mujoco.mjtState.mjSTATE_MOCAP_POS | mujoco.mjtState.mjSTATE_MOCAP_QUAT
        self.nstate = mujoco.mj_stateSize(self.m, self.spec)
        self.datas = [mujoco.MjData(self.m) for _ in range(max(1, problem.settings.threads))]
        sid = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_SENSOR, CONTACT_SENSOR)
        self.sadr = int(self.m.sensor_adr[sid])
        self.body = bid

    def penetration(self, sensordata: np.ndarray) -> np.ndarray:
        """Contact depth [m] (>= 0) per step from ``(..., nsensordata)``."""
        found = sensordata[..., self.sadr] > 0
        return np.where(found, np.maximum(0.0, -sensordata[..., self.sadr + 1]), 0.0)

    def state(self) -> np.ndarray:
        s = np.empty(self.nstate)
        mujoco.mj_getState(self.m, self.d, s, self.spec)
        return s

    def target_T(self, state: np.ndarray) -> np.ndarray:
        # FULLPHYSICS state = [time, qpos, qvel, act, mocap_pos, mocap_quat, ...]
        return _T_from_qpos7(state[1 + self.qadr: 1 + self.qadr + 7])


def _mocap_controls(T_prev: np.ndarray, waypoints: np.ndarray, substeps: int) -> np.ndarray:
    """``(H*substeps, 7)`` mocap pos + quat (wxyz), interpolated from ``T_prev`` through ``waypoints`` (H, 4, 4)."""
    chain = np.concatenate([T_prev[None], waypoints])
    rots = Rotation.from_matrix(chain[:, :3, :3])
    out = np.empty((len(waypoints) * substeps, 7))
    s = np.arange(1, substeps + 1) / substeps
    for h in range(len(waypoints)):
        slerp = Slerp([0.0, 1.0], rots[h:h + 2])
        pos = (1 - s)[:, None] * chain[h, :3, 3] + s[:, None] * chain[h + 1, :3, 3]
        xyzw = slerp(s).as_quat()
        out[h * substeps:(h + 1) * substeps, :3] = pos
        out[h * substeps:(h + 1) * substeps, 3:] = xyzw[:, [3, 0, 1, 2]]
    return out


def solve_insertion(problem: InsertionProblem, accept: AcceptFn | None = None) -> InsertionResult:
    """Runs the forward MPC from ``reference[0]``, releases at the goal and settles.

    Args:
        problem: from ``build_insertion``.
        accept: optional check of the settled configuration (e.g. a relation predicate,
            on the evaluation side); part of ``ok`` when given.

    Returns:
        ``InsertionResult``; ``ok`` needs reaching the goal, settling within
        ``success_translation`` / ``success_rotation_deg`` of it, and ``accept``.
    """
    t0 = time.perf_counter()
    st = problem.settings
    sim = _Sim(problem)
    m, d = sim.m, sim.d
    rng = np.random.default_rng(st.seed)
    ref, goal, L = problem.reference, problem.T_goal, st.rotation_length
    K = len(ref)
    substeps = max(1, int(round(st.control_dt / m.opt.timestep)))
    sigma = np.r_[np.full(3, st.step_translation), np.full(3, np.radians(st.step_rotation_deg))]

    mujoco.mj_resetData(m, d)
    d.eq_active[sim.eq] = 1
    # The grasp carries the object's weight (as a gripper would), so a compliant weld
    # does not sag; gravity acts again from the release on.
    gravcomp = float(m.body_gravcomp[sim.body])
    m.body_gravcomp[sim.body] = 1.0
    mujoco.mj_forward(m, d)
    state = sim.state()
    T_obj = sim.target_T(state)
    T_cmd = ref[0] @ problem.T_og  # current mocap pose
    poses, grasp_poses = [T_obj], [T_cmd]
    nominal = np.zeros((st.horizon, 6))  # offsets of the mocap from the reference, per action
    progress, reached, steps = 0, False, 0
    path_pen = 0.0
    stalled = 0
    t_roll = 0.0
    for steps in range(1, K + st.max_extra_steps + 1):  # noqa: B007 (the count is reported after the loop)
        idx = np.minimum(progress + 1 + np.arange(st.horizon), K - 1)
        # Blocked by contact: explore wider around the reference until progress resumes.
        widen = min(st.max_widen, 1.0 + st.stall_widen * stalled)
        noise = rng.normal(size=(st.n_samples, st.horizon, 6)) * sigma * widen
        offsets = nominal[None] + np.cumsum(noise, axis=1)
        offsets[0] = nominal
        offsets[1] = 0.0  # the reference itself
        controls = np.empty((st.n_samples, st.horizon * substeps, 7))
        for k in range(st.n_samples):
            wps = np.stack([_apply_offset(ref[j], offsets[k, h]) @ problem.T_og for h, j in enumerate(idx)])
            controls[k] = _mocap_controls(T_cmd, wps, substeps)
        tr = time.perf_counter()
        out, sens = rollout.rollout(m, sim.datas, state[None], controls, control_spec=sim.ctrl_spec,
                                    nstep=st.horizon * substeps)
        t_roll += time.perf_counter() - tr
        pen = sim.penetration(sens)  # (n_samples, nstep)
        cost = st.penetration_weight * np.maximum(0.0, pen.max(axis=1) - st.penetration_allowance)
        for k in range(st.n_samples):
            for h, j in enumerate(idx):
                T_k = sim.target_T(out[k, (h + 1) * substeps - 1])
                cost[k] += _pose_distance(T_k, ref[j], L)
            cost[k] += 0.0 if np.all(np.isfinite(out[k, -1])) else np.inf
        best = int(np.argmin(cost))
        state = out[best, substeps - 1].copy()
        path_pen = max(path_pen, float(pen[best, :substeps].max()))
        T_cmd = _apply_offset(ref[idx[0]], offsets[best, 0]) @ problem.T_og
        T_obj = sim.target_T(state)
        poses.append(T_obj)
        grasp_poses.append(T_cmd)
        nominal = np.vstack([offsets[best, 1:], offsets[best, -1:]])
        window = np.arange(progress, min(progress + st.lookahead, K - 1) + 1)
        dists = [_pose_distance(T_obj, ref[j], L) for j in window]
        new = int(window[int(np.argmin(dists))])
        stalled = 0 if new > progress else stalled + 1
        progress = max(progress, new)
        dt, dr = pose_error(T_obj, goal)
        if progress >= K - 2 and dt < st.release_translation and dr < st.release_rotation_deg:
            reached = True
            break

    # Release: deactivate the weld and let the object settle under gravity and contact.
    mujoco.mj_setState(m, d, state, sim.spec)
    d.eq_active[sim.eq] = 0
    m.body_gravcomp[sim.body] = gravcomp
    for _ in range(int(round(st.settle_seconds / m.opt.timestep))):
        mujoco.mj_step(m, d)
    T_settled = sim.target_T(sim.state())
    e_t, e_r = pose_error(T_settled, goal)
    near = bool(e_t < st.success_translation and e_r < st.success_rotation_deg)
    touch = touching(problem.scene, problem.target)
    acc = None if accept is None else bool(accept(T_settled, touch))
    clean = path_pen <= st.max_path_penetration
    ok = reached and near and clean and (acc is None or acc)
    if ok:
        reason = ""
    elif not clean:
        reason = f"the carried object was pushed {path_pen * 1000:.1f} mm into contact"
    elif not reached:
        d_end = pose_error(T_obj, goal)
        reason = f"did not reach the goal in {steps} steps (last {d_end[0] * 100:.1f} cm, {d_end[1]:.1f} deg away)"
    elif not near:
        reason = f"settled {e_t * 100:.1f} cm, {e_r:.1f} deg from the goal after release"
    else:
        reason = "settled configuration not accepted"
    return InsertionResult(
        ok, reached, near, acc, T_settled, float(e_t), float(e_r), np.stack(poses), np.stack(grasp_poses), touch,
        steps, path_pen, time.perf_counter() - t0, reason, {"rollout": t_roll},
    )


def insert(
    layout: SceneLayout, T_goal: np.ndarray, reference: np.ndarray, target: str = "target",
    settings: InsertionSettings = InsertionSettings(), accept: AcceptFn | None = None, warm_start: bool = True,
) -> InsertionResult:
    """``build_insertion`` then ``solve_insertion``."""
    return solve_insertion(build_insertion(layout, T_goal, reference, target, warm_start=warm_start,
                                           settings=settings), accept)
