"""Renderers sharing the thread's GL context render exactly what renderers with their own contexts render."""

import numpy as np

from imengine_core.sim.render import SceneRenderer, shared_gl_context
from imengine_core.sim.scene import SceneLayout, SceneObject, build_spec, compile_scene

from .conftest import T_WA, layout_for


def _views(r: SceneRenderer, camera) -> tuple:
    v = r.render(camera)
    return v.rgb, v.depth, v.seg, *r.render_geometry(camera)


def test_shared_context_renders_bit_identical(goal_scene):
    g = goal_scene
    cam = g.camera
    lay = layout_for(g.target, g.anchor, g.T_wo_goal)
    sim_a = compile_scene(lay, build_spec(lay, offscreen=(cam.width, cam.height)))
    # Another model with another buffer size, rendering in between in the same context.
    only = SceneLayout(objects=[SceneObject("anchor", g.anchor, T_WA, fixed=True)], table=None)
    sim_b = compile_scene(only, build_spec(only, offscreen=(cam.width + 40, cam.height + 40)))
    with SceneRenderer(sim_a, own_context=True) as own:
        ref = _views(own, cam)
    gl = shared_gl_context()
    assert shared_gl_context() is gl  # one per thread
    with SceneRenderer(sim_a) as a, SceneRenderer(sim_b) as b:
        assert a._gl is gl and b._gl is gl
        first = _views(a, cam)
        other = b.render(cam)
        again = _views(a, cam)
    assert (other.seg > 0).sum() > 100 and (ref[2] > 0).sum() > 100
    for x, y, z in zip(ref, first, again, strict=True):
        assert np.array_equal(x, y) and np.array_equal(x, z)
    # Closing a sharing renderer leaves the context usable for the next one.
    with SceneRenderer(sim_a) as a2:
        for x, y in zip(ref, _views(a2, cam), strict=True):
            assert np.array_equal(x, y)


def test_each_thread_has_its_own_context():
    import threading

    seen = []
    t = threading.Thread(target=lambda: seen.append(shared_gl_context()))
    t.start()
    t.join()
    assert seen and seen[0] is not shared_gl_context()


def test_flat_pass_in_its_own_buffer_is_bit_identical(goal_scene):
    """Depth and segmentation from the single-sample buffer equal those from the multisampled one."""
    g = goal_scene
    cam = g.camera
    lay = layout_for(g.target, g.anchor, g.T_wo_goal)
    sim = compile_scene(lay, build_spec(lay, offscreen=(cam.width, cam.height)))
    with SceneRenderer(sim) as r:
        assert r._ctx_flat is not r._ctx  # multisampled scenes get a single-sample buffer
        new = _views(r, cam)
        flat = r._ctx_flat
        r._ctx_flat = r._ctx  # the flat pass drawn in the multisampled buffer
        try:
            old = _views(r, cam)
        finally:
            r._ctx_flat = flat
    assert (new[2] > 0).sum() > 100
    for x, y in zip(new, old, strict=True):
        assert np.array_equal(x, y)
