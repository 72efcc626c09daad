"""The episode diagram: its wiring (the control path and the side branch), a one-bag pick and
place in simulation, and its episode.json with the resolved scenario that reproduces the run."""

import json
import math

import pytest
import yaml
from helpers import quiet_episode

from pile_retrieval.diagrams.episode import build_episode
from pile_retrieval.diagrams.perception_config import config_from_scenario
from pile_retrieval.diagrams.scenario import SCENARIO_DIR
from pile_retrieval.diagrams.scenario_loader import (
    load_scenario,
    load_scenario_text,
    scenario_from_raw,
)

ONE_BAG = """
name: one_bag
seed: 0
target: red
planner: {name: scripted}
station: {render: false}
supervisor: {max_actions: 2}
bags:
  - {name: red, color: [0.8, 0.1, 0.1],
     size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.60, 0.05, 0.021], rpy_deg: [0, 0, 30]}
"""


def _connections(diagram) -> dict:
    """(system name, input port name) -> (system name, output port name)."""
    out = {}
    for (sys_in, i), (sys_out, o) in diagram.connection_map().items():
        out[(sys_in.get_name(), sys_in.get_input_port(i).get_name())] = (
            sys_out.get_name(),
            sys_out.get_output_port(o).get_name(),
        )
    return out


def test_the_control_path_reads_the_planner_and_the_recorder_is_a_side_branch():
    s = load_scenario(SCENARIO_DIR / "single_visible.yaml")
    ep = build_episode(s)
    c = _connections(ep.diagram)
    assert c[("supervisor", "decision")] == ("nbo_planner", "decision")
    assert c[("supervisor", "target_check")] == ("pile_monitor", "target_check")
    assert c[("pick_and_place", "request")] == ("supervisor", "request")
    assert c[("nbo_planner", "segmentation")] == ("segmenter", "segmentation")
    assert c[("nbo_planner", "target_estimate")] == ("target_estimator", "target_estimate")
    assert c[("recorder", "awaiting_decision")] == ("supervisor", "awaiting_decision")
    # Nothing reads the recorder, and the robot's planner reads nothing of the truth.
    assert ep.recorder.num_output_ports() == 0
    assert not [k for k, v in c.items() if v[0] == "pile_monitor" and k[0] == "nbo_planner"]
    names = {sys_.get_name() for sys_ in ep.diagram.GetSystems()}
    assert {
        "station",
        "segmenter",
        "target_estimator",
        "nbo_planner",
        "supervisor",
        "pick_and_place",
        "pile_monitor",
        "recorder",
    } <= names


@pytest.mark.parametrize(
    "scenario, overrides",
    [("single_visible.yaml", []), ("mug_pour.yaml", ["planner.name=nbo-task"])],
)
def test_every_reader_of_the_camera_pose_reads_the_one_correction(scenario, overrides):
    """The segmenter, the object's pose estimator, task grasping, the task planner and the
    recorder read camera_pose's X_WC; only camera_pose reads the station's calibrated pose."""
    c = _connections(build_episode(load_scenario(SCENARIO_DIR / scenario, overrides)).diagram)
    readers = {k[0]: v for k, v in c.items() if k[1] == "X_WC"}
    assert readers.pop("camera_pose") == ("station", "camera.X_WC")
    assert {"segmenter", "recorder"} <= set(readers)
    if overrides:
        assert {"target_estimator", "nbo_task_planner"} <= set(readers), sorted(readers)
    assert set(readers.values()) == {("camera_pose", "X_WC")}
    raw = [k for k, v in c.items() if v == ("station", "camera.X_WC")]
    assert raw == [("camera_pose", "X_WC")]


def test_truth_planners_read_the_monitor():
    s = load_scenario(SCENARIO_DIR / "single_visible.yaml", ["planner.name=oracle"])
    c = _connections(build_episode(s).diagram)
    assert c[("oracle_planner", "bags")] == ("pile_monitor", "bags")
    assert c[("oracle_planner", "segmentation")] == ("segmenter", "segmentation")
    s = load_scenario(SCENARIO_DIR / "single_visible.yaml", ["planner.name=scripted"])
    ep = build_episode(s)
    c = _connections(ep.diagram)
    assert c[("scripted_planner", "on_top")] == ("pile_monitor", "on_top")
    assert ep.perception is None  # no camera processing for the scripted planner


