"""Editing prompts of the paper (Appendix, "image-editing prompts").

The templates and the per-case descriptions are the paper's text verbatim; the
only change is that the placeholders are Python format fields
(``{task_description}``, ``{grasp_description}``) and trailing spaces at line
ends are dropped.
"""

from __future__ import annotations

GOAL_PROMPT_TEMPLATE = (
    "Please generate an image to {task_description}. Please keep the same camera viewpoint and lighting. "
    "Make sure to move/reposition the target objects as described instead of creating new ones. "
    "The object should be removed from its original place. Maintain realistic physics and object proportions."
)

# The paper's eight goal cases and their task descriptions.
GOAL_TASK_DESCRIPTIONS: dict[str, str] = {
    "mug": "hang the mug on the mug tree",
    "dish_1": "place the plate on the rack, with the rim wedged between the two rails",
    "dish_2": "place the plate on the rack, with the rim wedged between the two rails",
    "hanger": "hang the hanger on the hooks on the wall",
    "tube": "insert the tube to the correct position on the rack",
    "scissor": "hang the scissors on the holder bar",
    "wine_1": "place the wine bottle on the wine rack",
    "wine_2": "place the wine bottle in the wine rack",
}

GRASP_PROMPT_TEMPLATE = (
    "Please edit this image to show {grasp_description}.\n"
    "- Keep the same camera viewpoint, lighting, and background.\n"
    "- Make the hand natural and physically plausible.\n"
    "- Show proper finger placement.\n"
    "- Keep the object in the same position.\n"
    "- Do not add objects or change the scene."
)

# Keyed like ``dataset.scene_manifest.GRASP_CATEGORIES``.
GRASP_DESCRIPTIONS: dict[str, str] = {
    "paper_cup": "a right hand grasping the cup from the side, all four fingers wrapping around the cup body, "
    "and the thumb on the opposite side",
    "wine_glass": "a right hand grasping the stem just below the bowl, with the thumb on one side, the index and "
    "middle fingers around the opposite side, the ring finger lightly supporting the lower stem, the wrist "
    "vertical, and the glass upright",
    "power_drill": "a right hand holding the handle in a pistol grip, with the index finger on the trigger and "
    "the other fingers around the grip",
    "spray_bottle": "a right hand grasping the bottle with the index finger pressing the pump button",
    "trigger_sprayer": "a right hand grasping the sprayer with the index finger pulling the trigger",
}


def goal_prompt(task_description: str) -> str:
    """The goal-editing prompt for a task description (``"hang the mug on the mug tree"``).

    Raises:
        ValueError: the description is empty.
    """
    desc = task_description.strip().rstrip(".")
    if not desc:
        raise ValueError("task_description: a goal prompt needs a non-empty task description")
    return GOAL_PROMPT_TEMPLATE.format(task_description=desc)


def goal_prompt_for_case(case: str) -> str:
    """The goal prompt of one of the paper's cases (``mug``, ``dish_1``, … ``wine_2``)."""
    if case not in GOAL_TASK_DESCRIPTIONS:
        raise KeyError(f"case: unknown goal case '{case}'; known: {', '.join(GOAL_TASK_DESCRIPTIONS)}")
    return goal_prompt(GOAL_TASK_DESCRIPTIONS[case])


def grasp_prompt(category: str | None = None, description: str | None = None) -> str:
    """The grasp-editing prompt for a category's description, or for a given description.

    Args:
        category: one of ``GRASP_DESCRIPTIONS`` (``paper_cup``…).
        description: a grasp description proposed elsewhere (overrides ``category``).
    """
    if description is None:
        if category not in GRASP_DESCRIPTIONS:
            raise KeyError(f"category: unknown grasp category '{category}'; known: {', '.join(GRASP_DESCRIPTIONS)}")
        description = GRASP_DESCRIPTIONS[category]
    description = description.strip().rstrip(".")
    if not description:
        raise ValueError("description: a grasp prompt needs a non-empty description")
    return GRASP_PROMPT_TEMPLATE.format(grasp_description=description)
