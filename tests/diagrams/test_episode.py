"""Episode runner: ground-truth helpers, the scripted planner and the supervisor in isolation,
and a one-bag pick and place in simulation."""

import json
import math

import numpy as np
import pytest
from pydrake.all import AbstractValue, RigidTransform, RotationMatrix, Simulator

from diagrams.episode import (
    BagTruth,
    EpisodeMode,
    GraspGeometry,
    ScriptedPlanner,
    Supervisor,
    SupervisorParams,
    at_place,
    bag_grasp,
    blocking_bags,
    check_remove,
    covering_bags,
    on_top_fraction,
    run_episode,
)
from diagrams.scenario import ScenarioError, load_scenario_text
from systems.pick_and_place import Decision, PickRequest, PickStatus

ONE_BAG = """
name: one_bag
bag_model: lumped
seed: 0
target: red
place: [0.30, -0.45, 0.05]
drop: [0.30, 0.45, 0.05]
bags:
  - {name: red, color: [0.8, 0.1, 0.1], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.60, 0.05, 0.021], rpy_deg: [0, 0, 30]}
"""

TWO_BAGS = ONE_BAG.replace("name: one_bag", "name: two_bags") + \
    "  - {name: blue, color: [0.1, 0.2, 0.8], size: [0.14, 0.085, 0.04], mass: 0.12, " \
    "xyz: [0.62, 0.05, 0.065], rpy_deg: [0, 0, 0]}\n"

SIZE = np.array([0.14, 0.085, 0.04])


def truth(name, xyz, yaw_deg=0.0, size=SIZE):
    X = RigidTransform(RotationMatrix.MakeZRotation(math.radians(yaw_deg)), xyz)
    return BagTruth(name, np.array(xyz, float), X, np.array([xyz]), np.asarray(size, float))


def test_on_top_fraction_known_answers():
    a = truth("a", [0.6, 0.0, 0.02])
    assert on_top_fraction(a, a) == 0.0  # same height: not on top
    # Shifted by half its length along x and one layer up: half of it lies on a.
    b = truth("b", [0.67, 0.0, 0.06])
    assert on_top_fraction(b, a) == pytest.approx(0.5, abs=0.06)
    assert on_top_fraction(a, b) == 0.0  # below
    far = truth("far", [0.6, 0.3, 0.06])
    assert on_top_fraction(far, a) == 0.0


def test_draped_bag_counts_cell_by_cell():
    # A two-cell bag whose centre is hardly higher than the target's: one cell lies on the
    # target's end, the other on the table beside it.
    t = truth("t", [0.6, 0.0, 0.02])
    lo = RigidTransform([0.72, 0.0, 0.02])
    hi = RigidTransform([0.65, 0.0, 0.06])
    d = BagTruth("d", np.array([0.685, 0.0, 0.04]), hi, np.array([[0.65, 0, 0.06], [0.72, 0, 0.02]]),
                 SIZE, [hi, lo])
    assert on_top_fraction(d, t) == pytest.approx(0.055 / 0.14, abs=0.03)  # 5.5 cm of 14
    assert covering_bags({"t": t, "d": d}, "t") == ["d"]


def test_covering_bags_top_first():
    bags = {"red": truth("red", [0.6, 0, 0.02]),
            "mid": truth("mid", [0.62, 0.03, 0.06]),
            "top": truth("top", [0.58, -0.02, 0.10], 90),
            "beside": truth("beside", [0.6, 0.2, 0.02]),
            "below": truth("below", [0.6, 0.0, -0.02])}
    assert covering_bags(bags, "red") == ["top", "mid"]


def test_blocking_bags_takes_the_ones_on_top_first():
    # "b" covers the target; "c" lies on b's far end only (not over the target), "d" on c.
    bags = {"red": truth("red", [0.6, 0, 0.02]),
            "b": truth("b", [0.6, 0.06, 0.06], 90),
            "c": truth("c", [0.6, 0.16, 0.10], 90),
            "d": truth("d", [0.6, 0.25, 0.14], 90),
            "beside": truth("beside", [0.4, -0.2, 0.02])}
    assert covering_bags(bags, "red") == ["b"]
    assert blocking_bags(bags, "red") == ["d", "c", "b"]


