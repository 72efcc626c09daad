"""Random piles (evaluation/piles.py, scripts/make_piles.py): the same seed gives the same pile,
every bag lies in the asked ranges and no wider than the gripper takes, and every pile is a
scenario the loader accepts, for the default sizes and for others."""

import copy
import json

import numpy as np
import pytest
import yaml

from pile_retrieval.diagrams.scenario import Scenario
from pile_retrieval.diagrams.scenario_checks import widest_graspable
from pile_retrieval.diagrams.scenario_loader import scenario_from_raw
from pile_retrieval.evaluation import piles
from pile_retrieval.models.world import in_pile_area


def test_the_same_seed_and_index_give_the_same_pile_and_others_differ():
    a, b = piles.make_pile(2027, 3), piles.make_pile(2027, 3)
    assert a == b
    assert piles.make_pile(2027, 4)["bags"] != a["bags"]
    assert piles.make_pile(2028, 3)["bags"] != a["bags"]


@pytest.mark.parametrize(
    "spec",
    [
        piles.PileSpec(),
        # Piles of other sizes: long, thick bags, and small thin ones, more of them.
        piles.PileSpec(
            bags=(4, 7), length=(0.20, 0.26), width=(0.07, 0.09), thickness=(0.05, 0.06)
        ),
        piles.PileSpec(
            bags=(10, 14), length=(0.08, 0.10), width=(0.05, 0.07), thickness=(0.02, 0.03)
        ),
    ],
)
def test_bags_lie_in_the_spec_and_each_pile_loads(spec):
    counts, over = [], []
    for k in range(12):
        raw = piles.make_pile(5, k, spec)
        about = raw.pop("_about")
        bags = raw["bags"]
        counts.append(len(bags))
        over.append(about["bags_over_target"])
        assert about["bags"] == len(bags) and spec.bags[0] <= len(bags) <= spec.bags[1]
        assert bags[0]["name"] == raw["target"] == piles.TARGET_COLOR[0]
        assert all(b["color"] != piles.TARGET_COLOR[1] for b in bags[1:])
        for b in bags:
            L, W, T = b["size"]
            assert spec.length[0] - 1e-4 <= L <= spec.length[1] + 1e-4
            assert W <= min(spec.max_width, L) + 1e-4
            assert W >= min(spec.width[0], spec.max_width) - 1e-4
            assert spec.thickness[0] - 1e-4 <= T <= spec.thickness[1] + 1e-4
            assert in_pile_area(np.array(b["xyz"]), 0.0)
            assert b["xyz"][2] >= T / 2  # spawned at or above the table
        # The loader's own checks: no two bags spawn inside each other, none into the table.
        scenario = scenario_from_raw(copy.deepcopy(raw), f"pile_{k}.yaml")
        assert len(scenario.bags) == len(bags)
    assert len(set(counts)) > 1 and min(over) == 0 and max(over) > 0


def test_make_piles_writes_the_asked_sizes(tmp_path, capsys):
    import importlib

    mod = importlib.import_module("pile_retrieval.cli.make_piles")
    assert (
        mod.main(
            [
                "--n",
                "3",
                "--bags",
                "3-5",
                "--seed",
                "9",
                "--length",
                "0.2-0.25",
                "--thickness",
                "0.05-0.055",
                "--no-measure",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    files = sorted(tmp_path.glob("pile_*.yaml"))
    assert len(files) == 3
    rows = json.loads((tmp_path / "piles.json").read_text())
    assert [r["file"] for r in rows] == [f.name for f in files]
    asked = piles.PileSpec(
        bags=(3, 5),
        length=(0.2, 0.25),
        thickness=(0.05, 0.055),
        max_width=widest_graspable(Scenario()),
    )
    for f in files:
        raw = yaml.safe_load(f.read_text())
        made = piles.make_pile(9, int(f.stem[-3:]), asked)
        made.pop("_about")
        assert raw == made
        for b in raw["bags"]:
            assert 0.2 - 1e-4 <= b["size"][0] <= 0.25 + 1e-4
            assert 0.05 - 1e-4 <= b["size"][2] <= 0.055 + 1e-4
    assert "wrote 3 piles" in capsys.readouterr().out


def test_make_piles_without_bends_writes_piles_fem_bags_can_run(tmp_path):
    import importlib

    from pile_retrieval.diagrams.scenario_loader import load_scenario

    mod = importlib.import_module("pile_retrieval.cli.make_piles")
    argv = ["--n", "3", "--bags", "4-6", "--seed", "9", "--no-measure", "--out"]
    assert mod.main([*argv, str(tmp_path / "bent")]) == 0
    assert mod.main([*argv, str(tmp_path / "straight"), "--bend", "0"]) == 0
    bent = [yaml.safe_load(f.read_text()) for f in sorted((tmp_path / "bent").glob("pile_*"))]
    files = sorted((tmp_path / "straight").glob("pile_*.yaml"))
    assert any(b["bend_deg"] != 0 for raw in bent for b in raw["bags"])
    for f, other in zip(files, bent):
        raw = yaml.safe_load(f.read_text())
        assert all(b["bend_deg"] == 0 for b in raw["bags"])
        # the same draw otherwise: the bends' random numbers are still drawn
        assert [b["xyz"] for b in raw["bags"]] == [b["xyz"] for b in other["bags"]]
        assert load_scenario(f, ["bag_model=fem"]).bag_model == "fem"


@pytest.mark.parametrize(
    "argv, says",
    [
        (["--length", "0.6-0.7"], "argument --length is '0.6-0.7'; allowed: a range LO-HI within"),
        (["--thickness", "0.001-0.002"], "argument --thickness is '0.001-0.002'"),
        (["--length", "inf-inf"], "argument --length is 'inf-inf'"),
        (  # each side allowed, the bag too heavy for a scenario
            ["--length", "0.45-0.5", "--thickness", "0.45-0.5"],
            "argument --length, --width and --thickness is '0.5 x 0.09 x 0.5 m",
        ),
        (["--bend", "170"], "argument --bend is '170.0'; allowed: 0 .. "),  # past a hinge's travel
        (["--bags", "1-2000"], "allowed: at most"),  # more than fit in the pile area
        (["--bags", "1-100"], "stacked to z = "),  # towers over the camera
    ],
)
def test_make_piles_refuses_ranges_the_loader_or_the_camera_cannot_take(
    argv, says, tmp_path, capsys
):
    import importlib

    from pile_retrieval.diagrams import scenario_checks

    mod = importlib.import_module("pile_retrieval.cli.make_piles")
    out = tmp_path / "piles"
    assert mod.main(["--n", "5", "--seed", "3", "--no-measure", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and says in err, err
    assert not out.exists()  # refused before anything is written
    if "--length" in says and "inf" not in says and "0.5 x" not in says:  # the loader's limits
        assert f"{scenario_checks.MIN_BAG_SIZE} .. {scenario_checks.MAX_BAG_SIZE} m" in err
