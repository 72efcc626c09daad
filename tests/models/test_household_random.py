"""Mugs of other proportions: drawn from a seed within the ranges, apart from the shipped mugs,
and each laid in a task pile that loads as a scenario."""

import numpy as np

from pile_retrieval.diagrams.scenario_loader import load_scenario
from pile_retrieval.models import household
from pile_retrieval.models.household import (
    CATALOG,
    RANDOM_MUG_APART,
    RANDOM_MUG_MASS,
    RANDOM_MUG_RANGES,
    generate_random_piles,
    load_object_spec,
    random_mugs,
)


def test_random_mugs_are_seeded_in_range_and_unlike_the_shipped_ones():
    mugs = random_mugs(7, 5)
    assert mugs == random_mugs(7, 5) and mugs != random_mugs(8, 5)
    shipped = [
        household._mug_proportions(kw) for fn, kw, _, _ in CATALOG.values() if fn is household.mug
    ]
    drawn = [household._mug_proportions(kw) for _, kw, _, _ in mugs.values()]
    for _, kw, mass, _ in mugs.values():
        for k, (lo, hi) in RANDOM_MUG_RANGES.items():
            assert lo <= kw[k] <= hi
        assert RANDOM_MUG_MASS[0] <= mass <= RANDOM_MUG_MASS[1]
    for i, p in enumerate(drawn):
        others = shipped + drawn[:i]
        assert min(np.linalg.norm(p - q) for q in others) >= RANDOM_MUG_APART


def test_each_generated_pile_loads_with_its_mug_and_task(tmp_path):
    paths = generate_random_piles(7, 2, tmp_path / "objects", tmp_path / "scenarios")
    assert [p.name for p in paths] == ["mug_7_0_pour.yaml", "mug_7_1_handover.yaml"]
    for p in paths:
        s = load_scenario(p)
        spec = load_object_spec(tmp_path / "objects" / f"{s.name.rsplit('_', 1)[0]}.yaml")
        assert s.target == "mug" and s.task in spec.tasks
        assert "--seed 7" in p.read_text()  # the seed is stated in the file
