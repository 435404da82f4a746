"""The default pipeline: the stages of each scene task, in order."""

from __future__ import annotations

from .common import Stage, register_pipeline
from .edit import edit
from .evaluate import evaluate
from .grasp import grasp_edit, grasp_evaluate, grasp_perceive, grasp_trajectory, grasp_validate, grasp_write
from .perceive import perceive
from .render import render
from .trajectory import trajectory
from .validate import validate
from .write import write

GOAL_STAGES = [
    Stage("render", render),
    Stage("edit", edit, config_keys=("editor", "editor_config"), reedit=True),
    Stage("perceive", perceive, config_keys=("depth_config",)),
    Stage("validate", validate),
    Stage("evaluate", evaluate),
    Stage("trajectory", trajectory),
    Stage("write", write),
]
GRASP_STAGES = [
    Stage("render", render),
    Stage("grasp_edit", grasp_edit, config_keys=("editor", "editor_config")),
    Stage("grasp_perceive", grasp_perceive, config_keys=("depth_config",)),
    Stage("grasp_validate", grasp_validate),
    Stage("grasp_evaluate", grasp_evaluate),
    Stage("grasp_write", grasp_write),
    Stage("grasp_trajectory", grasp_trajectory),
]

# What ``imengine bench goal`` measures: the build's goal stages up to the validated, relation-checked
# goal and its evaluation (the same tasks and settings; no trajectory, nothing written to the dataset).
GOAL_GENERATION_STAGES = GOAL_STAGES[: [s.name for s in GOAL_STAGES].index("evaluate") + 1]

# What ``imengine bench trajectory`` measures: the same, on through the build's trajectory stage.
GOAL_TRAJECTORY_STAGES = GOAL_STAGES[: [s.name for s in GOAL_STAGES].index("trajectory") + 1]

register_pipeline("default", goal=GOAL_STAGES, grasp=GRASP_STAGES)
register_pipeline("goal-generation", goal=GOAL_GENERATION_STAGES, grasp=GRASP_STAGES)
register_pipeline("goal-trajectory", goal=GOAL_TRAJECTORY_STAGES, grasp=GRASP_STAGES)
