"""Zarr episodes: ReplayBuffer layout, keyed by scene id, atomic rebuilds, invariant checks."""

import numpy as np
import pytest
import zarr

from imengine_core.dataset.episodes import (
    DATA_KEYS,
    Episode,
    EpisodeError,
    read_episodes,
    write_episode,
    write_episodes,
)


def _episode(scene_id, T, seed=0, frames=False):
    rng = np.random.default_rng(seed)
    shapes = {"timestamp": (T,), "joint_pos": (T, 7), "joint_vel": (T, 7), "action": (T, 8),
              "ee_pose": (T, 7), "object_pose": (T, 7), "gripper": (T,)}
    data = {k: rng.normal(size=s) for k, s in shapes.items()}
    data["timestamp"] = np.arange(T) * 0.02
    if frames:
        data["camera_third"] = rng.integers(0, 255, (T, 224, 224, 3), dtype=np.uint8)
        data["camera_wrist"] = rng.integers(0, 255, (T, 224, 224, 3), dtype=np.uint8)
    return Episode(scene_id, data)


def test_round_trip_with_consistent_lengths(tmp_path):
    root = tmp_path / "dataset.zarr"
    a, b = _episode("goal_000", 30, 1), _episode("goal_001", 45, 2)
    write_episodes(root, [a, b])
    st = read_episodes(root)
    assert st.scene_ids == ["goal_000", "goal_001"]
    np.testing.assert_array_equal(st.episode_ends, [30, 75])
    assert all(len(v) == 75 for v in st.data.values()) and set(DATA_KEYS) <= set(st.data)
    for ep in (a, b):
        got = st.episode(ep.scene_id)
        for k in DATA_KEYS:
            np.testing.assert_array_equal(got.data[k], ep.data[k])
    # diffusion_policy's layout, compressed and chunked along time.
    g = zarr.open_group(str(root), mode="r")
    arr = g["episodes/data/joint_pos"]
    assert arr.compressors and arr.chunks[1:] == (7,)
    assert g["episodes/meta/episode_ends"].dtype == np.int64


def test_rewriting_a_scene_replaces_it(tmp_path):
    root = tmp_path / "dataset.zarr"
    write_episode(root, _episode("s1", 10, 1))
    write_episode(root, _episode("s2", 20, 2))
    new = _episode("s1", 7, 3)
    st = write_episode(root, new)
    assert sorted(st.scene_ids) == ["s1", "s2"] and st.episode_ends[-1] == 27
    np.testing.assert_array_equal(st.episode("s1").data["joint_pos"], new.data["joint_pos"])
    assert not [p for p in root.iterdir() if p.name.startswith(".episodes")]  # no temp folders left
    with pytest.raises(EpisodeError, match="twice"):
        write_episodes(root, [_episode("s3", 5), _episode("s3", 6)])


def test_frames_are_stored(tmp_path):
    root = tmp_path / "dataset.zarr"
    ep = _episode("f", 5, 4, frames=True)
    st = write_episode(root, ep)
    np.testing.assert_array_equal(st.episode("f").data["camera_wrist"], ep.data["camera_wrist"])
    with pytest.raises(EpisodeError, match="camera_third"):
        write_episode(root, _episode("g", 5, 5))  # frames for some episodes only
    bad = _episode("h", 5, 6)
    bad.data["camera_third"] = np.zeros((5, 100, 100, 3), np.uint8)
    with pytest.raises(EpisodeError, match="224"):
        write_episode(root, bad)


def test_reader_rejects_a_broken_invariant(tmp_path):
    root = tmp_path / "dataset.zarr"
    write_episodes(root, [_episode("a", 10), _episode("b", 12)])
    g = zarr.open_group(str(root / "episodes"), mode="a")
    g["meta/episode_ends"][:] = np.array([10, 20])  # last end no longer equals the data length
    with pytest.raises(EpisodeError, match="episode_ends"):
        read_episodes(root)
    g["meta/episode_ends"][:] = np.array([10, 22])
    read_episodes(root)
    g["meta/scene_id"][:] = np.array(["a", "a"], dtype=object)
    with pytest.raises(EpisodeError, match="duplicates"):
        read_episodes(root)


def test_episode_with_mismatched_lengths_is_rejected(tmp_path):
    ep = _episode("x", 10)
    ep.data["gripper"] = ep.data["gripper"][:9]
    with pytest.raises(EpisodeError, match="gripper"):
        write_episode(tmp_path / "d.zarr", ep)
