"""Relation predicates: does a settled target pose satisfy its goal task?

Evaluation side (ground truth). A predicate is geometric, computed from the two
assets' annotations and poses, plus what the settled target touches.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..assets.asset import Asset
from ..errors import ImEngineError


@dataclass(frozen=True)
class RelationState:
    """A settled configuration.

    Attributes:
        T_wo: ``(4, 4)`` target pose.
        T_wa: ``(4, 4)`` anchor pose.
        touching: names of what the target is in contact with (``anchor``, ``table``, ``wall``).
    """

    T_wo: np.ndarray
    T_wa: np.ndarray
    touching: frozenset[str] = frozenset()


@dataclass(frozen=True)
class RelationResult:
    ok: bool
    reason: str = ""
    details: dict = field(default_factory=dict)


Predicate = Callable[[Asset, Asset, RelationState], RelationResult]
_PREDICATES: dict[str, Predicate] = {}


def register_predicate(name: str):
    def deco(fn: Predicate) -> Predicate:
        if name in _PREDICATES:
            raise ImEngineError(f"predicate '{name}' registered twice")
        _PREDICATES[name] = fn
        return fn

    return deco


def get_predicate(name: str) -> Predicate:
    from . import predicates  # noqa: F401  (registers the predicates)

    if name not in _PREDICATES:
        raise ImEngineError(f"no predicate for relation '{name}'; known: {', '.join(sorted(_PREDICATES))}")
    return _PREDICATES[name]


def check_relation(name: str, target: Asset, anchor: Asset, state: RelationState) -> RelationResult:
    return get_predicate(name)(target, anchor, state)
