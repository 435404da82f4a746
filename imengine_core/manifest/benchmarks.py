"""The shipped benchmark and demo manifests, generated from seeds.

Goal benchmark: the paper's eight goal tasks × 5 seeds = 40 scenes, ids
``<task>-<seed>``. Seeds vary the asset parameters (drawn within each
generator's declared ranges) and, through ``Scene.seed``, the start pose.
Grasp benchmark: five categories × ``n`` instances with varied parameters,
split train/test. ``imengine manifests write`` regenerates the YAML files under
``assets/manifests/``; a test checks the shipped files match.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..assets.registry import get_generator
from .scene_manifest import GRASP_CATEGORIES


@dataclass(frozen=True)
class GoalTask:
    """A row of the paper's Table 2: target kind, anchor kind, relation."""

    name: str
    target: str
    anchor: str
    relation: str
    description_key: str  # key of the paper's task description in ``edit.prompts``


GOAL_TASKS: tuple[GoalTask, ...] = (
    GoalTask("mug", "mug", "mug_tree", "mug_on_tree", "mug"),
    GoalTask("dish1", "plate", "dish_rack_1", "plate_in_rack", "dish_1"),
    GoalTask("dish2", "plate", "dish_rack_2", "plate_in_rack", "dish_2"),
    GoalTask("hanger", "clothes_hanger", "wall_hooks", "hanger_on_hooks", "hanger"),
    GoalTask("tube", "test_tube", "tube_rack", "tube_in_rack", "tube"),
    GoalTask("scissor", "scissors", "holder_bar", "scissors_on_bar", "scissor"),
    GoalTask("wine1", "wine_bottle", "wine_rack_1", "bottle_on_rack", "wine_1"),
    GoalTask("wine2", "wine_bottle", "wine_rack_2", "bottle_in_cell", "wine_2"),
)


def _params(kind: str, rng: np.random.Generator) -> dict:
    return get_generator(kind).params_model.sample(rng).model_dump(mode="json")


def goal_scene(task: GoalTask, seed: int) -> dict:
    """One goal scene; seed 0 uses the generators' default params, others sample them."""
    from ..edit.prompts import GOAL_TASK_DESCRIPTIONS

    rng = np.random.default_rng([hash_name(task.name), seed])
    if seed == 0:
        target, anchor = {}, {}
    else:
        target, anchor = _params(task.target, rng), _params(task.anchor, rng)
    return {
        "id": f"{task.name}-{seed}",
        "task": "goal",
        "description": GOAL_TASK_DESCRIPTIONS[task.description_key],
        "target": {"asset": task.target, "params": target},
        "anchor": {"asset": task.anchor, "params": anchor},
        "relation": task.relation,
        "seed": seed,
    }


def grasp_scene(category: str, index: int, split: str) -> dict:
    from ..edit.prompts import GRASP_DESCRIPTIONS

    rng = np.random.default_rng([hash_name(category), index])
    params = {} if index == 0 else _params(category, rng)
    return {
        "id": f"{category}-{index}",
        "task": "grasp",
        "description": GRASP_DESCRIPTIONS[category],
        "target": {"asset": category, "params": params},
        "grasp_category": category,
        "split": split,
        "seed": index,
    }


def goal_benchmark(seeds: int = 5, first_seed: int = 0) -> dict:
    """The goal benchmark: every task at seeds ``first_seed … first_seed + seeds - 1``.

    The shipped manifest uses seeds 0-4 (the ones figures were tuned on); any other
    ``first_seed`` gives scenes that played no part in tuning (held-out seeds).
    """
    return {
        "name": "goal_benchmark" if first_seed == 0 else f"goal_benchmark_seed{first_seed}",
        "scenes": [goal_scene(t, s) for t in GOAL_TASKS for s in range(first_seed, first_seed + seeds)],
    }


def grasp_benchmark(n_train: int = 8, n_test: int = 4, first_index: int = 0) -> dict:
    """The grasp benchmark: per category ``n_train`` train then ``n_test`` test instances,
    indices from ``first_index`` (0 for the shipped manifest; others are held out)."""
    scenes = []
    for c in GRASP_CATEGORIES:
        for k in range(n_train + n_test):
            scenes.append(grasp_scene(c, first_index + k, "train" if k < n_train else "test"))
    name = "grasp_benchmark" if first_index == 0 else f"grasp_benchmark_seed{first_index}"
    return {"name": name, "scenes": scenes}


def demo() -> dict:
    """A few goal scenes and one grasp scene: what ``make demo`` builds."""
    by_name = {t.name: t for t in GOAL_TASKS}
    goal = [goal_scene(by_name[n], 0) for n in ("mug", "dish1", "tube")]
    return {"name": "demo", "scenes": [*goal, grasp_scene("trigger_sprayer", 0, "train")]}


def hash_name(name: str) -> int:
    """A stable (process-independent) integer for seeding from a name."""
    return int.from_bytes(name.encode()[:8].ljust(8, b"\0"), "little")