@pytest.mark.slow
def test_one_bag_pick_and_place_in_simulation(tmp_path):
    s = load_scenario_text(ONE_BAG)
    r = quiet_episode(s, tmp_path)
    assert r["success"], r["reason"]
    assert r["actions"] == 1 and r["removed"] == []
    rec = r["records"][0]
    assert rec["outcome"] == "done" and rec["closed_width"] > 0.05  # the bag was between the pads
    p = r["final_positions"]["red"]
    assert math.hypot(p[0] - 0.30, p[1] + 0.45) < 0.04 and p[2] < 0.04
    on_disk = json.loads((tmp_path / "episode.json").read_text())
    for key in (
        "scenario",
        "planner",
        "seed",
        "success",
        "actions",
        "removed",
        "target",
        "sim_time_s",
        "wall_time_s",
        "records",
        "decisions",
        "config",
    ):
        assert key in on_disk
    # Where the wall time went, and the Simulator's counts: a step every time_step.
    split = on_disk["wall_split_s"]
    assert set(split) == {"build", "simulate", "write"} and min(split.values()) >= 0.0
    assert sum(split.values()) == pytest.approx(on_disk["wall_time_s"], abs=0.05)
    steps = on_disk["simulator"]["steps"]
    assert steps == pytest.approx(on_disk["sim_time_s"] / s.station.time_step, rel=0.02)
    assert on_disk["simulator"]["unrestricted_updates"] >= steps  # the plant steps by one
    # The resolved scenario reproduces the run: it loads back to the same Scenario.
    again = scenario_from_raw(yaml.safe_load((tmp_path / "scenario.yaml").read_text()))
    assert again == s
    assert on_disk["config"]["supervisor"]["max_actions"] == 2
    # What the episode derived from the pile is written beside it.
    derived = on_disk["derived_config"]
    assert derived["perception"]["colors"] == [c.name for c in config_from_scenario(s).colors]
    assert derived["perception"]["bag_max_size"] == [0.2, 0.11]
    assert derived["perception"]["footprint_bag_size"] == pytest.approx(list(s.largest_bag()[:2]))
    assert derived["planner"]["grasp"]["max_pad_depth"] == min(
        s.planner.config.grasp.max_pad_depth, max(b.size[2] for b in s.bags)
    )


def test_a_target_carried_off_is_recorded():
    # A hand-built end of an episode: blue was taken off red's stack and red went with it, into
    # the drop bin. The simulator's truth says so in episode.json, whether or not the camera
    # saw it (systems/test_supervisor.py: the camera's view of the bin ends the episode).
    from pile_retrieval.diagrams.recording import EpisodeRecorder, episode_result
    from pile_retrieval.systems.supervisor import SupervisorState
    from pile_retrieval.truth.bag_state import flat_bag

    s = load_scenario_text(ONE_BAG)
    drop = s.drop
    final = {"red": flat_bag("red", drop[0] + 0.03, drop[1], 0.0, 0.04, (0.14, 0.085, 0.04))}
    r = episode_result(
        s, SupervisorState(reason="test"), EpisodeRecorder(0.05), final, {"red": 100}, 10.0, "test"
    )
    assert r["target_carried_off"] and not r["target_carried_off_seen"] and not r["success"]
    final = {"red": flat_bag("red", 0.6, 0.0, 0.0, 0.04, (0.14, 0.085, 0.04))}
    r = episode_result(
        s,
        SupervisorState(reason="test", target_carried_off=True),
        EpisodeRecorder(0.05),
        final,
        {"red": 100},
        10.0,
        "test",
    )
    assert r["target_carried_off"] and r["target_carried_off_seen"]