def test_bag_grasp_straddles_short_side():
    geom = GraspGeometry(tip_offset=0.04, max_opening=0.11)
    bag = truth("b", [0.6, 0.1, 0.02], yaw_deg=30)
    X_WG, width = bag_grasp(bag, geom)
    R = X_WG.rotation().matrix()
    # Closing along the bag's short (y) axis, approach straight down, tips 1 cm above the table.
    y_bag = np.array([-math.sin(math.radians(30)), math.cos(math.radians(30)), 0])
    assert abs(R[:, 1] @ y_bag) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(X_WG.translation(), [0.6, 0.1, 0.05], atol=1e-12)
    assert width == pytest.approx(0.105)
    wide = truth("w", [0.6, 0.1, 0.02], size=[0.16, 0.12, 0.04])
    assert bag_grasp(wide, geom)[1] == pytest.approx(0.11)  # capped at the stroke


def test_at_place():
    assert at_place([0.31, -0.44, 0.02], [0.30, -0.45, 0.05])
    assert not at_place([0.36, -0.45, 0.02], [0.30, -0.45, 0.05])
    assert not at_place([0.30, -0.45, 0.30], [0.30, -0.45, 0.05])  # still in the gripper


def test_check_remove():
    s = load_scenario_text(TWO_BAGS)
    check_remove(s, ["blue"])
    for bad, word in ((["nope"], "names no bag"), (["red"], "target"),
                      (["blue", "blue"], "twice")):
        with pytest.raises(ScenarioError, match=word):
            check_remove(s, bad)


def _poses_for(bags_xyz):
    """body_poses list with one body per bag (body i = bag i)."""
    return [RigidTransform(xyz) for xyz in bags_xyz]


def test_scripted_planner_order_then_target():
    s = load_scenario_text(TWO_BAGS)
    geom = GraspGeometry(tip_offset=0.04, max_opening=0.11)
    bodies = {"red": [0], "blue": [1]}
    for remove in (["blue"], None):
        planner = ScriptedPlanner(s, bodies, geom, remove=remove)
        ctx = planner.CreateDefaultContext()
        port = planner.GetInputPort("body_poses")
        port.FixValue(ctx, AbstractValue.Make(_poses_for([[0.6, 0.05, 0.02], [0.62, 0.05, 0.06]])))
        d = planner.GetOutputPort("decision").Eval(ctx)
        assert d.kind == "pick" and d.what == "blue" and not d.is_target
        np.testing.assert_allclose(d.request.place, s.drop)
        # blue gone to the bin: the target is next, to the place.
        port.FixValue(ctx, AbstractValue.Make(_poses_for([[0.6, 0.05, 0.02], [0.3, 0.45, 0.02]])))
        d = planner.GetOutputPort("decision").Eval(ctx)
        assert d.kind == "pick" and d.what == "red" and d.is_target
        np.testing.assert_allclose(d.request.place, s.place)
        # The target at its place: done.
        port.FixValue(ctx, AbstractValue.Make(_poses_for([[0.3, -0.45, 0.02], [0.3, 0.45, 0.02]])))
        assert planner.GetOutputPort("decision").Eval(ctx).kind == "done"


def _supervisor(max_actions=15):
    sup = Supervisor([0], [0.3, -0.45, 0.05],
                     SupervisorParams(settle_s=0.2, between_s=0.1, max_actions=max_actions))
    ctx = sup.CreateDefaultContext()
    req = PickRequest(id=-1, X_WG=RigidTransform([0.6, 0, 0.05]), width=0.1,
                      place=np.array([0.3, -0.45, 0.05]), what="red")
    sup.GetInputPort("decision").FixValue(
        ctx, AbstractValue.Make(Decision(kind="pick", what="red", is_target=True, request=req)))
    sup.GetInputPort("status").FixValue(ctx, AbstractValue.Make(PickStatus()))
    sup.GetInputPort("body_poses").FixValue(ctx, AbstractValue.Make(_poses_for([[0.6, 0, 0.02]])))
    sim = Simulator(sup, ctx)
    sim.Initialize()
    return sup, ctx, sim


