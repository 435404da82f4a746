"""Robot episodes in Zarr, in diffusion_policy's ReplayBuffer layout, keyed by scene id.

Layout under the dataset root (a Zarr 3 directory store)::

    episodes/data/<key>          time-first arrays, all episodes concatenated
    episodes/meta/episode_ends   (E,) int64, cumulative end index of each episode
    episodes/meta/scene_id       (E,) str, the scene each episode belongs to

Data keys: ``timestamp (T,)`` [s], ``joint_pos (T, 7)`` [rad], ``joint_vel (T, 7)``
[rad/s], ``action (T, 8)`` (commanded joints + gripper), ``ee_pose (T, 7)`` and
``object_pose (T, 7)`` (position [m] + quaternion w, x, y, z), ``gripper (T,)``, and
optionally ``camera_third`` / ``camera_wrist (T, 224, 224, 3) uint8``. Arrays are
chunked along time and Blosc/zstd compressed.

Writes rebuild the whole ``episodes`` group in a temporary sibling folder and swap it
in with renames, so a killed writer leaves the old group or the new one. A scene id
appears at most once: writing it again replaces its episode. The rebuild reads all
episodes into memory, which suits datasets of thousands of short episodes; a larger
store would append chunks in place instead.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, cast

import numpy as np
import zarr
from zarr.codecs import BloscCodec, BloscShuffle, ZstdCodec

from ..errors import ImEngineError
from .zarr_groups import read_array, replace_group

GROUP = "episodes"
DATA_KEYS = ("timestamp", "joint_pos", "joint_vel", "action", "ee_pose", "object_pose", "gripper")
FRAME_KEYS = ("camera_third", "camera_wrist")
FRAME_SIZE = 224
TIME_CHUNK = 1024
FRAME_CHUNK = 32


class EpisodeError(ImEngineError, ValueError):
    """A malformed episode or a store that breaks the layout's invariants."""


@dataclass
class Episode:
    """One episode: ``scene_id`` and its time-first arrays (``DATA_KEYS`` plus optional ``FRAME_KEYS``)."""

    scene_id: str
    data: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def length(self) -> int:
        return len(self.data["timestamp"])

    def validate(self) -> None:
        """Raises ``EpisodeError`` naming the field that is missing or of the wrong length/shape."""
        if not self.scene_id:
            raise EpisodeError("episode scene_id must be a non-empty string")
        for k in DATA_KEYS:
            if k not in self.data:
                raise EpisodeError(f"episode '{self.scene_id}': missing data '{k}'")
        unknown = set(self.data) - set(DATA_KEYS) - set(FRAME_KEYS)
        if unknown:
            raise EpisodeError(f"episode '{self.scene_id}': unknown data {sorted(unknown)}")
        T = self.length
        if T == 0:
            raise EpisodeError(f"episode '{self.scene_id}': empty")
        for k, a in self.data.items():
            if len(a) != T:
                raise EpisodeError(f"episode '{self.scene_id}': '{k}' has {len(a)} steps, timestamp has {T}")
        for k in FRAME_KEYS:
            if k in self.data and (self.data[k].shape[1:] != (FRAME_SIZE, FRAME_SIZE, 3)
                                   or self.data[k].dtype != np.uint8):
                raise EpisodeError(f"episode '{self.scene_id}': '{k}' must be (T, 224, 224, 3) uint8, "
                                   f"got {self.data[k].shape} {self.data[k].dtype}")


def episode_from_replay(scene_id: str, replay, frames: dict[str, np.ndarray] | None = None) -> Episode:
    """An ``Episode`` from a ``trajectory.replay.ReplayResult`` (and optional camera frames)."""
    data = {
        "timestamp": replay.t, "joint_pos": replay.q, "joint_vel": replay.qd, "action": replay.action,
        "ee_pose": replay.ee_pose, "object_pose": replay.object_pose, "gripper": replay.gripper,
    }
    data.update(frames or {})
    ep = Episode(scene_id, {k: np.asarray(v) for k, v in data.items()})
    ep.validate()
    return ep


@dataclass
class EpisodeStore:
    """All episodes as read: concatenated ``data``, cumulative ``episode_ends``, ``scene_ids``."""

    data: dict[str, np.ndarray]
    episode_ends: np.ndarray
    scene_ids: list[str]

    def episode(self, scene_id: str) -> Episode:
        if scene_id not in self.scene_ids:
            raise EpisodeError(f"no episode for scene '{scene_id}'")
        i = self.scene_ids.index(scene_id)
        a = 0 if i == 0 else int(self.episode_ends[i - 1])
        b = int(self.episode_ends[i])
        return Episode(scene_id, {k: v[a:b] for k, v in self.data.items()})

    def episodes(self) -> list[Episode]:
        return [self.episode(s) for s in self.scene_ids]


