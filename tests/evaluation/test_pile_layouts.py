"""Packed piles (evaluation/pile_layouts.py, make_piles --layout): moving a box to contact on
synthetic boxes with known answers, the same seed gives the same pile, every layout's piles load
with bags laid touching and nowhere inside each other, and (slow) a settled pile of each layout
stays in the pile area and comes to rest."""

import copy
import json

import numpy as np
import pytest

from pile_retrieval.diagrams import scenario_geometry as geom
from pile_retrieval.diagrams.scenario_loader import scenario_from_raw
from pile_retrieval.evaluation import pile_layouts as pl
from pile_retrieval.evaluation import piles
from pile_retrieval.models.world import PILE_MARGIN, in_pile_area

KINDS = pl.PACKED_KINDS
SIZE = (0.14, 0.08, 0.04)


def test_a_box_slides_to_the_gap_before_a_box_and_drops_onto_the_table():
    laid = pl.LaidBoxes()
    laid.add(np.array([0.6, 0.0, 0.02]), np.eye(3), np.array([0.07, 0.04, 0.02]))
    start = (np.array([0.3, 0.0, 0.021]), np.eye(3), np.array([0.07, 0.04, 0.02]))
    centre, hit = pl.advance(laid, start, (1.0, 0.0, 0.0), 0.0015, 1.0)
    assert hit and centre[0] == pytest.approx(0.6 - 0.14 - 0.0015, abs=1e-5)
    far, hit = pl.advance(laid, start, (0.0, 1.0, 0.0), 0.0015, 0.2)  # passes beside it
    assert not hit and far[1] == pytest.approx(0.2)
    on = pl.drop(laid, SIZE, (0.6, 0.0), (0.0, 0.0, 90.0), 0.001)  # onto the laid box
    assert on[2] == pytest.approx(0.04 + 0.001 + 0.02, abs=1e-5)
    beside = pl.drop(laid, SIZE, (0.6, 0.3), (0.0, 0.0, 0.0), 0.001)  # onto the table
    assert beside[2] == pytest.approx(0.021, abs=1e-5)
    assert pl.advance(laid, start[:1] + start[1:], (0, 0, 1), 0.0, 0.1)[0] is not None
    touching = (np.array([0.6, 0.0, 0.02]), np.eye(3), np.array([0.07, 0.04, 0.02]))
    assert pl.advance(laid, touching, (1.0, 0.0, 0.0), 0.0, 0.1) == (None, False)


def test_group_lines_splits_at_the_span_and_centres_each_line():
    lines = pl.group_lines([0.1] * 5, [0.0] + [0.1] * 4, 0.25)
    assert [[k for k, _ in line] for line in lines] == [[0, 1], [2, 3], [4]]
    assert [v for _, v in lines[0]] == pytest.approx([-0.05, 0.05])
    assert [v for _, v in lines[2]] == pytest.approx([0.0])


def test_a_tile_leans_over_a_flat_one_without_entering_it():
    laid, flat = pl.LaidBoxes(), pl.LaidBoxes()
    for boxes in (laid, flat):
        pl.drop(boxes, SIZE, (0.6, 0.0), (0.0, 0.0, 0.0), 0.001)
    xyz, rpy = pl.lean(laid, SIZE, (0.6, 0.06), 0.0, 40.0, 0.001)
    assert rpy == (-40.0, 0.0, 0.0) and len(laid.c) == 2
    c, R, h = (a[0] for a in geom.box_frames([SIZE], [xyz], [rpy]))
    assert geom.lowest_z(c[None], R[None], h[None])[0] == pytest.approx(0.001, abs=1e-6)
    assert flat.overlap(c, R, h) == pytest.approx(-0.001, abs=1e-3)  # touching, not inside
    # Its raised edge lies over the flat bag, its top above the flat bag's.
    assert xyz[1] - 0.5 * SIZE[1] < 0.04 and xyz[2] > 0.04


@pytest.mark.parametrize("layout", [*KINDS, "mixed"])
def test_the_same_seed_gives_the_same_pile_and_others_differ(layout):
    a = pl.layout_pile(2027, 3, layout=layout)
    assert a == pl.layout_pile(2027, 3, layout=layout)
    assert pl.layout_pile(2027, 4, layout=layout)["bags"] != a["bags"]
    assert pl.layout_pile(2028, 3, layout=layout)["bags"] != a["bags"]


def _boxes(raw):
    bags = raw["bags"]
    walls = raw.get("walls", [])
    items = bags + walls
    return geom.box_frames(
        [b["size"] for b in items], [b["xyz"] for b in items], [b["rpy_deg"] for b in items]
    )


