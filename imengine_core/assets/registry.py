"""Generator registry: asset kinds by name, each with a pydantic params model.

A generator is a pure function ``params -> AssetDesign``. ``build_asset`` validates
the params, runs the generator, convex-decomposes the collision pieces (cached)
and returns an ``Asset``.
"""

from __future__ import annotations

import hashlib
import inspect
import json
from dataclasses import dataclass
from typing import Any, Callable, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from ..errors import AssetError
from .asset import Asset, AssetDesign
from .collision import decompose

Role = Literal["goal_target", "goal_anchor", "grasp_object", "any"]


class AssetParams(BaseModel):
    """Base class of generator params: strict keys, numbers with ranges (``Field(ge=, le=)``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    @classmethod
    def sample(cls, rng: np.random.Generator) -> "AssetParams":
        """Draws every numeric field uniformly within its declared range."""
        values: dict[str, Any] = {}
        for name, f in cls.model_fields.items():
            lo = hi = None
            for meta in f.metadata:
                lo = getattr(meta, "ge", lo) if getattr(meta, "ge", None) is not None else lo
                hi = getattr(meta, "le", hi) if getattr(meta, "le", None) is not None else hi
            if lo is not None and hi is not None and f.annotation in (float, int):
                v = rng.uniform(lo, hi)
                values[name] = int(round(v)) if f.annotation is int else round(float(v), 4)
        return cls(**values)


@dataclass(frozen=True)
class Generator:
    kind: str
    params_model: type[AssetParams]
    fn: Callable[[Any], AssetDesign]
    role: Role
    description: str


_REGISTRY: dict[str, Generator] = {}


def register(kind: str, params_model: type[AssetParams], role: Role = "any", description: str = ""):
    """Decorator registering ``fn(params) -> AssetDesign`` under ``kind``."""

    def deco(fn):
        if kind in _REGISTRY:
            raise AssetError(f"asset kind '{kind}' registered twice")
        _REGISTRY[kind] = Generator(kind, params_model, fn, role, description or (fn.__doc__ or "").strip())
        return fn

    return deco


def _ensure_loaded() -> None:
    # Importing the generator packages registers their kinds.
    from . import goal, grasp, mesh_asset  # noqa: F401


def registry() -> dict[str, Generator]:
    _ensure_loaded()
    return dict(_REGISTRY)


def get_generator(kind: str) -> Generator:
    reg = registry()
    if kind not in reg:
        raise AssetError(f"unknown asset '{kind}'; known assets: {', '.join(sorted(reg))}")
    return reg[kind]


def validate_params(kind: str, params: dict | None) -> AssetParams:
    """Validates ``params`` for ``kind``; raises ``AssetError`` naming the bad field."""
    gen = get_generator(kind)
    try:
        return gen.params_model(**(params or {}))
    except ValidationError as e:
        err = e.errors()[0]
        loc = ".".join(str(x) for x in err["loc"])
        raise AssetError(f"bad params for asset '{kind}': {loc}: {err['msg']}", ) from None


def asset_key(kind: str, params: AssetParams) -> str:
    """Hash of generator name, generator source and params: the asset's cache key."""
    gen = get_generator(kind)
    module = inspect.getmodule(gen.fn)
    assert module is not None  # a registered generator is defined in a module
    src = inspect.getsource(module)
    blob = json.dumps({"kind": kind, "params": params.model_dump(mode="json"), "src": src}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def build_asset(kind: str, params: dict | AssetParams | None = None, cache_dir: str | None = None) -> Asset:
    """Builds the asset ``kind`` from ``params``.

    Args:
        kind: a registered asset kind.
        params: generator params (dict or the params model); defaults fill the rest.
        cache_dir: folder for the convex-decomposition cache (default ``$IMENGINE_CACHE``
            or ``~/.cache/imengine``).
    """
    p = params if isinstance(params, AssetParams) else validate_params(kind, params)
    gen = get_generator(kind)
    design = gen.fn(p)
    if not isinstance(design, AssetDesign):
        raise AssetError(f"generator '{kind}' returned {type(design).__name__}, expected AssetDesign")
    collision = []
    for part in design.collision:
        collision.extend([part.mesh] if part.convex else decompose(part.mesh, cache_dir=cache_dir))
    return Asset(
        kind=kind,
        params=p.model_dump(mode="json"),
        key=asset_key(kind, p),
        visual=design.visual,
        collision=collision,
        mass=float(design.mass),
        annotations=design.annotations,
        rest_rotation=np.asarray(design.rest_rotation, dtype=float),
    )
