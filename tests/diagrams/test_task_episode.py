"""nbo-task end to end in simulation: the grasp metric in the robot's own diagram, the target
mug carried by its task's part (judged from the simulator's contacts)."""

import numpy as np
import pytest
from helpers import quiet_episode

from pile_retrieval.diagrams.scenario import SCENARIO_DIR, perturbed
from pile_retrieval.diagrams.scenario_loader import load_scenario
from pile_retrieval.truth.task_grasp import in_part


@pytest.mark.slow
@pytest.mark.parametrize("name", ["mug_a_handover", "mug_a_pour"])
def test_the_final_grasp_holds_the_mug_by_its_tasks_part(tmp_path, name):
    s = perturbed(load_scenario(SCENARIO_DIR / f"{name}.yaml", ["planner.name=nbo-task"]), 0)
    r = quiet_episode(s, tmp_path)
    assert r["success"], r["reason"]
    assert r["task"] == s.task and r["task_grasp_success"], r["task_grasp"]
    part = s.object_spec(s.target).task(s.task).part
    points = np.array(r["task_grasp"]["contact_points_O"])
    assert r["task_grasp"]["carried_samples"] > 10 and len(points)
    assert all(in_part(p, part) for p in points)
    last = r["records"][-1]
    assert last["is_target"] and last["reason"].startswith("task grasp free")


@pytest.mark.slow
def test_a_generated_mug_of_other_proportions_is_handed_over_by_its_rim_band(tmp_path):
    """A slender mug (3 cm radius, 11.4 cm high, a small handle; random_mugs(2812)) whose rim
    band lies higher than any shipped mug's: the pads' contact stays in it over the carry."""
    s = load_scenario(SCENARIO_DIR / "mug_2812_3_handover.yaml", ["planner.name=nbo-task"])
    r = quiet_episode(perturbed(s, 0), tmp_path)
    assert r["task_grasp_success"], r["task_grasp"]
    part = s.object_spec(s.target).task(s.task).part
    z = np.array(r["task_grasp"]["contact_points_O"])[:, 2]
    assert np.all(z >= part.center[2] - 0.5 * part.size[2]), z  # not below the band
