import numpy as np
import pytest

import imengine_core
import imengine_core.assets.grasp  # noqa: F401
from imengine_core.assets.registry import build_asset
from imengine_core.evaluation.functional import INDEX, MIDDLE, RING, THUMB, GraspContacts, functional_score


@pytest.fixture(scope="module")
def sprayer(cache_dir):
    return build_asset("trigger_sprayer", None, cache_dir).annotations


def contacts(points, fingers, tips, lifted=True):
    return GraspContacts(np.array(points, float), np.array(fingers), np.array(tips, bool), lifted)


def test_lift_without_index_on_trigger_is_not_functional(sprayer):
    grip = sprayer.regions["neck_grip"].center
    head = sprayer.regions["head"].center
    c = contacts([grip + [-0.015, 0, 0], grip + [0, 0.015, 0], head + [0, 0.016, 0.03]],
                 [THUMB, MIDDLE, INDEX], [True, True, True])
    r = functional_score("trigger_sprayer", c, sprayer)
    assert c.lifted and not r.functional


def test_index_on_trigger_is_functional_and_needs_lift(sprayer):
    trig = sprayer.regions["trigger"]
    p = trig.center + trig.R @ np.array([trig.half_extents[0], 0, 0])  # on the trigger's face
    c = contacts([p, sprayer.regions["neck_grip"].center], [INDEX, RING], [True, True])
    assert functional_score("trigger_sprayer", c, sprayer).functional
    c2 = contacts(c.points_o, c.finger, c.is_tip, lifted=False)
    assert not functional_score("trigger_sprayer", c2, sprayer).functional


def test_wine_glass_base_only_fails(cache_dir):
    ann = build_asset("wine_glass", None, cache_dir).annotations
    base = ann.regions["base"].center + np.array([0.0, 0.03, 0.0])  # on the foot, away from the stem
    assert not functional_score("wine_glass", contacts([base], [THUMB], [True]), ann).functional
    stem = ann.regions["stem"].center
    assert functional_score("wine_glass", contacts([stem], [INDEX], [True]), ann).functional


def test_unknown_category_is_named():
    with pytest.raises(ValueError, match="grasp_category"):
        functional_score("teapot", contacts(np.zeros((0, 3)), [], []), None)
