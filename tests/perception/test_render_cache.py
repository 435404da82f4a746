"""The render-and-compare caches return what rendering and scoring a pose again returns."""


from imengine_core.geometry.se3 import make_T
from imengine_core.perception.pose import HypothesisRenderer


def test_cached_score_equals_a_fresh_render(goal_scene):
    g = goal_scene
    args = (g.target, g.camera, g.goal.rgb, g.goal.mask("target"), g.goal.depth, g.s0.depth)
    kw = dict(scene_rgb=g.s0.rgb, depth_smoothing_px=3.0)
    T_off = make_T(t=[0.0, 0.004, 0.0]) @ g.T_wo_goal
    with HypothesisRenderer(*args, **kw) as hr, HypothesisRenderer(*args, **kw) as fresh:
        hr.set_resolution(112)
        fresh.set_resolution(112)
        a = hr.score(g.T_wo_goal)
        n = hr.renders
        assert hr.score(g.T_wo_goal.copy()) == a and hr.renders == n  # a revisit renders nothing
        hr.score(T_off)
        assert hr.renders == n + 1
        assert fresh.score(g.T_wo_goal) == a  # the cached result is the fresh one
        rgb, d, m = hr._render_rgb(g.T_wo_goal)
        assert not rgb.flags.writeable and not d.flags.writeable
        # A new resolution compares other pixels: nothing from the old one is reused.
        hr.set_resolution(200)
        fresh.set_resolution(200)
        b = hr.score(g.T_wo_goal)
        assert hr.renders > n + 1 and b == fresh.score(g.T_wo_goal) and b != a


def test_geometry_render_is_the_colour_render_without_colour(goal_scene):
    import mujoco
    import numpy as np

    g = goal_scene
    T_off = make_T(t=[0.0, 0.004, 0.0]) @ g.T_wo_goal
    with HypothesisRenderer(g.target, g.camera, g.goal.rgb, g.goal.mask("target"), g.goal.depth, g.s0.depth) as hr:
        hr.set_resolution(160)
        hr.sim.set_object_pose("target", g.T_wo_goal)
        mujoco.mj_forward(hr.sim.model, hr.sim.data)
        v = hr.renderer.render(hr.camera)
        d, seg = hr.renderer.render_geometry(hr.camera)
        assert (v.seg == hr.tid).sum() > 100
        assert np.array_equal(v.depth, d) and np.array_equal(v.seg, seg)
        n = hr.renders
        d2, m2 = hr._render_geometry(T_off)
        assert hr.renders == n and hr.geometry_renders == 1
        rgb, d3, m3 = hr._render_rgb(T_off)  # colour was not rendered yet: one colour render
        assert hr.renders == n + 1 and np.array_equal(d2, d3) and np.array_equal(m2, m3)
        hr._render_geometry(T_off)  # the colour render serves geometry too
        assert hr.geometry_renders == 1


