import numpy as np

from imengine_core.assets.registry import build_asset
from imengine_core.geometry.se3 import make_T
from imengine_core.physics.grasp_preview import grasp_views
from imengine_core.robots.shadow_hand import load_shadow_hand
from imengine_core.sim.layout import resting_pose
from imengine_core.sim.preview import render_layout
from imengine_core.sim.scene import SceneLayout, SceneObject, Table
from imengine_core.sim.view import ViewSettings, objects_aabb, select_view


def test_grasp_views_draw_the_robot_hand_over_the_object(cache_dir):
    asset = build_asset("spray_bottle", None, cache_dir=cache_dir)
    T_wo = resting_pose(asset, 0.0, np.zeros(2))
    layout = SceneLayout([SceneObject("object", asset, T_wo)], table=Table())
    cam = select_view(objects_aabb(layout), ViewSettings(width=320, height=240))
    hand = load_shadow_hand()
    # The palm beside the bottle, fingers up, facing it: in view of the scene's camera.
    top = objects_aabb(layout)[1]
    T_wr = make_T(np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]), [0.06, 0.0, 0.5 * top[2]])
    q = np.clip(np.zeros(len(hand.finger_joints)), hand.q_lower, hand.q_upper)
    scene_rgb, close_rgb = grasp_views(hand, asset, T_wo, T_wr, q, cam)
    assert scene_rgb.shape == (240, 320, 3) and close_rgb.shape == (360, 480, 3)
    without = render_layout(layout, cam)
    changed = np.abs(scene_rgb.astype(int) - without.astype(int)).max(axis=2) > 30
    assert changed.sum() > 300  # the hand, where the table or the bottle was
    assert close_rgb.std() > 10  # the close view is framed on something
