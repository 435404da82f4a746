"""The render-and-compare caches return what rendering and scoring a pose again returns."""


from imengine_core.geometry.se3 import make_T
from imengine_core.perception.render_compare import HypothesisRenderer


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
