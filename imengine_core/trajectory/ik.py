"""Differential IK of one frame with mink: the loop that both arm planners share.

Each iteration solves a QP (``mink.solve_ik``) for the joint velocity that moves the frame
towards its target (``mink.FrameTask``) while a posture task pulls the null space towards the
seed, under the caller's limits (joint limits, collision avoidance, velocity caps). Only the
arm's dofs move: every other dof is frozen inside the QP (``mink.DofFreezingTask``), so that
a collision limit cannot be met by moving the fingers or the objects instead of the arm.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from ..geometry.se3 import pose_error_rotvec

# Weights of the frame task (position vs orientation) and its Levenberg-Marquardt damping.
POSITION_COST = 1.0
ORIENTATION_COST = 0.5
TASK_LM_DAMPING = 1e-3
# An iteration whose step ``|v| dt`` is below this has stalled (at a joint or collision limit, or out of reach).
STALL_STEP = 1e-7


@dataclass(frozen=True)
class IKSettings:
    """The IK loop's knobs.

    Attributes:
        pos_tol: position tolerance the iteration stops at [m].
        rot_tol_deg: orientation tolerance the iteration stops at [deg].
        max_iters: QP iterations per solve before reporting failure.
        dt: integration step of each QP velocity [s] (the tasks' errors are removed in one step at gain 1).
        damping: QP Levenberg-Marquardt damping.
        posture_cost: weight pulling the null space towards the seed posture.
        solver: QP solver name (qpsolvers).
        floor_call_tol: a call's tolerance tighter than ``pos_tol`` / ``rot_tol_deg`` is raised to them;
            False: it is honoured, and the iteration then stops only at the call's tolerance.
        zero_frozen: set the frozen dofs' velocities to exactly zero after each QP.
        iterations_in_reason: a not-reached reason names the iterations used.
    """

    pos_tol: float = 1e-3
    rot_tol_deg: float = 1.0
    max_iters: int = 150
    dt: float = 0.2
    damping: float = 1e-4
    posture_cost: float = 1e-3
    solver: str = "daqp"
    floor_call_tol: bool = True
    zero_frozen: bool = True
    iterations_in_reason: bool = True


@dataclass
class IKResult:
    """One IK solve: ``ok`` when within tolerance; ``q`` (the arm joints) is the last iterate either way."""

    ok: bool
    q: np.ndarray
    pos_err: float
    rot_err_deg: float
    iters: int
    reason: str = ""


class IKSolver:
    """mink IK of a site; only the joints at ``qadr`` / ``dofadr`` move.

    Args:
        model: the compiled model.
        site: name of the site to place.
        qadr: qpos addresses of the moving joints (the seed and the result are these).
        dofadr: their dof addresses.
        q_full: ``(nq,)`` the configuration of every other joint during a solve (copied; see ``hold``).
        limits: the QP's limits, or several named sets of them (``solve``'s ``limits`` picks one).
        settings: loop knobs.
    """

    def __init__(self, model: mujoco.MjModel, site: str, qadr: np.ndarray, dofadr: np.ndarray, q_full: np.ndarray,
                 limits: Sequence | Mapping[str, Sequence], settings: IKSettings = IKSettings()):
        self.st, self.site, self.qadr = settings, site, np.asarray(qadr)
        self.config = mink.Configuration(model)
        self.task = mink.FrameTask(site, "site", position_cost=POSITION_COST, orientation_cost=ORIENTATION_COST,
                                   lm_damping=TASK_LM_DAMPING)
        self.posture = mink.PostureTask(model, cost=settings.posture_cost)
        self.limits: dict[str | None, Sequence] = {}
        if isinstance(limits, Mapping):
            self.limits.update(limits)
        else:
            self.limits[None] = limits
        self.frozen = np.ones(model.nv, bool)
        self.frozen[np.asarray(dofadr)] = False
        self.constraints = [mink.DofFreezingTask(model, dof_indices=np.flatnonzero(self.frozen).tolist())]
        self.q_full = np.array(q_full, float)

    def hold(self, qadr: np.ndarray | int, q: np.ndarray | float) -> None:
        """Holds the other joints at ``qadr`` at ``q`` in later solves (they shape the collision geometry)."""
        self.q_full[qadr] = q

    def solve(self, T_target: np.ndarray, q_seed: np.ndarray, pos_tol: float | None = None,
              rot_tol_deg: float | None = None, limits: str | None = None) -> IKResult:
        """Moves the joints from ``q_seed`` until the site is at ``T_target`` or the iteration stalls or runs out.

        The iteration stops within the tighter of the settings' and the call's tolerance; ``pos_tol`` [m] /
        ``rot_tol_deg`` [deg] (default the settings', raised to them with ``floor_call_tol``) are what is
        accepted when it stalls or runs out of iterations.
        """
        st = self.st
        pos_ok = _accepted(pos_tol, st.pos_tol, st.floor_call_tol)
        rot_ok = _accepted(rot_tol_deg, st.rot_tol_deg, st.floor_call_tol)
        pos_aim, rot_aim = min(pos_ok, st.pos_tol), min(rot_ok, st.rot_tol_deg)
        q = self.q_full.copy()
        q[self.qadr] = q_seed
        self.config.update(q)
        self.task.set_target(mink.SE3.from_matrix(np.asarray(T_target, float)))
        self.posture.set_target(q)
        lims = self.limits[limits]
        dp = dr = np.inf
        for it in range(st.max_iters + 1):
            T = self.config.get_transform_frame_to_world(self.site, "site").as_matrix()
            dp, dr = pose_error_rotvec(T, T_target)
            if (dp <= pos_aim and dr <= rot_aim) or it == st.max_iters:
                break
            try:
                v = mink.solve_ik(self.config, [self.task, self.posture], st.dt, st.solver, damping=st.damping,
                                  limits=lims, constraints=self.constraints)
            except mink.NoSolutionFound as e:  # infeasible QP (e.g. started inside the collision margin)
                return IKResult(False, self.config.q[self.qadr].copy(), dp, dr, it, f"QP failed: {e}")
            if st.zero_frozen:
                v[self.frozen] = 0.0
            if np.linalg.norm(v) * st.dt < STALL_STEP:
                break
            self.config.integrate_inplace(v, st.dt)
        q = self.config.q[self.qadr].copy()
        if dp <= pos_ok and dr <= rot_ok:
            return IKResult(True, q, dp, dr, it)
        after = f" after {it} iterations" if st.iterations_in_reason else ""
        return IKResult(False, q, dp, dr, it, f"not reached: {dp * 1e3:.1f} mm / {dr:.1f} deg off{after}")


def _accepted(call: float | None, own: float, floor: bool) -> float:
    """The tolerance a solve accepts: the call's (raised to the settings' ``own`` with ``floor``), else ``own``."""
    if call is None:
        return own
    return max(call, own) if floor else call


def solve_chain(ik: IKSolver, q0: np.ndarray, targets: list[np.ndarray],
                tol: tuple[float | None, float | None] = (None, None)) -> tuple[list[IKResult], str]:
    """Chain-seeded IK along ``targets`` from ``q0`` (each solve seeded by the previous result) at tolerance
    ``tol`` (``pos_tol``, ``rot_tol_deg``): ``([IKResult, ...], reason)``, the reason empty when all are
    reached, else the results up to the first target that is not."""
    out: list[IKResult] = []
    q = q0
    for i, T in enumerate(targets):
        r = ik.solve(T, q, *tol)
        if not r.ok:
            return out, f"at step {i + 1} of {len(targets)}: {r.reason}"
        out.append(r)
        q = r.q
    return out, ""
