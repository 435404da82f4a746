"""Goal tasks: which target goes with which anchor, where the anchor stands, and
a sampler of physically valid goal poses.

The samplers are ground truth: only the simulated editor and ``evaluation`` may
call them. Perception, physics and trajectory code never do.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import AssetError
from .asset import Asset

# (target, anchor, T_wa, rng) -> T_wo: a goal pose of the target in the world.
GoalSampler = Callable[[Asset, Asset, np.ndarray, np.random.Generator], np.ndarray]
# (anchor) -> T_wa: where the anchor stands (on the table near the origin, or on the wall).
AnchorPlacement = Callable[[Asset], np.ndarray]


@dataclass(frozen=True)
class GoalRelation:
    """A goal relation between a target and a fixed anchor.

    Attributes:
        name: relation name used in manifests (``mug_on_tree``…).
        target_kinds: asset kinds allowed as the target.
        anchor_kinds: asset kinds allowed as the anchor.
        needs_wall: whether the scene has a wall behind the anchor (``Wall`` at x < 0).
        place_anchor: anchor placement ``T_wa``.
        sample_goal: ground-truth sampler of valid goal poses ``T_wo``.
    """

    name: str
    target_kinds: tuple[str, ...]
    anchor_kinds: tuple[str, ...]
    needs_wall: bool
    place_anchor: AnchorPlacement
    sample_goal: GoalSampler


_RELATIONS: dict[str, GoalRelation] = {}


def register_relation(rel: GoalRelation) -> GoalRelation:
    if rel.name in _RELATIONS:
        raise AssetError(f"relation '{rel.name}' registered twice")
    _RELATIONS[rel.name] = rel
    return rel


def relations() -> dict[str, GoalRelation]:
    from . import goal  # noqa: F401  (registers the relations)

    return dict(_RELATIONS)


def get_relation(name: str) -> GoalRelation:
    rels = relations()
    if name not in rels:
        raise AssetError(f"unknown relation '{name}'; known relations: {', '.join(sorted(rels))}")
    return rels[name]