def test_success_is_the_supervisors_verdict():
    # The target rests at its place in the final state, but only the supervisor's DONE (it saw
    # the target resting there through truth.monitor's target_check) makes the episode a
    # success: a run cut short before that check is not one.
    from pile_retrieval.diagrams.recording import EpisodeRecorder, episode_result
    from pile_retrieval.systems.supervisor import EpisodeMode, SupervisorState
    from pile_retrieval.truth.bag_state import flat_bag

    s = load_scenario_text(ONE_BAG)
    final = {"red": flat_bag("red", s.place[0], s.place[1], 0.0, 0.04, (0.14, 0.085, 0.04))}
    for mode, success in (
        (EpisodeMode.DONE, True),
        (EpisodeMode.PLAN, False),
        (EpisodeMode.FAILED, False),
    ):
        r = episode_result(
            s,
            SupervisorState(mode=mode, reason="test"),
            EpisodeRecorder(0.05),
            final,
            {"red": 100},
            10.0,
            "test",
        )
        assert r["success"] is success


def test_a_system_that_raises_ends_the_episode_with_its_reason(tmp_path, monkeypatch):
    # A fault inside the loop (here the planner raising, as a solver failing to converge or a
    # NaN state would raise in AdvanceTo) ends the episode; episode.json says why.
    from pile_retrieval.truth import scripted

    def broken(*args, **kwargs):
        raise RuntimeError("solver failed to converge\nsecond line")

    monkeypatch.setattr(scripted, "scripted_plan", broken)
    r = quiet_episode(load_scenario_text(ONE_BAG), tmp_path)
    assert not r["success"] and r["fault"] == "RuntimeError: solver failed to converge"
    assert "stopped at t =" in r["reason"] and (tmp_path / "episode.json").exists()


def test_a_state_that_turns_nan_ends_the_episode_with_its_reason(tmp_path, monkeypatch):
    # The bag's last position coordinate in the plant's state is set to NaN once the simulation
    # has started: the run stops at the next check, says why, and writes episode.json.
    import numpy as np
    from pydrake.all import Simulator

    from pile_retrieval.diagrams import episode_simulation

    class NanAfterStart(Simulator):
        def Initialize(self):
            status = super().Initialize()
            plant = self.get_system().GetSubsystemByName("station").GetSubsystemByName("plant")
            ctx = plant.GetMyMutableContextFromRoot(self.get_mutable_context())
            x = ctx.get_mutable_discrete_state(0)  # SetPositions refuses a NaN
            x.SetAtIndex(plant.num_positions() - 1, np.nan)
            return status

    monkeypatch.setattr(episode_simulation, "Simulator", NanAfterStart)
    r = quiet_episode(load_scenario_text(ONE_BAG), tmp_path)
    assert not r["success"] and "non-finite" in r["fault"]
    assert "stopped at t =" in r["reason"] and (tmp_path / "episode.json").exists()
    assert json.loads((tmp_path / "episode.json").read_text())["fault"] == r["fault"]


def _decisions_and_outcomes(r: dict) -> dict:
    """episode.json without what depends on the machine (timings, wall time, paths)."""

    def strip(d):
        if isinstance(d, dict):
            return {
                k: strip(v)
                for k, v in d.items()
                if not k.endswith("_ms") and k not in ("wall_time_s", "figures", "replay_bytes")
            }
        if isinstance(d, list):
            return [strip(v) for v in d]
        return d

    return strip(
        {
            k: r[k]
            for k in (
                "success",
                "actions",
                "removed",
                "reason",
                "decisions",
                "records",
                "final_positions",
                "sim_time_s",
            )
        }
    )


@pytest.mark.slow
def test_the_same_scenario_planner_and_seed_give_the_same_episode(tmp_path):
    s = load_scenario(SCENARIO_DIR / "single_visible.yaml", ["supervisor.max_actions=1"])
    runs = [quiet_episode(s, tmp_path / str(k)) for k in range(2)]
    assert runs[0]["decisions"], "the planner decided nothing"
    assert _decisions_and_outcomes(runs[0]) == _decisions_and_outcomes(runs[1])
