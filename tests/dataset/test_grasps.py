import numpy as np
import pytest

from imengine_core.dataset.grasps import GraspRow, read_grasps, write_grasp


def row(scene_id, lift=0.18, nq=22, functional=True):
    return GraspRow(scene_id=scene_id, category="paper_cup", object_kind="paper_cup", object_params={"height": 0.1},
                    T_wo=np.eye(4), T_wr=np.eye(4) * 2, q_pre=np.zeros(nq), q_post=np.full(nq, 0.3),
                    lift_height=lift, tip_contacts=np.array([1, 1, 1, 0, 0], bool),
                    contact_counts=np.array([2, 1, 1, 0, 0, 3]), functional=functional,
                    functional_reason="ok", reward=0.7)


def test_rows_keyed_by_scene_id_and_replaced(tmp_path):
    root = tmp_path / "dataset.zarr"
    assert read_grasps(root)["scene_id"].size == 0
    write_grasp(root, row("a", 0.16))
    write_grasp(root, row("b", 0.19, functional=False))
    write_grasp(root, row("a", 0.17))
    g = read_grasps(root)
    assert sorted(g["scene_id"]) == ["a", "b"]
    i = list(g["scene_id"]).index("a")
    assert g["lift_height"][i] == pytest.approx(0.17)
    assert g["q_post"].shape == (2, 22) and g["T_wr"].shape == (2, 4, 4)
    assert g["tip_contacts"].dtype == bool and g["tip_contacts"][i].tolist() == [True, True, True, False, False]
    assert g["functional"].tolist() == [False, True] or g["functional"].tolist() == [True, False]
    assert g["object_params"][i] == '{"height": 0.1}'
    assert not [p for p in root.iterdir() if p.name.startswith(".grasps")]  # no temp groups left


def test_bad_rows_name_the_field(tmp_path):
    with pytest.raises(ValueError, match="T_wr"):
        GraspRow(**{**row("a").__dict__, "T_wr": np.eye(3)})
    write_grasp(tmp_path / "d.zarr", row("a"))
    with pytest.raises(ValueError, match="q_pre"):
        write_grasp(tmp_path / "d.zarr", row("b", nq=20))
