"""Render-and-compare search round the best geometric hypotheses.

The ICP hypotheses fit the depth, but poses related by a (near-)symmetry of the shape fit it
equally (a mug turned about its body axis, a tube flipped end over end, a bottle reversed).
The search tells them apart on the render score (``HypothesisRenderer``: silhouette, depth,
appearance and the composite over ``s0``), coarse to fine.

Deviation from the paper: the paper ranks template matches and refines one pose by ICP; this
adds a render-and-compare stage, since with simulated depth the plain ICP score cannot tell
apart the shape's symmetric poses. The paper does not fit the drawn size either; the edit's few
percent of scale would otherwise show as a translation error along the view (about 30 mm for a
target a metre away).
"""

from __future__ import annotations

import numpy as np

from ...assets.asset import Asset
from ...geometry.camera import Camera
from ..search_pool import SceneMap, scene_map
from .config import PoseConfig
from .hypothesis import Hypothesis, distinct
from .render_refine import BatchScorer
from .render_score import RenderScore
from .state import PoseSearchInputs, PoseSearchState


def render_compare_search(
    hyps: list[Hypothesis],
    image: np.ndarray,
    mask: np.ndarray,
    depth: np.ndarray,
    cloud_w: np.ndarray,
    camera: Camera,
    asset: Asset,
    config: PoseConfig,
    scene_depth: np.ndarray | None,
    seed: int = 0,
    scene_rgb: np.ndarray | None = None,
) -> list[Hypothesis]:
    """Render-and-compare search round the best geometric hypotheses ``hyps`` (best first).

    1. *Turns* (at ``search_side`` px): each of the ``candidates`` best distinct
       hypotheses is turned by multiples of ``step_deg`` about the ``turn_axes``,
       re-centred on the goal cloud, then across the view on the observed mask
       (``centre_on_mask``: the cloud's centroid carries the depth's bias, and a few
       millimetres off, a right turn scores below wrong ones), and scored on the render score.
    2. *Local refinement* of the ``icp`` best distinct turns: ICP on the goal cloud and
       centring on the mask, then a coarse rotation and translation search on the render
       score, so that every basin (the true pose and its symmetric alternatives) is compared
       at its own optimum.
    3. *Final* (at ``final_side`` px): the ``final`` best are refined in translation
       (along the ray and in the image plane; thin targets' depth is biased by edge
       bleeding) and in rotation (texture fixes the angle about a symmetry axis), then
       moved along the view to the distance the depth shows for a drawn size within
       ``scale_range`` (``fit_scale``).

    The settings are ``config.render_compare``'s.

    Returns:
        Hypotheses (render ``score``, ``T_wo``, ``silhouette``) best first: the refined finalists, then
        the other locally refined basins (the top hypotheses later stages may fall back on).
    """
    inputs = PoseSearchInputs(cloud_w, mask, camera, asset, config, scene_depth, seed, image, depth, scene_rgb)
    with scene_map(inputs, config.processes) as pmap:
        return search(pmap, hyps)


class _PoolScorer:
    """Scores a sweep's poses at the final resolution on all of the scene's processes (a ``BatchScorer``)."""

    def __init__(self, pmap: SceneMap[PoseSearchState]):
        self.pmap = pmap

    def score_many(self, poses: list[np.ndarray]) -> list[RenderScore]:
        return self.pmap.map(_rc_final_render_score, poses)


def search(pmap: SceneMap[PoseSearchState], hyps: list[Hypothesis]) -> list[Hypothesis]:
    """``render_compare_search`` on an opened scene, each stage's independent poses mapped over its processes."""
    st: PoseSearchState = pmap.state
    rc = st.config.render_compare
    # 1. Turns: a turn about an axis through c is T · [R | c - R c].
    bases = [h.T_wo for h in distinct(hyps)[: rc.candidates]]
    turned = pmap.map(_rc_turn, [T @ D for T in bases for D in st.turns])
    n_turns = len(st.turns)
    n_colour = max(int(np.ceil(rc.colour_fraction * n_turns)), 1)
    chosen = []
    for b in range(len(bases)):
        sils = [-sil for _, sil in turned[b * n_turns:(b + 1) * n_turns]]
        # The silhouette (a depth render) ranks the turns; the best are scored in full (colour).
        chosen += [turned[b * n_turns + i][0] for i in np.argsort(sils, kind="stable")[:n_colour]]
    cands = [Hypothesis(T, sc) for sc, T in zip(pmap.map(_rc_score, chosen), chosen, strict=True)]
    cands.sort(key=lambda h: -h.score)
    # 2. Each distinct basin on the goal cloud (ICP), centred on the mask and slid along its long axis.
    slid = pmap.map(_rc_basin, [h.T_wo for h in distinct(cands)[: rc.icp]])
    slid.sort(key=lambda h: -h.score)
    # Only basins that come close to the best one are worth the local search; the
    # others stay as they are, as fallback hypotheses.
    searched = [i for i, h in enumerate(slid) if i < rc.refine and h.score >= rc.keep_ratio * slid[0].score]
    local = list(slid)
    for i, h in zip(searched, pmap.map(_rc_local, [slid[i].T_wo for i in searched]), strict=True):
        local[i] = h
    local.sort(key=lambda h: -h.score)
    # Symmetric alternatives of the best: its half turns about the turn axes, each
    # refined like the rest, so a flip is judged at its own optimum.
    if local:
        T0, limit = local[0].T_wo, rc.flip_ratio * local[0].score
        local += [h for h in pmap.map(_rc_flip, [(T0 @ D, limit) for D in st.half_turns]) if h is not None]
        local.sort(key=lambda h: -h.score)
    local = distinct(local)
    # 3. Final: the finalists refined at the final resolution; the other basins follow, scored there.
    keep = max(rc.keep_ratio, rc.final_ratio)
    finalists = [h.T_wo for i, h in enumerate(local) if i < rc.final and h.score >= keep * local[0].score]
    # Finalists take the processes one each; those left over (3 on 2 processes) are refined here,
    # each sweep's poses scored on all of them.
    n_each = len(finalists) - len(finalists) % pmap.processes
    out = pmap.map(_rc_final, finalists[:n_each])
    if n_each < len(finalists):
        st.at(rc.final_side, rc.final_pad)
        scorer = _PoolScorer(pmap)
        out += [_rc_final(st, T, scorer) for T in finalists[n_each:]]
    out.sort(key=lambda h: -h.score)
    rest = [h.T_wo for h in local[len(finalists):]]
    for T, (total, sil) in zip(rest, pmap.map(_rc_final_score, rest), strict=True):
        out.append(Hypothesis(T, min(total, out[-1].score - 1e-6) if out else total, silhouette=sil))
    return out