def check_invariants(data: dict[str, np.ndarray], episode_ends: np.ndarray, scene_ids: list[str]) -> None:
    """Raises ``EpisodeError`` unless every array has ``episode_ends[-1]`` steps, ends increase and ids are unique."""
    ends = np.asarray(episode_ends)
    if len(ends) != len(scene_ids):
        raise EpisodeError(f"episodes/meta: {len(ends)} episode_ends but {len(scene_ids)} scene_id entries")
    if len(ends) and (ends[0] <= 0 or np.any(np.diff(ends) <= 0)):
        raise EpisodeError(f"episodes/meta/episode_ends must be strictly increasing and positive, got {ends}")
    if len(set(scene_ids)) != len(scene_ids):
        dup = sorted({s for s in scene_ids if scene_ids.count(s) > 1})
        raise EpisodeError(f"episodes/meta/scene_id has duplicates: {dup}")
    total = int(ends[-1]) if len(ends) else 0
    for k, a in data.items():
        if len(a) != total:
            raise EpisodeError(f"episodes/data/{k} has {len(a)} steps but episode_ends[-1] is {total}")
    if total:
        for k in DATA_KEYS:
            if k not in data:
                raise EpisodeError(f"episodes/data/{k} is missing")


def read_episodes(root: str | os.PathLike, group: str = GROUP) -> EpisodeStore:
    """Reads and checks ``root/<group>`` (default ``episodes``); an absent group reads as empty."""
    path = Path(root) / group
    if not (path / "zarr.json").is_file():
        return EpisodeStore({}, np.zeros(0, np.int64), [])
    g = zarr.open_group(str(path), mode="r")
    try:
        ends = np.asarray(read_array(g, "meta/episode_ends"), np.int64)
        ids = [str(s) for s in read_array(g, "meta/scene_id")]
        dg = cast(zarr.Group, g["data"])
        data = {k: read_array(dg, k) for k in dg.array_keys()}
    except KeyError as e:
        raise EpisodeError(f"{path}: missing {e}") from e
    check_invariants(data, ends, ids)
    return EpisodeStore(data, ends, ids)


def _chunks(key: str, a: np.ndarray) -> tuple[int, ...]:
    t = FRAME_CHUNK if key in FRAME_KEYS else TIME_CHUNK
    return (max(1, min(t, len(a))), *a.shape[1:])


def _fill_group(g: zarr.Group, episodes: list[Episode]) -> None:
    comp = [BloscCodec(cname="zstd", clevel=5, shuffle=BloscShuffle.shuffle)]
    dg, mg = g.create_group("data"), g.create_group("meta")
    keys = sorted(set().union(*[e.data.keys() for e in episodes])) if episodes else list(DATA_KEYS)
    for k in keys:
        missing = [e.scene_id for e in episodes if k not in e.data]
        if missing:
            raise EpisodeError(f"episodes/data/{k}: present for some episodes but not for {missing}")
        a = np.concatenate([e.data[k] for e in episodes]) if episodes else np.zeros((0,))
        dg.create_array(k, data=a, chunks=_chunks(k, a), compressors=comp)
    ends = np.cumsum([e.length for e in episodes]).astype(np.int64)
    mg.create_array("episode_ends", data=ends, chunks=(max(1, len(ends)),), compressors=comp)
    sid = mg.create_array("scene_id", shape=(len(episodes),), dtype=str, chunks=(max(1, len(episodes)),),
                          compressors=[ZstdCodec(level=3)])
    if episodes:
        sid[:] = np.array([e.scene_id for e in episodes], dtype=object)


def write_episodes(root: str | os.PathLike, new: list[Episode], group: str = GROUP,
                   validate: Callable[[Episode], None] = Episode.validate) -> EpisodeStore:
    """Adds ``new`` episodes to ``root/<group>``, replacing any with the same scene id; returns the store.

    ``validate`` checks each new episode (raises ``EpisodeError``). The group is rebuilt
    beside the old one and swapped in by renames (``zarr_groups.replace_group``).
    """
    for e in new:
        validate(e)
    ids = [e.scene_id for e in new]
    if len(set(ids)) != len(ids):
        raise EpisodeError(f"scene ids written twice in one call: {ids}")
    old = read_episodes(root, group)
    episodes = [e for e in old.episodes() if e.scene_id not in set(ids)] + list(new)
    replace_group(root, group, lambda g: _fill_group(g, episodes))
    return read_episodes(root, group)


def write_episode(root: str | os.PathLike, episode: Episode) -> EpisodeStore:
    """``write_episodes`` for one episode."""
    return write_episodes(root, [episode])