def test_supervisor_plans_picks_and_succeeds():
    sup, ctx, sim = _supervisor()
    sim.AdvanceTo(0.15)
    assert sup.GetOutputPort("log").Eval(ctx).mode == EpisodeMode.SETTLE
    assert sup.GetOutputPort("request").Eval(ctx).id < 0  # no request yet
    sim.AdvanceTo(0.4)
    log = sup.GetOutputPort("log").Eval(ctx)
    assert log.mode == EpisodeMode.PICK
    req = sup.GetOutputPort("request").Eval(ctx)
    assert req.id == 1 and req.what == "red"
    # The pick finishes, the target now rests at the place: DONE with success.
    sup.GetInputPort("status").FixValue(ctx, AbstractValue.Make(
        PickStatus(request_id=1, outcome="done", t_start=0.3, t_end=0.5)))
    sup.GetInputPort("body_poses").FixValue(
        ctx, AbstractValue.Make(_poses_for([[0.3, -0.45, 0.02]])))
    sim.AdvanceTo(1.0)
    log = sup.GetOutputPort("log").Eval(ctx)
    assert log.mode == EpisodeMode.DONE and log.success and log.actions == 1
    assert log.records[0]["outcome"] == "done" and log.records[0]["what"] == "red"


def test_supervisor_retries_then_gives_up():
    sup, ctx, sim = _supervisor()
    last_id = 0
    for k in range(10):
        sim.AdvanceTo(ctx.get_time() + 0.3)
        log = sup.GetOutputPort("log").Eval(ctx)
        if log.finished:
            break
        req = sup.GetOutputPort("request").Eval(ctx)
        if req.id != last_id:  # a new (re-planned) pick: report a miss
            last_id = req.id
            sup.GetInputPort("status").FixValue(ctx, AbstractValue.Make(
                PickStatus(request_id=req.id, outcome="missed")))
    assert log.mode == EpisodeMode.FAILED and not log.success
    p = SupervisorParams()
    assert log.actions == p.max_retries + 1 and "missed" in log.reason


def test_supervisor_unreachable_fails_without_counting():
    sup, ctx, sim = _supervisor()
    sim.AdvanceTo(0.4)
    sup.GetInputPort("status").FixValue(ctx, AbstractValue.Make(
        PickStatus(request_id=1, outcome="unreachable", detail="grasp pose unreachable")))
    sim.AdvanceTo(0.6)
    log = sup.GetOutputPort("log").Eval(ctx)
    assert log.mode == EpisodeMode.FAILED and log.actions == 0 and "unreachable" in log.reason


@pytest.mark.slow
def test_one_bag_pick_and_place_in_simulation(tmp_path):
    from diagrams.station import StationConfig
    s = load_scenario_text(ONE_BAG)
    r = run_episode(s, out_dir=tmp_path, record=False, progress=False, max_actions=2,
                    station_config=StationConfig(render=False), verbose=False)
    assert r["success"], r["reason"]
    assert r["actions"] == 1 and r["removed"] == []
    rec = r["records"][0]
    assert rec["outcome"] == "done" and rec["closed_width"] > 0.05  # the bag was between the pads
    p = r["final_positions"]["red"]
    assert math.hypot(p[0] - 0.30, p[1] + 0.45) < 0.04 and p[2] < 0.04
    on_disk = json.loads((tmp_path / "episode.json").read_text())
    for key in ("scenario", "planner", "seed", "success", "actions", "removed", "target",
                "sim_time_s", "wall_time_s", "records"):
        assert key in on_disk


def _cli():
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parent.parent / "scripts" / "run_episode.py"
    spec = importlib.util.spec_from_file_location("run_episode_cli", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.main


@pytest.mark.parametrize("args,words", [
    (["--scenario", "no/such.yaml"], "cannot read"),
    (["--scenario", "models/scenarios/four_square.yaml", "--remove", "green,purple"], "purple"),
    (["--scenario", "models/scenarios/four_square.yaml", "--planner", "psychic"], "psychic"),
])
def test_cli_bad_input_one_line_exit_2(args, words, capsys, tmp_path, monkeypatch):
    from pathlib import Path
    monkeypatch.chdir(Path(__file__).resolve().parent.parent)
    assert _cli()(args + ["--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error:") and words in err
