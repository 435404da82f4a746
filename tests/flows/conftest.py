"""Fixtures of the orchestration tests: small manifests of valid scenes."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml


def goal_scene(i: int, seed: int = 0) -> dict:
    return {"id": f"mug-{i}", "task": "goal", "target": {"asset": "mug", "params": {}},
            "anchor": {"asset": "mug_tree", "params": {}}, "relation": "mug_on_tree", "seed": seed}


def grasp_scene(i: int, seed: int = 0) -> dict:
    return {"id": f"cup-{i}", "task": "grasp", "target": {"asset": "paper_cup", "params": {}},
            "grasp_category": "paper_cup", "seed": seed}


def write_manifest(path: Path, scenes: list[dict]) -> Path:
    path.write_text(yaml.safe_dump({"name": "test", "scenes": scenes}))
    return path


@pytest.fixture
def small_manifest(tmp_path: Path) -> Path:
    return write_manifest(tmp_path / "manifest.yaml", [goal_scene(0), goal_scene(1), grasp_scene(0), grasp_scene(1)])
