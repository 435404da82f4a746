"""Local moves of a render-scored pose: the render-and-compare search's refinements.

The translation is refined along the viewing ray and in the image plane to the silhouette,
which the depth of thin objects (edge bleeding) biases; coarse hypotheses are centred on the
observed mask in the image plane (``centre_on_mask``); the distance is fitted to the depth over
a small range of drawn sizes (``fit_scale``): silhouette and texture fix only the ratio of the
target's size to its distance.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from .render_score import RenderScore, RenderScorer


class BatchScorer(Protocol):
    """Scores several poses at once (e.g. over a search pool's processes), each as ``RenderScorer.score`` would."""

    def score_many(self, poses: list[np.ndarray]) -> list[RenderScore]: ...


class HypothesisRenderer(RenderScorer):
    """Renders the target in a crop of the goal camera, scores poses against the observation and refines them.

    The coordinate searches (``refine_translation``, ``refine_rotation``) score each sweep's moves one
    by one, or, given a ``BatchScorer``, all at once.
    """

    def fit_scale(self, T_wo: np.ndarray, scales: np.ndarray) -> tuple[np.ndarray, float, float]:
        """Rescales the pose along the view to the size the depth shows; the image stays the same.

        An edit may draw the target a few percent larger or smaller than the mesh. The target
        scaled by ``s`` about its origin with its camera-frame translation scaled by ``s`` projects
        to the same image (silhouette, texture) with depths times ``s``: silhouette and texture fit
        only the ratio of size to distance, the depth fixes the distance. Of ``scales`` the one
        whose scaled depth (``expected_depth``) has the least truncated mean absolute difference
        (``depth_tolerance``) from the goal depth on the overlap pixels is kept.

        Args:
            T_wo: ``(4, 4)`` pose of the unscaled mesh (the silhouette and texture fit).
            scales: ``(S,)`` candidate scales [-].

        Returns:
            ``(T_wo (4, 4) with the camera-frame translation times s, s, depth agreement at s)``.
        """
        T = np.asarray(T_wo, float)
        d_r, m_r = self._render_geometry(T)
        seen = self.seen_mask(d_r, m_r)
        ov = m_r & self.mask & (self.depth > 0)
        if ov.sum() <= 10:
            return T.copy(), 1.0, 0.0
        scales = np.asarray(scales, float)
        res = [np.abs(self.expected_depth(s * d_r, seen)[ov] - self.depth[ov]) for s in scales]
        cost = np.array([np.minimum(r, self.depth_tolerance).mean() for r in res])
        k = int(np.argmin(cost))
        T_co = self.camera.T_cw @ T
        T_co[:3, 3] *= scales[k]
        return self.camera.T_wc @ T_co, float(scales[k]), float((res[k] < self.depth_tolerance).mean())

    def centre_on_mask(self, T_wo: np.ndarray, iterations: int = 1) -> np.ndarray:
        """Shifts ``T_wo`` parallel to the image plane so that its seen silhouette's centroid falls on
        the observed mask's.

        A coarse hypothesis centred on the goal cloud in 3D inherits the cloud's bias (depth
        bleeding at the silhouette of thin parts); the texture and silhouette cues are so
        sharp that a few millimetres hide a right rotation behind wrong ones. Centring in the
        image, where they are compared, lets coarse rotations be ranked on their shape.

        Args:
            T_wo: ``(4, 4)`` pose.
            iterations: render-and-shift rounds.

        Returns:
            ``(4, 4)`` the shifted pose (the input when less than 5 rendered pixels are seen).
        """
        T = np.asarray(T_wo, float).copy()
        ys_o, xs_o = np.nonzero(self.mask)
        if not len(ys_o):
            return T
        for _ in range(iterations):
            d_r, m_r = self._render_geometry(T)
            ys, xs = np.nonzero(self.seen_mask(d_r, m_r))
            if len(ys) < 5:
                break
            T[:3, 3] += self._image_shift(T, xs_o.mean() - xs.mean(), ys_o.mean() - ys.mean())
        return T

    def _image_shift(self, T_wo: np.ndarray, dx: float, dy: float) -> np.ndarray:
        """World translation [m] that moves ``T_wo``'s origin by ``(dx, dy)`` crop pixels at its depth."""
        z = float((self.camera.T_cw @ np.append(T_wo[:3, 3], 1.0))[2])  # depth of the origin [m]
        px = z / float(self.camera.K[0, 0])  # metres per crop pixel at that depth
        R_wc = self.camera.T_wc[:3, :3]
        return px * (dx * R_wc[:, 0] + dy * R_wc[:, 1])

    def centred_silhouette(self, T_wo: np.ndarray) -> tuple[np.ndarray, float]:
        """``centre_on_mask`` (one round) and an estimate of the centred pose's silhouette cue, from one depth render.

        The seen silhouette at ``T_wo`` moved by the centring shift (whole crop pixels) stands in for
        the centred pose's: its occlusion-aware IoU with the observed mask, times the part of the
        object inside the crop and above the table (as in ``score``). A cheap cue to rank many coarse
        poses by before their colours are rendered.

        Returns:
            ``(T_wo (4, 4) centred, silhouette estimate in [0, 1])`` (the input and 0 when less than 5 pixels are seen).
        """
        T = np.asarray(T_wo, float).copy()
        d_r, m_r = self._render_geometry(T)
        seen = self.seen_mask(d_r, m_r)
        ys, xs = np.nonzero(seen)
        ys_o, xs_o = np.nonzero(self.mask)
        if len(ys) < 5 or not len(ys_o):
            return T, 0.0
        dx, dy = xs_o.mean() - xs.mean(), ys_o.mean() - ys.mean()
        T[:3, 3] += self._image_shift(T, dx, dy)
        h, w = seen.shape
        ys, xs = ys + int(round(dy)), xs + int(round(dx))
        ok = (ys >= 0) & (ys < h) & (xs >= 0) & (xs < w)
        on = self.mask[ys[ok], xs[ok]]
        inter = int(on.sum())
        union = int(self.mask.sum()) + int((~on).sum())
        sil = inter / union if union else 0.0
        return T, sil * max(1.0 - self.outside_fraction(T) - self.below_floor_fraction(T), 0.0)

    def refine_translation(self, T_wo: np.ndarray, ray_range: float = 0.05, ray_steps: int = 11,
                           rounds: int = 2, max_sweeps: int = 4,
                           scorer: BatchScorer | None = None) -> tuple[np.ndarray, RenderScore]:
        """Moves ``T_wo`` along the viewing ray and in the image plane to maximise the score.

        A coordinate search: ``ray_steps`` offsets along the ray through the object origin
        within ``±ray_range`` [m], then image-plane shifts of 2 and 1 full-resolution pixels;
        each round the ray span shrinks threefold and the shifts halve. The rotation is kept.
        Each shift size sweeps at most ``max_sweeps`` times; ``scorer`` scores each sweep's poses
        at once (``_sweep``).

        Returns:
            ``(T_wo (4, 4), RenderScore)`` of the best pose found (the input if nothing beats it).
        """
        T_best = np.asarray(T_wo, float).copy()
        s_best = self.score(T_best)
        R_wc = self.camera.T_wc[:3, :3]
        cam_pos = self.camera.T_wc[:3, 3]
        f = float(self.camera.K[0, 0])
        for k in range(rounds):
            ray = T_best[:3, 3] - cam_pos
            dist = float(np.linalg.norm(ray))
            ray /= dist
            span = ray_range / (3.0 ** k)
            T_ray, s_ray = T_best, s_best
            scan = []
            for s in np.linspace(-span, span, ray_steps):
                T = T_best.copy()
                T[:3, 3] = T_best[:3, 3] + s * ray
                scan.append(T)
            for T, sc in zip(scan, self._scores(scan, scorer), strict=True):
                if sc.total > s_ray.total + 1e-6:
                    T_ray, s_ray = T, sc
            T_best, s_best = T_ray, s_ray
            px = dist / (f / self.scale)  # metres per full-resolution pixel at the object
            for step in (2.0 * px / (2 ** k), 1.0 * px / (2 ** k)):
                def shifted(T: np.ndarray, move: tuple[int, float], step=step) -> np.ndarray:
                    axis, sign = move
                    T = T.copy()
                    T[:3, 3] += sign * step * R_wc[:, axis]
                    return T

                moves = [(axis, sign) for axis in (0, 1) for sign in (-1.0, 1.0)]
                improved, sweeps, back = True, 0, None
                while improved and sweeps < max_sweeps:
                    sweeps += 1
                    T_best, s_best, improved, back = self._sweep(T_best, s_best, moves, back, shifted, scorer)
        return T_best, s_best

    def refine_rotation(self, T_wo: np.ndarray, centre_o: np.ndarray, axes_o: np.ndarray,
                        steps_deg: tuple[float, ...] = (8.0, 4.0, 2.0, 1.0),
                        max_sweeps: int = 3, scorer: BatchScorer | None = None) -> tuple[np.ndarray, RenderScore]:
        """Coordinate search over small turns about ``axes_o`` through ``centre_o`` (``(3, K)`` columns, object frame).

        Texture fixes the turn about an axis of geometric symmetry, which the depth fit leaves free.
        Each step [deg] sweeps all axes and signs until nothing improves, at most ``max_sweeps``
        times (a longer drift is left to the next, finer step); ``scorer`` as in ``refine_translation``.

        Returns:
            ``(T_wo (4, 4), RenderScore)`` of the best pose found.
        """
        from scipy.spatial.transform import Rotation

        T_best = np.asarray(T_wo, float).copy()
        s_best = self.score(T_best)
        for step in steps_deg:
            def turned(T: np.ndarray, move: tuple[int, float], step=step) -> np.ndarray:
                k, sign = move
                R = Rotation.from_rotvec(np.radians(sign * step) * axes_o[:, k]).as_matrix()
                D = np.eye(4)
                D[:3, :3] = R
                D[:3, 3] = centre_o[:, k] - R @ centre_o[:, k]
                return T @ D

            moves = [(k, sign) for k in range(axes_o.shape[1]) for sign in (-1.0, 1.0)]
            improved, sweeps, back = True, 0, None
            while improved and sweeps < max_sweeps:
                sweeps += 1
                T_best, s_best, improved, back = self._sweep(T_best, s_best, moves, back, turned, scorer)
        return T_best, s_best

    def _scores(self, poses: list[np.ndarray], scorer: BatchScorer | None = None) -> list[RenderScore]:
        """``score`` of each pose: here one by one, or by ``scorer`` (the poses at once, in other
        processes too); the latter's scores are kept as this renderer's own (they are the same)."""
        if scorer is None:
            return [self.score(T) for T in poses]
        out = scorer.score_many(poses)
        for T, sc in zip(poses, out, strict=True):
            self._scores_by_key.setdefault(self._score_key(T), sc)
        return out

    def _sweep(self, T_best: np.ndarray, s_best: RenderScore, moves: list[tuple[int, float]],
               back: tuple[int, float] | None, apply,
               scorer: BatchScorer | None = None) -> tuple[np.ndarray, RenderScore, bool, tuple | None]:
        """One sweep of a coordinate search: each of ``moves`` in turn (``apply(T, move)``), taken when it
        improves the score; ``back`` (the move undoing the last one taken: the pose it left, which
        scored lower) is skipped.

        With a ``scorer`` the remaining moves are scored at once from the current pose and the
        first that improves is taken, then the rest again from there: the same moves taken, the
        same poses, as one at a time.

        Returns:
            ``(T_best, s_best, improved, back)``.
        """
        improved = False
        i = 0
        while i < len(moves):
            todo = [j for j in range(i, len(moves)) if moves[j] != back]
            if not todo:
                break
            if scorer is None:
                todo = todo[:1]
            poses = [apply(T_best, moves[j]) for j in todo]
            scores = self._scores(poses, scorer)
            hit = next((n for n, sc in enumerate(scores) if sc.total > s_best.total + 1e-6), None)
            if hit is None:
                if scorer is not None:
                    break
                i = todo[0] + 1
                continue
            axis, sign = moves[todo[hit]]
            T_best, s_best, improved, back = poses[hit], scores[hit], True, (axis, -sign)
            i = todo[hit] + 1
        return T_best, s_best, improved, back
