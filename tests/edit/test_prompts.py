"""Prompts: the paper's templates and per-case descriptions, verbatim; editor config defaults and YAML."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from imengine_core.edit import prompts
from imengine_core.edit.config import (
    EditorConfig,
    EditorConfigError,
    dump_editor_config,
    load_editor_config,
    parse_editor_config,
)
from imengine_core.manifest.scene_manifest import GRASP_CATEGORIES

# The paper's text (Appendix, goal-generation and functional-grasp editing prompts).
PAPER_GOAL = {
    "mug": "hang the mug on the mug tree",
    "dish_1": "place the plate on the rack, with the rim wedged between the two rails",
    "dish_2": "place the plate on the rack, with the rim wedged between the two rails",
    "hanger": "hang the hanger on the hooks on the wall",
    "tube": "insert the tube to the correct position on the rack",
    "scissor": "hang the scissors on the holder bar",
    "wine_1": "place the wine bottle on the wine rack",
    "wine_2": "place the wine bottle in the wine rack",
}
PAPER_GRASP_STARTS = {
    "paper_cup": "a right hand grasping the cup from the side, all four fingers wrapping around the cup body",
    "wine_glass": "a right hand grasping the stem just below the bowl",
    "power_drill": "a right hand holding the handle in a pistol grip, with the index finger on the trigger",
    "spray_bottle": "a right hand grasping the bottle with the index finger pressing the pump button",
    "trigger_sprayer": "a right hand grasping the sprayer with the index finger pulling the trigger",
}
PAPER_TEX = Path("/work/shared/PAPER.tex")


def test_goal_prompts_contain_the_task_descriptions():
    assert prompts.GOAL_TASK_DESCRIPTIONS == PAPER_GOAL
    for case, desc in PAPER_GOAL.items():
        p = prompts.goal_prompt_for_case(case)
        assert p.startswith(f"Please generate an image to {desc}. Please keep the same camera viewpoint and lighting.")
        assert "The object should be removed from its original place." in p
        assert p.endswith("Maintain realistic physics and object proportions.")
    with pytest.raises(KeyError, match="case"):
        prompts.goal_prompt_for_case("teapot")
    with pytest.raises(ValueError, match="task_description"):
        prompts.goal_prompt("  ")


def test_grasp_prompts_cover_the_five_categories():
    assert set(prompts.GRASP_DESCRIPTIONS) == set(GRASP_CATEGORIES)
    for cat, start in PAPER_GRASP_STARTS.items():
        p = prompts.grasp_prompt(cat)
        assert p.startswith(f"Please edit this image to show {start}")
        assert "- Keep the object in the same position.\n- Do not add objects or change the scene." in p
    assert "a left hand on the lid" in prompts.grasp_prompt(description="a left hand on the lid")


@pytest.mark.skipif(not PAPER_TEX.exists(), reason="paper source not available")
def test_prompts_match_the_paper_source():
    tex = " ".join(PAPER_TEX.read_text().split())
    assert prompts.GOAL_PROMPT_TEMPLATE in tex
    for ln in prompts.GRASP_PROMPT_TEMPLATE.replace("{grasp_description}", "{grasp description}").splitlines():
        assert ln in tex
    for desc in prompts.GRASP_DESCRIPTIONS.values():
        assert desc in tex
    # The paper's goal list: "\textbf{Mug}: hang the mug on the mug tree; ... and \textbf{Wine 2}: ...".
    cases = re.findall(r"\\textbf\{(Mug|Dish \d|Hanger|Tube|Scissor|Wine \d)\}: (.+?)(?:; and |; |\.\s)", tex)
    assert len(cases) == 8
    for name, desc in cases:
        assert prompts.GOAL_TASK_DESCRIPTIONS[name.lower().replace(" ", "_")] == desc


def test_default_config_is_the_benchmark_definition():
    c = EditorConfig()
    assert c.backend == "simulated"
    assert c.depiction.rotation_sigma_deg == 3.0
    assert c.depiction.translation_sigma_m == 0.005
    assert (c.depiction.scale_min, c.depiction.scale_max) == (0.97, 1.03)
    p = c.photometric
    assert p.enabled and p.exposure == 0.2 and p.noise_sigma == pytest.approx(4 / 255)
    assert p.blur_sigma_max == 1.0 and p.jpeg_quality == 85 and p.color_cast > 0
    f = c.faults
    assert not (f.anchor_altered or f.image_shift or f.infeasible_goal)
    assert f.anchor_shift_m == (0.03, 0.05)


def test_difficulty_sets_the_fault_rates_and_a_file_overrides_them_key_by_key():
    from imengine_core.edit.config import EditorConfigError, with_difficulty

    paper = parse_editor_config(with_difficulty(None, "paper")).faults
    assert 0.08 <= paper.faulty_fraction() <= 0.12
    assert parse_editor_config(with_difficulty(None, "clean")).faults.faulty_fraction() == 0.0
    mixed = parse_editor_config(with_difficulty({"faults": {"image_shift": 0.5}}, "paper")).faults
    assert mixed.image_shift == 0.5 and mixed.anchor_altered == paper.anchor_altered
    assert with_difficulty({"faults": {"image_shift": 0.5}}, None) == {"faults": {"image_shift": 0.5}}
    with pytest.raises(EditorConfigError, match="difficulty"):
        with_difficulty(None, "hard")
    with pytest.raises(EditorConfigError, match="faults.wrong_relation"):
        with_difficulty({"faults": {"wrong_relation": 2.0}}, "paper")


def test_yaml_round_trip(tmp_path):
    c = parse_editor_config({
        "depiction": {"rotation_sigma_deg": 5.0},
        "photometric": {"jpeg_quality": 70},
        "faults": {"image_shift": 0.5, "image_shift_px": [4, 6]},
        "gemini": {"model": "m-1", "attempts": 2},
    })
    path = dump_editor_config(c, tmp_path / "editor.yaml")
    back = load_editor_config(path)
    assert back == c
    assert back.depiction.rotation_sigma_deg == 5.0 and back.faults.image_shift_px == (4.0, 6.0)
    assert back.depiction.translation_sigma_m == 0.005  # untouched knobs keep their defaults
    assert load_editor_config(None) == EditorConfig()


@pytest.mark.parametrize("raw, key", [
    ({"depiction": {"rotation_sigma": 1.0}}, "depiction.rotation_sigma"),
    ({"photometrics": {}}, "photometrics"),
    ({"faults": {"float_m": [0.05, 0.01]}}, "faults.float_m"),
    ({"photometric": {"jpeg_quality": 300}}, "photometric.jpeg_quality"),
])
def test_bad_keys_are_named(tmp_path, raw, key):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(EditorConfigError) as e:
        load_editor_config(path)
    assert e.value.key == key and f"'{key}'" in str(e.value)


def test_api_key_is_never_written(tmp_path):
    c = parse_editor_config({"gemini": {"api_key": "secret-123"}})
    text = dump_editor_config(c, tmp_path / "e.yaml").read_text()
    assert "secret-123" not in text