def test_windowed_cues_equal_the_whole_crop(goal_scene):
    """Composite cost and expected depth, computed round the silhouette only, equal the whole-crop formulas."""
    import cv2
    import numpy as np

    g = goal_scene
    T_off = make_T(t=[0.0, 0.006, 0.003]) @ g.T_wo_goal
    with HypothesisRenderer(g.target, g.camera, g.goal.rgb, g.goal.mask("target"), g.goal.depth, g.s0.depth,
                            scene_rgb=g.s0.rgb, depth_smoothing_px=3.0) as hr:
        hr.set_resolution(200)
        rgb, d_r, m_r = hr._render_rgb(T_off)
        seen = hr.seen_mask(d_r, m_r)
        # Whole-crop composite score.
        region = cv2.dilate((seen | hr.mask).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        cost = np.minimum(np.abs(hr.composite(rgb, seen) - hr.obs_rgb).sum(axis=2), hr.composite_cap)
        ref = 1.0 - cost[region].sum() / hr.bg_cost[region].sum()
        assert hr.composite_score(rgb, seen) == float(np.clip(ref, -1.0, 1.0))
        # Whole-crop expected depth, on the rendered silhouette.
        sd = hr.scene_depth
        comp = np.where(seen, d_r, np.where(sd > 0, sd, d_r)).astype(np.float32)
        r = hr.depth_smoothing_px * hr.scale
        k3 = np.ones((3, 3), np.uint8)
        edges = (cv2.dilate(comp, k3) - cv2.erode(comp, k3)) > 2.0 * hr.depth_tolerance
        n = max(int(round(r)), 1)
        band = cv2.dilate(edges.astype(np.uint8), np.ones((2 * n + 1,) * 2, np.uint8)).astype(bool)
        full = np.where(band, cv2.GaussianBlur(comp, (0, 0), max(r / 1.5, 0.5)), d_r)
        got = hr.expected_depth(d_r, seen)
        assert band[m_r].any() and np.array_equal(got[m_r], full[m_r])


def test_window_round_the_mask_scores_as_the_whole_crop(goal_scene):
    """A pose inside the window scores as on the whole crop; the window renders fewer pixels."""
    g = goal_scene
    T_off = make_T(t=[0.0, 0.003, 0.002]) @ g.T_wo_goal
    args = (g.target, g.camera, g.goal.rgb, g.goal.mask("target"), g.goal.depth, g.s0.depth)
    kw = dict(scene_rgb=g.s0.rgb, depth_smoothing_px=3.0)
    with HypothesisRenderer(*args, **kw) as whole, HypothesisRenderer(*args, **kw) as win:
        whole.set_resolution(200)
        win.set_resolution(200, pad=0.25)
        assert win.camera.width * win.camera.height < 0.7 * whole.camera.width * whole.camera.height
        assert win.scale == whole.scale
        for T in (g.T_wo_goal, T_off):
            a, b = whole.score(T), win.score(T)
            # The same pixels; the shifted frustum changes the rasteriser's colours by a few levels at most.
            assert abs(a.total - b.total) < 1e-3 * abs(a.total)
            assert a.silhouette == b.silhouette and abs(a.depth - b.depth) < 1e-3


def test_centred_silhouette_centres_and_ranks(goal_scene):
    """One depth render gives centre_on_mask's pose and a silhouette cue that prefers the true turn."""
    import numpy as np

    from imengine_core.geometry.se3 import rot_x

    g = goal_scene
    with HypothesisRenderer(g.target, g.camera, g.goal.rgb, g.goal.mask("target"), g.goal.depth, g.s0.depth) as hr:
        hr.set_resolution(112)
        T_off = make_T(t=[0.0, 0.01, 0.005]) @ g.T_wo_goal
        T_c, sil = hr.centred_silhouette(T_off)
        assert np.allclose(T_c, hr.centre_on_mask(T_off))
        n = hr.renders
        _, sil_true = hr.centred_silhouette(g.T_wo_goal)
        _, sil_turned = hr.centred_silhouette(g.T_wo_goal @ make_T(rot_x(np.pi / 2)))
        assert hr.renders == n  # depth renders only
        assert sil_true > 0.8 and sil_true > sil_turned + 0.1
        assert abs(sil_true - hr.score(g.T_wo_goal).silhouette) < 0.05


def test_templates_without_the_table_texture_are_the_same(goal_scene):
    """The templates' table is never in view: leaving its texture out changes no pixel or depth."""
    import numpy as np

    from imengine_core.geometry.hopf import hopf_grid
    from imengine_core.perception.pose import templates

    g = goal_scene
    args = (g.target, float(g.camera.K[0, 0]), 0.6, hopf_grid(6, 8)[::6])
    plain = templates.render_templates(*args, R_wc=g.camera.T_wc[:3, :3])
    build = templates.build_spec
    try:
        templates.build_spec = lambda layout, offscreen, table_texture=True: build(layout, offscreen=offscreen)
        textured = templates.render_templates(*args, R_wc=g.camera.T_wc[:3, :3])
    finally:
        templates.build_spec = build
    for a, b in zip(plain, textured, strict=True):
        assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth) and np.array_equal(a.mask, b.mask)


def test_sweeps_scored_at_once_take_the_same_moves(goal_scene):
    """A ``BatchScorer`` (a sweep's poses scored at once, speculatively) ends where one at a time does."""
    from types import SimpleNamespace

    import numpy as np

    from imengine_core.perception.pose import turn_axes

    g = goal_scene
    args = (g.target, g.camera, g.goal.rgb, g.goal.mask("target"), g.goal.depth, g.s0.depth)
    kw = dict(scene_rgb=g.s0.rgb, depth_smoothing_px=3.0)
    c_o, axes_o = turn_axes(g.target)
    T0 = make_T(t=[0.006, -0.004, 0.003]) @ g.T_wo_goal
    with HypothesisRenderer(*args, **kw) as one, HypothesisRenderer(*args, **kw) as many, \
            HypothesisRenderer(*args, **kw) as other:
        for hr in (one, many, other):
            hr.set_resolution(112)
        batches = []
        scorer = SimpleNamespace(score_many=lambda poses: batches.append(len(poses)) or [other.score(T) for T in poses])
        Ta, sa = one.refine_translation(T0, rounds=1)
        Tb, sb = many.refine_translation(T0, rounds=1, scorer=scorer)
        np.testing.assert_array_equal(Ta, Tb)
        assert sa == sb and not np.allclose(Ta, T0)
        Ta, sa = one.refine_rotation(Ta, c_o, axes_o, steps_deg=(5.0,))
        Tb, sb = many.refine_rotation(Tb, c_o, axes_o, steps_deg=(5.0,), scorer=scorer)
        np.testing.assert_array_equal(Ta, Tb)
        assert sa == sb
        assert max(batches) > 1  # poses went out together
