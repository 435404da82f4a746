"""The shipped manifests: valid, regenerable from their seeds, and physically sane."""

from pathlib import Path

import pytest
import yaml

from flows.commands.manifests import dump_manifest, shipped_manifests
from imengine_core.manifest.benchmarks import GOAL_TASKS
from imengine_core.manifest.scene_manifest import GRASP_CATEGORIES, load_manifest
from imengine_core.sim.layout import scene_layout
from imengine_core.sim.scene import compile_scene
from imengine_core.sim.settle import settle

MANIFESTS = Path(__file__).resolve().parents[2] / "assets" / "manifests"


@pytest.mark.parametrize("name", ["goal_benchmark.yaml", "grasp_benchmark.yaml", "demo.yaml"])
def test_shipped_file_matches_its_generator(name):
    assert (MANIFESTS / name).read_text() == dump_manifest(shipped_manifests()[name]), (
        f"{name} is out of date: run `imengine manifests write`")


def test_goal_benchmark_is_the_papers_eight_tasks_by_five_seeds():
    m = load_manifest(MANIFESTS / "goal_benchmark.yaml")
    assert len(m.scenes) == 40
    assert sorted({s.id.rsplit("-", 1)[0] for s in m.scenes}) == sorted(t.name for t in GOAL_TASKS)
    assert {s.seed for s in m.scenes} == set(range(5))
    # Seeds vary the assets: no two scenes of a task share target params.
    for t in GOAL_TASKS:
        params = [yaml.safe_dump(s.target.params) for s in m.scenes if s.id.startswith(t.name + "-")]
        assert len(set(params)) == 5


def test_grasp_benchmark_has_eight_or_more_instances_per_category_split():
    m = load_manifest(MANIFESTS / "grasp_benchmark.yaml")
    for c in GRASP_CATEGORIES:
        scenes = [s for s in m.scenes if s.grasp_category == c]
        assert len(scenes) >= 8
        assert {s.split for s in scenes} == {"train", "test"}


def _scenes_to_settle():
    goal = load_manifest(MANIFESTS / "goal_benchmark.yaml").scenes
    grasp = [s for s in load_manifest(MANIFESTS / "grasp_benchmark.yaml").scenes if s.seed < 2]
    return [pytest.param(s, id=s.id) for s in (*goal, *grasp)]


@pytest.mark.slow
@pytest.mark.parametrize("scene", _scenes_to_settle())
def test_start_pose_is_stable_and_collision_free(scene, cache_dir):
    layout = scene_layout(scene, cache_dir=cache_dir)
    sim = compile_scene(layout)
    name = "target" if scene.task == "goal" else "object"
    T0 = next(o.T_wo for o in layout.objects if o.name == name)
    res = settle(sim, name, T0, seconds=2.0)
    assert res.initial_penetration < 1e-3, f"{scene.id}: starts {res.initial_penetration * 1000:.2f} mm deep"
    assert res.translation_drift < 5e-3 and res.rotation_drift < 3.0, (
        f"{scene.id}: drift {res.translation_drift * 1000:.1f} mm / {res.rotation_drift:.1f} deg")
    assert "table" in res.touching
