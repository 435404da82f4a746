"""Physics validation of a dexterous grasp: the parallel stochastic search of the paper's Appendix A.

Candidates, their rollouts and the reward are the simulator's (``grasp_sim``); the search
starts from the retarget's initial mean (``pregrasp.initial_mean``).

Update: env 0 evaluates the mean, the others Gaussian perturbations of it; the next
mean is the reward-weighted mean of the ``n_elite`` best (weights ``R`` clipped at
1e-6: the contact term can make ``R`` slightly negative, which the paper's formula
does not cover); the noise is multiplied by ``anneal`` each iteration. Only
candidates with ``C ∧ L ∧ K`` are banked; the final grasp is the banked one with
the highest reward. Candidates that lift but fail ``K`` are counted.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from .grasp_sim import GraspSimulator
from .grasp_types import GraspSearchConfig, GraspSearchResult, GraspTarget
from .pregrasp import initial_mean

# The search settings used unless given others (frozen, so one shared instance).
_DEFAULT_SEARCH = GraspSearchConfig()


def grasp_search(sim: GraspSimulator, target: GraspTarget, cfg: GraspSearchConfig = _DEFAULT_SEARCH,
                 rng: np.random.Generator | None = None, x0: np.ndarray | None = None) -> GraspSearchResult:
    """Runs the stochastic search and returns the best banked grasp.

    With ``cfg.reach_aware`` and predicted contacts, a search that banks nothing is run once
    more from the plain pre-grasp (``reach_aware`` off): the thumb-first wrist placement can
    also cost a grasp (a paper cup it cannot lift from there), and the two starts fail on different
    objects. This restart is not in the paper; the counts cover both runs.

    Args:
        sim: the scene with object and hand.
        target: retarget and perception targets.
        cfg: settings.
        rng: random generator (default seed 0).
        x0: optional initial mean (default ``initial_mean``; no restart then).

    Returns:
        ``GraspSearchResult``.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    res = _search(sim, target, cfg, rng, initial_mean(sim, target, cfg) if x0 is None else x0)
    if (res.best is None and x0 is None and cfg.reach_aware and target.contacts_w is not None
            and target.contact_normals_w is not None):
        plain = replace(cfg, reach_aware=False)
        again = _search(sim, target, plain, rng, initial_mean(sim, target, plain))
        seconds = res.n_candidates / res.candidates_per_s + again.n_candidates / again.candidates_per_s
        n = res.n_candidates + again.n_candidates
        res = GraspSearchResult(best=again.best, banked=res.banked + again.banked, n_candidates=n,
                                n_collision=res.n_collision + again.n_collision, n_lift=res.n_lift + again.n_lift,
                                n_lift_without_contacts=res.n_lift_without_contacts + again.n_lift_without_contacts,
                                candidates_per_s=n / seconds, mean_rewards=res.mean_rewards + again.mean_rewards)
    return res


def _search(sim: GraspSimulator, target: GraspTarget, cfg: GraspSearchConfig, rng: np.random.Generator,
            x0: np.ndarray) -> GraspSearchResult:
    """One run of the search from the mean ``x0``."""
    nq = sim.hand.nq
    mean = sim.clip(x0)[0]
    sig0 = np.concatenate([np.full(3, cfg.sigma_pos), np.full(3, cfg.sigma_rot), np.full(nq, cfg.sigma_q),
                           np.full(nq, cfg.sigma_dq)])
    banked, n_col, n_lift, n_lift_nok, n = [], 0, 0, 0, 0
    mean_rewards = []
    t0 = time.perf_counter()
    shrink = 1.0
    for it in range(cfg.n_iters):
        sig = sig0 * cfg.anneal ** it * shrink
        X = mean + rng.normal(size=(cfg.n_envs, mean.size)) * sig
        X[0] = mean
        outs = sim.rollouts(X, target, cfg)
        n += len(outs)
        collided = sum(not o.C for o in outs)
        n_col += collided
        # Noise that puts most candidates in collision explores nothing (a thin wine-glass stem
        # deep in the hand): halve it for the following iterations (not in the paper).
        if collided > cfg.collision_shrink_above * len(outs):
            shrink = max(shrink * 0.5, cfg.shrink_min)
        n_lift += sum(o.L for o in outs)
        n_lift_nok += sum(o.L and not o.K for o in outs)
        banked += [o for o in outs if o.banked]
        R = np.array([o.reward for o in outs])
        mean_rewards.append(float(R.mean()))
        elite = np.argsort(-R)[:cfg.n_elite]
        w = np.maximum(R[elite], 1e-6)
        mean = sim.clip((w[:, None] * np.array([outs[i].x for i in elite])).sum(0) / w.sum())[0]
    dt = time.perf_counter() - t0
    best = max(banked, key=lambda o: o.reward) if banked else None
    return GraspSearchResult(best=best, banked=banked, n_candidates=n, n_collision=n_col, n_lift=n_lift,
                             n_lift_without_contacts=n_lift_nok, candidates_per_s=n / dt, mean_rewards=mean_rewards)
