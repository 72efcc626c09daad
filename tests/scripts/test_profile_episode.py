"""`pile-retrieval profile`: the wall-time split of an episode from its own clocks."""

import pytest

from pile_retrieval.cli.profile_episode import split_rows, table

RESULT = {
    "wall_time_s": 20.0,
    "sim_time_s": 16.0,
    "wall_split_s": {"build": 1.0, "simulate": 18.5, "write": 0.5},
    "decisions": [
        {"timing_ms": {"decide_ms": 1500.0, "segmentation_ms": 600.0, "registration_ms": 700.0}},
        {"timing_ms": {"decide_ms": 500.0, "segmentation_ms": 400.0}},
    ],
    "simulator": {
        "steps": 3200,
        "unrestricted_updates": 3201,
        "discrete_updates": 3100,
        "publishes": 320,
    },
}


def test_the_steps_are_the_simulation_less_its_perceive_and_plan_steps():
    rows = dict(split_rows(RESULT))
    assert rows["plant steps and per-step systems"] == pytest.approx(16.5)
    assert rows["perceive and plan (2 decisions)"] == pytest.approx(2.0)
    assert rows["  of which segmentation"] == pytest.approx(1.0)
    assert rows["  of which target estimate"] == pytest.approx(0.7)
    top = (
        "build the diagram",
        "plant steps and per-step systems",
        "perceive and plan (2 decisions)",
        "write the outputs",
    )
    assert sum(rows[k] for k in top) == pytest.approx(rows["episode"])


def test_the_table_gives_shares_and_the_simulators_counts():
    text = table(RESULT)
    assert "| plant steps and per-step systems | 16.50 | 82 % |" in text
    assert "real-time factor 0.86" in text and "3200 steps" in text
