"""Arm-hand grasp episodes (xArm7 + ShadowHand) in Zarr, in diffusion_policy's ReplayBuffer layout.

The same layout as ``dataset.episodes`` (concatenated time-first ``data/``, ``meta/episode_ends``,
``meta/scene_id``, one episode per scene id, atomic group swap), in its own group because
the action and state widths differ from the gripper episodes'::

    arm_hand_episodes/data/<key>
    arm_hand_episodes/meta/episode_ends   (E,) int64
    arm_hand_episodes/meta/scene_id       (E,) str

Data keys: ``timestamp (T,)`` [s], ``joint_pos (T, 7)`` and ``joint_vel (T, 7)`` of the arm
[rad, rad/s], ``hand_joint_pos (T, nq)`` [rad] (the ShadowHand's grasp joints),
``action (T, 7 + na)`` (commanded arm joints and hand servo targets [rad]), ``ee_pose (T, 7)``
(palm position [m] + quaternion w, x, y, z), ``object_pose (T, 7)``, ``gripper (T,)`` (the
hand's closing fraction, 0 at the pre-grasp, 1 at the closed grasp).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .episodes import DATA_KEYS, Episode, EpisodeError, EpisodeStore, read_episodes, write_episodes

GROUP = "arm_hand_episodes"
ARM_HAND_KEYS = (*DATA_KEYS, "hand_joint_pos")


def validate_arm_hand_episode(ep: Episode) -> None:
    """Raises ``EpisodeError`` naming the field that is missing, unknown or of the wrong length/width."""
    if not ep.scene_id:
        raise EpisodeError("episode scene_id must be a non-empty string")
    for k in ARM_HAND_KEYS:
        if k not in ep.data:
            raise EpisodeError(f"arm-hand episode '{ep.scene_id}': missing data '{k}'")
    unknown = set(ep.data) - set(ARM_HAND_KEYS)
    if unknown:
        raise EpisodeError(f"arm-hand episode '{ep.scene_id}': unknown data {sorted(unknown)}")
    T = ep.length
    if T == 0:
        raise EpisodeError(f"arm-hand episode '{ep.scene_id}': empty")
    for k, a in ep.data.items():
        if len(a) != T:
            raise EpisodeError(f"arm-hand episode '{ep.scene_id}': '{k}' has {len(a)} steps, timestamp has {T}")
    widths = {"joint_pos": 7, "joint_vel": 7, "ee_pose": 7, "object_pose": 7}
    for k, w in widths.items():
        if ep.data[k].shape != (T, w):
            raise EpisodeError(f"arm-hand episode '{ep.scene_id}': '{k}' must be ({T}, {w}), got {ep.data[k].shape}")
    if ep.data["action"].ndim != 2 or ep.data["action"].shape[1] <= 7:
        raise EpisodeError(f"arm-hand episode '{ep.scene_id}': 'action' must be (T, 7 + hand actuators), "
                           f"got {ep.data['action'].shape}")


def arm_hand_episode(scene_id: str, replay) -> Episode:
    """An episode from a ``trajectory.arm_hand.ArmHandReplay``."""
    data = {
        "timestamp": replay.t, "joint_pos": replay.q, "joint_vel": replay.qd, "hand_joint_pos": replay.hand_q,
        "action": replay.action, "ee_pose": replay.ee_pose, "object_pose": replay.object_pose,
        "gripper": replay.closure,
    }
    ep = Episode(scene_id, {k: np.asarray(v) for k, v in data.items()})
    validate_arm_hand_episode(ep)
    return ep


def read_arm_hand_episodes(root: str | os.PathLike) -> EpisodeStore:
    """Reads and checks ``root/arm_hand_episodes``; an absent group reads as empty."""
    store = read_episodes(root, GROUP)
    if store.episode_ends.size and "hand_joint_pos" not in store.data:
        raise EpisodeError(f"{Path(root) / GROUP}/data/hand_joint_pos is missing")
    return store


def write_arm_hand_episodes(root: str | os.PathLike, new: list[Episode]) -> EpisodeStore:
    """Adds ``new`` episodes to ``root/arm_hand_episodes``, replacing any with the same scene id.

    The group is rebuilt beside the old one and swapped in by renames, so a killed writer
    leaves the old group or the new one.
    """
    for e in new:
        validate_arm_hand_episode(e)
    replaced = {e.scene_id for e in new}
    kept = [e for e in read_arm_hand_episodes(root).episodes() if e.scene_id not in replaced]
    widths = {e.data["action"].shape[1] for e in kept + list(new)}
    if len(widths) > 1:
        raise EpisodeError(f"{GROUP}/data/action: episodes of different widths {sorted(widths)}")
    return write_episodes(root, new, GROUP, validate_arm_hand_episode)
