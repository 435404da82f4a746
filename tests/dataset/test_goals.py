import numpy as np

from imengine_core.dataset.goals import read_goals, write_goal
from imengine_core.geometry.se3 import make_T


def test_goals_are_keyed_by_scene_id(tmp_path):
    root = tmp_path / "dataset.zarr"
    assert len(read_goals(root)["scene_id"]) == 0
    write_goal(root, "mug-0", "mug_on_tree", make_T(t=[0, 0, 0.3]), np.eye(4), 0.001, 0.2)
    write_goal(root, "tube-0", "tube_in_rack", make_T(t=[0, 0, 0.1]), np.eye(4), 0.002, 0.4)
    write_goal(root, "mug-0", "mug_on_tree", make_T(t=[0, 0, 0.31]), np.eye(4), 0.003, 0.1)  # replaces
    g = read_goals(root)
    assert sorted(g["scene_id"]) == ["mug-0", "tube-0"]
    i = list(g["scene_id"]).index("mug-0")
    assert g["T_wo"][i][2, 3] == 0.31 and g["translation_drift"][i] == 0.003
    assert g["T_wo"].shape == (2, 4, 4)
    assert not any(p.name.startswith(".") for p in root.iterdir())  # no temp groups left behind
