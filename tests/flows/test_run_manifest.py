"""The run manifest: upsert by id, atomic rewrite, queries with clear errors."""

from __future__ import annotations

import pandas as pd
import pytest

from imengine_core.dataset.run_manifest import (
    RunManifestError,
    failed_ids,
    manifest_path,
    query_run_manifest,
    read_run_manifest,
    upsert_rows,
)


def test_upsert_never_duplicates_and_replaces_rows(tmp_path):
    upsert_rows(tmp_path, [{"id": "a", "task": "goal", "status": "pending"},
                           {"id": "b", "task": "grasp", "status": "pending"}])
    upsert_rows(tmp_path, [{"id": "a", "task": "goal", "status": "failed", "failed_stage": "edit",
                            "reason": "boom", "edit_seconds": 1.5}])
    df = upsert_rows(tmp_path, [{"id": "a", "task": "goal", "status": "succeeded", "render_seconds": 0.2,
                                 "artifacts": {"render": {"rgb": "s0.png"}}}])
    assert sorted(df["id"]) == ["a", "b"]
    a = read_run_manifest(tmp_path).set_index("id").loc["a"]
    assert a["status"] == "succeeded" and pd.isna(a["edit_seconds"]) and a["render_seconds"] == 0.2
    assert a["artifacts"] == '{"render": {"rgb": "s0.png"}}'
    assert not list(tmp_path.glob(".*.tmp"))
    assert failed_ids(tmp_path) == []


def test_partial_update_keeps_other_columns(tmp_path):
    upsert_rows(tmp_path, [{"id": "a", "task": "goal", "status": "failed", "reason": "x"}])
    upsert_rows(tmp_path, [{"id": "a", "status": "pending"}], replace=False)
    row = read_run_manifest(tmp_path).iloc[0]
    assert row["status"] == "pending" and row["task"] == "goal" and row["reason"] == "x"


def test_bad_status_and_missing_id_are_rejected(tmp_path):
    with pytest.raises(RunManifestError, match="status"):
        upsert_rows(tmp_path, [{"id": "a", "status": "done"}])
    with pytest.raises(RunManifestError, match="id"):
        upsert_rows(tmp_path, [{"status": "pending"}])
    assert not manifest_path(tmp_path).exists()


def test_query_selects_and_reports_bad_expressions(tmp_path):
    df = upsert_rows(tmp_path, [{"id": "a", "task": "goal", "status": "failed"},
                                {"id": "b", "task": "grasp", "status": "succeeded"}])
    assert query_run_manifest(df, "task == 'goal' and status == 'failed'", ["id"])["id"].tolist() == ["a"]
    for bad in ("status ==", "no_such_column > 3", "id"):
        with pytest.raises(RunManifestError, match="bad --where"):
            query_run_manifest(df, bad)
    with pytest.raises(RunManifestError, match="unknown columns"):
        query_run_manifest(df, None, ["nope"])


def test_unreadable_manifest_is_a_clear_error(tmp_path):
    manifest_path(tmp_path).write_bytes(b"not parquet")
    with pytest.raises(RunManifestError, match="not a readable parquet"):
        read_run_manifest(tmp_path)
