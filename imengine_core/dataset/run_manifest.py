"""The run manifest ``OUT/manifest.parquet``: one row per scene of a build.

Columns (fixed ones first, then whatever the stages report):

- ``id``, ``task``: the scene id and task (``goal`` | ``grasp``).
- ``status``: ``pending`` | ``succeeded`` | ``failed``.
- ``failed_stage``, ``reason``: the first stage that failed and its error, else empty.
- ``scene_hash``: hash of the scene's manifest entry (a changed scene is a new scene).
- ``spec``: the scene's manifest entry as JSON, so failed scenes can be rerun without
  the original YAML.
- ``code_version``: version of the code that produced the row.
- ``scene_dir``: the scene's folder; ``artifacts``: JSON ``{stage: {name: relative path}}``.
- ``updated_at``: UTC time of the last write.
- ``<stage>_seconds``: compute time of each stage [s]; ``<stage>_<metric>``: metrics.

Every write rewrites the whole file atomically (temp file + rename) under an
exclusive file lock, and rows are upserted by ``id``: a scene never appears twice.
"""

from __future__ import annotations

import fcntl
import io
import json
import threading
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterable, Iterator, Literal

import pandas as pd

from ..atomic import atomic_write_bytes
from ..errors import ImEngineError

MANIFEST_NAME = "manifest.parquet"
STATUSES = ("pending", "succeeded", "failed")
FIXED_COLUMNS = (
    "id", "task", "status", "failed_stage", "reason", "scene_hash", "spec",
    "code_version", "scene_dir", "artifacts", "updated_at",
)
_STRING_COLUMNS = set(FIXED_COLUMNS)
_THREAD_LOCK = threading.Lock()

Format = Literal["table", "json", "csv"]


class RunManifestError(ImEngineError, ValueError):
    """The run manifest cannot be read, or a query over it is invalid."""


def manifest_path(out: str | Path) -> Path:
    """Path of the run manifest inside the output folder ``out``."""
    return Path(out) / MANIFEST_NAME


def empty_manifest() -> pd.DataFrame:
    """A run manifest with no rows and the fixed columns."""
    return pd.DataFrame({c: pd.Series(dtype="string") for c in FIXED_COLUMNS})


def read_run_manifest(out: str | Path) -> pd.DataFrame:
    """Reads ``OUT/manifest.parquet``; an absent file is an empty manifest.

    Raises:
        RunManifestError: the file exists but is not a readable run manifest.
    """
    path = manifest_path(out)
    if not path.exists():
        return empty_manifest()
    try:
        df = pd.read_parquet(path)
    except Exception as e:  # noqa: BLE001 — pyarrow raises several unrelated types for a bad file
        raise RunManifestError(f"{path}: not a readable parquet file: {e}") from None
    missing = [c for c in ("id", "status") if c not in df.columns]
    if missing:
        raise RunManifestError(f"{path}: not a run manifest (missing columns {missing})")
    return df


@contextmanager
def _locked(out: Path) -> Iterator[None]:
    """Exclusive lock over the manifest, between threads and between processes."""
    out.mkdir(parents=True, exist_ok=True)
    with _THREAD_LOCK, open(out / ".manifest.lock", "a+") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def _write(out: Path, df: pd.DataFrame) -> Path:
    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    return atomic_write_bytes(manifest_path(out), buf.getvalue())


def _normalise(row: dict) -> dict:
    if "id" not in row or not row["id"]:
        raise RunManifestError("a run-manifest row needs an 'id'")
    status = row.get("status")
    if status is not None and status not in STATUSES:
        raise RunManifestError(f"row '{row['id']}': status must be one of {STATUSES}, got {status!r}")
    out = {}
    for k, v in row.items():
        if isinstance(v, (dict, list)):
            v = json.dumps(v, sort_keys=True)
        out[k] = v
    out.setdefault("updated_at", datetime.now(timezone.utc).isoformat(timespec="seconds"))
    return out


def upsert_rows(out: str | Path, rows: Iterable[dict], replace: bool = True) -> pd.DataFrame:
    """Inserts or updates rows by ``id`` and rewrites the manifest atomically.

    Args:
        out: the output folder.
        rows: dicts with at least ``id``; dict/list values are stored as JSON strings.
        replace: ``True`` replaces the whole row of an existing id (stale metrics of an
            earlier attempt disappear); ``False`` updates only the given columns.

    Returns:
        The manifest after the write.
    """
    out = Path(out)
    new = [_normalise(r) for r in rows]
    with _locked(out):
        df = read_run_manifest(out)
        by_id = {r["id"]: r for r in df.to_dict("records")}
        for r in new:
            by_id[r["id"]] = dict(r) if replace or r["id"] not in by_id else {**by_id[r["id"]], **r}
        merged = pd.DataFrame(list(by_id.values()))
        for c in FIXED_COLUMNS:
            if c not in merged.columns:
                merged[c] = None
        rest = sorted(c for c in merged.columns if c not in FIXED_COLUMNS)
        merged = merged[list(FIXED_COLUMNS) + rest]
        for c in merged.columns:
            if c in _STRING_COLUMNS:
                merged[c] = merged[c].astype("string")
        _write(out, merged)
        return merged


def query_run_manifest(df: pd.DataFrame, where: str | None = None, columns: list[str] | None = None) -> pd.DataFrame:
    """Selects rows with a pandas ``DataFrame.query`` expression and picks columns.

    Args:
        df: a run manifest.
        where: e.g. ``"task == 'goal' and status == 'failed'"``; ``None`` keeps every row.
        columns: columns to keep, in order; ``None`` keeps all.

    Raises:
        RunManifestError: the expression does not parse or names an unknown column, or a
            requested column does not exist. The message lists the columns.
    """
    cols = ", ".join(df.columns)
    if where:
        try:
            res = df.query(where, engine="python")
        except Exception as e:  # noqa: BLE001 — the user's expression may raise any type; all are a bad --where
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise RunManifestError(f"bad --where expression {where!r}: {msg}; columns: {cols}") from None
        if not isinstance(res, pd.DataFrame) or len(res.columns) != len(df.columns):
            raise RunManifestError(f"bad --where expression {where!r}: it must be a row condition; columns: {cols}")
        df = res
    if columns:
        unknown = [c for c in columns if c not in df.columns]
        if unknown:
            raise RunManifestError(f"unknown columns {unknown}; columns: {cols}")
        df = df[columns]
    return df


def cell_number(value) -> float:
    """A numeric run-manifest cell as a float: 0 for a missing, ``None`` or NaN cell."""
    return float(value) if isinstance(value, (int, float)) and value == value else 0.0


def cell_list(value) -> list:
    """A run-manifest cell holding a list (stored as JSON text, see ``upsert_rows``) as a list."""
    if isinstance(value, str) and value:
        try:
            return list(json.loads(value))
        except ValueError:
            return []
    return list(value) if isinstance(value, list) else []


def failed_ids(out: str | Path) -> list[str]:
    """Ids of the scenes whose status is ``failed``."""
    df = read_run_manifest(out)
    return df.loc[df["status"] == "failed", "id"].astype(str).tolist()