@pytest.mark.parametrize("layout", KINDS)
def test_every_layout_loads_with_bags_touching_and_none_inside_another(layout):
    spec = piles.PileSpec()
    targets = set()
    for k in range(4):
        raw = pl.layout_pile(11, k, spec, layout)
        about = raw.pop("_about")
        bags = raw["bags"]
        assert about["kind"] == layout and spec.bags[0] <= len(bags) <= spec.bags[1]
        assert [b["name"] for b in bags].count(piles.TARGET_COLOR[0]) == 1
        targets.add(about["target_index"])
        assert all(in_pile_area(b["xyz"]) and b["bend_deg"] == 0.0 for b in bags)
        assert ("walls" in raw) == (layout == "corner")
        c, R, h = _boxes(raw)
        i, j, depth = geom.box_penetration(c, R, h)
        assert depth.max() < 5e-4  # nowhere inside each other (rounding to 0.1 mm aside)
        assert geom.lowest_z(c, R, h)[: len(bags)].min() > -5e-4
        near = np.full(len(c), np.inf)
        np.minimum.at(near, i, -depth)
        np.minimum.at(near, j, -depth)
        touching = near[: len(bags)] <= spec_gap() + 5e-4
        if layout != "shingled":  # a shingled line's first bag touches only the one over it
            assert touching.mean() >= 0.8, near
        scenario_from_raw(copy.deepcopy(raw), f"pile_{k}.yaml")  # the loader's own checks
    assert len(targets) > 1  # the target is not always in one place of the pile


def spec_gap() -> float:
    return pl.LayoutSpec().touch_gap


def test_mixed_piles_draw_several_kinds_and_corner_piles_hold_walls_at_the_edge():
    kinds = [pl.layout_pile(5, k, layout="mixed")["_about"]["kind"] for k in range(12)]
    assert len(set(kinds)) >= 3
    for k in range(3):
        raw = pl.layout_pile(5, k, layout="corner")
        raw.pop("_about")
        s = scenario_from_raw(copy.deepcopy(raw), "corner.yaml")
        assert 1 <= len(s.walls) <= 2
        assert all(not in_pile_area(w.xyz) for w in s.walls)


def test_a_layout_spec_that_cannot_be_used_is_refused():
    from pile_retrieval.systems.checks import ConfigError

    with pytest.raises(ConfigError, match="touch_gap"):
        pl.layout_pile(1, 0, cfg=pl.LayoutSpec(touch_gap=0.01))
    with pytest.raises(ConfigError, match="shingle_tilt_deg"):
        pl.layout_pile(1, 0, cfg=pl.LayoutSpec(shingle_tilt_deg=(40.0, 30.0)))
    with pytest.raises(ValueError, match="layout 'heap'"):
        pl.layout_pile(1, 0, layout="heap")


def test_make_piles_layout_writes_the_same_files_for_the_same_seed(tmp_path, capsys):
    import importlib

    mod = importlib.import_module("pile_retrieval.cli.make_piles")
    for out in ("a", "b"):
        argv = ["--n", "3", "--seed", "4", "--layout", "mixed", "--no-measure"]
        assert mod.main([*argv, "--out", str(tmp_path / out)]) == 0
    files = sorted((tmp_path / "a").glob("pile_*.yaml"))
    assert len(files) == 3
    for f in files:
        assert f.read_bytes() == (tmp_path / "b" / f.name).read_bytes()
        assert f.read_text().startswith(f"# Packed pile {int(f.stem[-3:])} of seed 4")
    rows = json.loads((tmp_path / "a" / "piles.json").read_text())
    assert all(r["layout"] == "mixed" and r["kind"] in KINDS for r in rows)
    assert "layout drawn per pile:" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("layout", KINDS)
def test_a_settled_pile_of_each_layout_stays_in_the_pile_area_at_rest(layout):
    import dataclasses

    from pydrake.systems.analysis import Simulator

    from pile_retrieval.diagrams.station import MakeStation, settle
    from pile_retrieval.truth.bag_state import station_bag_states

    raw = pl.layout_pile(2027, 1, layout=layout)
    raw.pop("_about")
    s = scenario_from_raw(raw, f"{layout}.yaml")
    s.station = dataclasses.replace(s.station, render=False)
    h = MakeStation(s)
    sim = Simulator(h.diagram)
    ctx = sim.get_mutable_context()
    h.diagram.GetInputPort("iiwa.position").FixValue(ctx, np.asarray(h.config.initial_iiwa_q))
    h.diagram.GetInputPort("gripper.position").FixValue(ctx, [h.config.initial_opening])
    sim.Initialize()
    settle(sim, s.station.settle_time)
    states = station_bag_states(h, ctx)
    for b in s.bags:
        p, speed = states[b.name].X_WB.translation(), states[b.name].speed
        assert in_pile_area(p, PILE_MARGIN), f"{layout}: {b.name} left the pile area: {p}"
        assert speed < 0.05, f"{layout}: {b.name} still moves ({speed:.3f} m/s)"
