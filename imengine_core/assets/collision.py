"""Convex decomposition of collision geometry with CoACD, cached on disk.

The cache key is the hash of the mesh's vertices and faces and of the CoACD
settings, so a changed generator or params that change the geometry miss the
cache, and an unchanged one never pays for CoACD twice.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from ..errors import AssetError


@dataclass(frozen=True)
class CoacdSettings:
    """CoACD knobs (see ``coacd.run_coacd``); defaults trade a little tightness for speed."""

    threshold: float = 0.05
    max_convex_hull: int = 24
    preprocess_mode: str = "auto"
    preprocess_resolution: int = 40
    resolution: int = 2000
    mcts_iterations: int = 100
    mcts_max_depth: int = 3
    seed: int = 0


def default_cache_dir() -> Path:
    return Path(os.environ.get("IMENGINE_CACHE", Path.home() / ".cache" / "imengine"))


def _key(mesh: trimesh.Trimesh, settings: CoacdSettings) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(repr(sorted(asdict(settings).items())).encode())
    return h.hexdigest()[:24]


def decompose(
    mesh: trimesh.Trimesh, settings: CoacdSettings = CoacdSettings(), cache_dir: str | os.PathLike | None = None
) -> list[trimesh.Trimesh]:
    """Convex pieces of ``mesh`` (object frame) from CoACD, read from the cache when present."""
    if len(mesh.faces) == 0:
        raise AssetError("cannot decompose an empty mesh")
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = cache / "coacd" / f"{_key(mesh, settings)}.npz"
    if path.exists():
        try:
            return _load(path)
        except Exception:  # noqa: BLE001 — a corrupt cache entry, whatever the error, is recomputed
            path.unlink(missing_ok=True)
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), **asdict(settings))
    hulls = [trimesh.Trimesh(np.asarray(v), np.asarray(f), process=True) for v, f in parts]
    hulls = [h for h in hulls if len(h.faces) >= 4 and h.volume > 1e-12]
    if not hulls:
        raise AssetError("convex decomposition returned no pieces")
    _save(path, hulls)
    return hulls


def _save(path: Path, hulls: list[trimesh.Trimesh]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, Any] = {}  # Any: numpy's stub types ``**kwds`` against ``allow_pickle: bool`` too
    for i, h in enumerate(hulls):
        arrays[f"v{i}"] = np.asarray(h.vertices)
        arrays[f"f{i}"] = np.asarray(h.faces)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz")
    os.close(fd)
    np.savez_compressed(tmp, n=len(hulls), **arrays)
    os.replace(tmp, path)  # atomic: concurrent builders never see half a file


def _load(path: Path) -> list[trimesh.Trimesh]:
    with np.load(path) as z:
        n = int(z["n"])
        return [trimesh.Trimesh(z[f"v{i}"], z[f"f{i}"], process=False) for i in range(n)]
