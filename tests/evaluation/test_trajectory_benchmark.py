"""``imengine bench trajectory`` summary: per-task columns, and arm successes that pushed the robot through things."""

from imengine_core.evaluation.trajectory_benchmark import (
    ARM_PENETRATION_MM,
    clean_arm_success,
    summarize_trajectory,
)


def _row(scene, task, arm_ok, pen_mm, warm=True):
    return {"scene": scene, "task": task, "arm_ok": arm_ok, "arm_penetration_mm": pen_mm,
            "insertion_warm_ok": warm, "seconds": 10.0}


def test_a_success_with_the_arm_deep_in_the_anchor_is_not_clean():
    assert clean_arm_success(_row("a", "t", True, 2.0))
    assert not clean_arm_success(_row("a", "t", True, ARM_PENETRATION_MM + 26.0))
    assert not clean_arm_success(_row("a", "t", False, 0.0))
    assert not clean_arm_success({"scene": "a", "task": "t"})  # no arm replay


def test_summary_counts_per_task_and_overall():
    rows = [_row("s-0", "scissor", True, 31.2), _row("s-1", "scissor", True, 0.0, warm=False),
            _row("m-0", "mug", False, 0.0)]
    out = summarize_trajectory(rows)
    assert out["scissor"]["arm"] == [2, 2] and out["scissor"]["arm_clean"] == [1, 2]
    assert out["scissor"]["insertion_warm"] == [1, 2]
    assert out["overall"]["arm"] == [2, 3] and out["overall"]["arm_clean"] == [1, 3]
    assert out["mug"]["arm_clean"] == [0, 1]


def test_perceived_trajectory_summary_counts_every_scene_and_the_rolled_goals():
    from imengine_core.evaluation.trajectory_benchmark import summarize_perceived

    rows = [
        {"task": "mug", "goal_ok": True, "arm_ok": True, "arm_relation_ok": True, "goal_roll_deg": 0.0},
        {"task": "mug", "goal_ok": True, "arm_ok": True, "arm_relation_ok": False, "goal_roll_deg": 180.0},
        {"task": "mug", "goal_ok": True, "arm_ok": False},
        {"task": "tube", "goal_ok": False, "arm_ok": False},  # failed before the trajectory: still a trial
    ]
    s = summarize_perceived(rows)
    assert s["mug"] == {"goal": [3, 3], "arm": [2, 3], "arm_relation": [1, 3], "rolled": [1, 2]}
    assert s["overall"]["goal"] == [3, 4] and s["overall"]["arm"] == [2, 4] and s["tube"]["arm"] == [0, 1]