# The search's steps: each takes the process's opened scene and one item, and is mapped over the processes.

def _rc_turn(st: PoseSearchState, T: np.ndarray) -> tuple[np.ndarray, float]:
    """A turned candidate re-centred on the goal cloud, then across the view on the mask, and its silhouette cue."""
    st.at(st.config.render_compare.search_side)
    return st.hr.centred_silhouette(st.recentre(T))


def _rc_score(st: PoseSearchState, T: np.ndarray) -> float:
    st.at(st.config.render_compare.search_side)
    return st.hr.score(T).total


def _rc_basin(st: PoseSearchState, T: np.ndarray) -> Hypothesis:
    """ICP on the goal cloud, centring on the mask, then the best slide along the long axis."""
    rc = st.config.render_compare
    st.at(rc.search_side)
    hr = st.hr
    T = hr.centre_on_mask(st.icp_refine(T))
    # Slide along the long axis: a partly hidden, elongated target (a tube in its rack)
    # fits the depth about as well shifted along itself; the silhouette ends decide.
    axis_w = T[:3, :3] @ st.long_axis
    best = (hr.score(T).total, T)
    for off in np.linspace(-rc.slide, rc.slide, 13):
        Ts = T.copy()
        Ts[:3, 3] += off * axis_w
        sc_s = hr.score(Ts).total
        if sc_s > best[0]:
            best = (sc_s, Ts)
    return Hypothesis(best[1], best[0])


def _rc_local(st: PoseSearchState, T: np.ndarray, steps_deg: tuple[float, ...] = (10.0, 5.0)) -> Hypothesis:
    """The coarse local search of a basin in rotation, then translation."""
    # The basins' poses now lie on the mask: the local search needs only the pixels round it.
    st.at(st.config.render_compare.search_side, st.config.render_compare.local_pad)
    T, _ = st.hr.refine_rotation(T, st.c_o, st.axes_o, steps_deg=steps_deg)
    T, sc = st.hr.refine_translation(T, rounds=1)
    return Hypothesis(T, sc.total)


def _rc_flip(st: PoseSearchState, item: tuple[np.ndarray, float]) -> Hypothesis | None:
    """A half turn of the best basin, searched locally when it scores at least the limit (``None``: it does not)."""
    T, limit = item
    st.at(st.config.render_compare.search_side, st.config.render_compare.local_pad)
    if st.hr.score(T).total < limit:
        return None
    return _rc_local(st, T, steps_deg=(5.0,))


def _rc_final(st: PoseSearchState, T: np.ndarray, scorer: BatchScorer | None = None) -> Hypothesis:
    """A finalist refined at the final resolution in translation and rotation, then fitted in size."""
    rc = st.config.render_compare
    st.at(rc.final_side, rc.final_pad)
    hr = st.hr
    T, _ = hr.refine_translation(T, scorer=scorer)
    T, sc = hr.refine_rotation(T, st.c_o, st.axes_o, steps_deg=rc.final_steps_deg, scorer=scorer)
    # The edit may draw the target slightly larger or smaller than its mesh: the
    # silhouette fits the size over the distance, the depth decides the distance.
    scales = np.linspace(*rc.scale_range, max(rc.scale_steps, 1))
    T, _, _ = hr.fit_scale(T, scales)
    return Hypothesis(T, sc.total, silhouette=sc.silhouette)


def _rc_final_render_score(st: PoseSearchState, T: np.ndarray) -> RenderScore:
    """``RenderScore`` of a pose at the final resolution."""
    st.at(st.config.render_compare.final_side, st.config.render_compare.final_pad)
    return st.hr.score(T)


def _rc_final_score(st: PoseSearchState, T: np.ndarray) -> tuple[float, float]:
    st.at(st.config.render_compare.final_side, st.config.render_compare.final_pad)
    sc = st.hr.score(T)
    return sc.total, sc.silhouette
