"""The validation benchmark validates the depicted goal and reports consistent counts."""

from imengine_core.evaluation.validation_bench import bench_scene
from imengine_core.manifest.scene_manifest import load_manifest
from imengine_core.physics.goal_validation import GoalValidationSettings


def test_depicted_wine_bottle_goal_validates(cache_dir):
    scene = load_manifest("assets/manifests/goal_benchmark.yaml").scene("wine2-0")
    row = bench_scene(scene, GoalValidationSettings(n_candidates=16, refine_rounds=2), cache_dir=cache_dir)
    assert 0.5 < row.depicted_error_mm < 30.0  # the editor's depiction error is sigma 5 mm per axis
    assert row.candidates == 16 * row.rounds and 1 <= row.rounds <= 3
    assert sum(row.rejections.values()) + row.accepted == row.candidates
    assert row.ok and row.relation_ok and row.accepted > 0
    assert row.mj_step_per_s > 0 and row.steps_per_candidate == 1000
