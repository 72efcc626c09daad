"""One episode of a scenario run end to end: its diagram built (diagrams/episode.py), simulated
(diagrams/episode_simulation.py) and its outputs written to a folder: episode.json,
scenario.yaml, the replay (recording.html) and the decision figures."""

import json
import socket
import time
from pathlib import Path

from pydrake.all import Meshcat, MeshcatParams

from pile_retrieval.diagrams import recording, replay
from pile_retrieval.diagrams.episode import build_episode
from pile_retrieval.diagrams.episode_result import assemble_result, print_summary
from pile_retrieval.diagrams.episode_simulation import simulate_episode
from pile_retrieval.diagrams.scenario import Scenario, scenario_yaml
from pile_retrieval.systems.camera import intrinsics


def _free_port(start: int = 7100) -> int:
    for port in range(start, start + 200):
        with socket.socket() as s:
            try:
                s.bind(("localhost", port))
                return port
            except OSError:
                continue
    raise RuntimeError("no free local port for Meshcat")


def run_episode(
    scenario: Scenario,
    out_dir="runs/episode",
    record: bool = True,
    figures: bool = True,
    progress: bool = True,
    verbose: bool = True,
    trial: int | None = None,
    max_sim_time: float | None = None,
) -> dict:
    """Builds and runs one episode of `scenario` as given (perturb it with
    diagrams.scenario.perturbed for a trial); writes out_dir/episode.json, scenario.yaml (the
    resolved scenario: it reproduces the run), recording.html (record) and decision_<k>.png
    (figures); returns the episode.json dict. "actions" counts every pick-and-place attempt
    that moved the arm; "removed" the bags other than the target picked with outcome "done"
    (named by the label image); "success": the target rests at its place (truth)."""
    t_wall = time.time()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meshcat = Meshcat(MeshcatParams(host="localhost", port=_free_port())) if record else None
    ep = build_episode(scenario, meshcat, figures)
    t_built = time.time()
    if max_sim_time is None:
        max_sim_time = scenario.supervisor.settle_s + 14.0 * scenario.supervisor.max_actions
    state, sim_time, reason, final, error = simulate_episode(ep, max_sim_time, progress)
    t_simulated = time.time()
    result = assemble_result(scenario, ep, state, final, sim_time, reason, error, trial)
    (out / "scenario.yaml").write_text(scenario_yaml(scenario))
    if meshcat is not None:
        decisions = [
            (k, e.t, ep.recorder.capture_at(e.t)) for k, e in enumerate(state.decisions, start=1)
        ]
        result["replay_bytes"] = replay.save_replay(
            ep.replay, meshcat, decisions, out / "recording.html", actions=state.actions
        )
    if figures:
        cam = scenario.camera
        result["figures"] = recording.write_figures(
            result,
            ep.recorder,
            intrinsics(cam.width, cam.height, cam.fov_y_deg),
            ep.handles.bag_labels,
            out,
        )
    t_end = time.time()
    result["wall_time_s"] = round(t_end - t_wall, 2)
    # Where the wall time went: building the diagram, simulating (the plant's steps, every
    # system's updates and the perceive-and-plan steps, whose own times are in the decisions'
    # timing_ms) and writing the outputs; and the Simulator's counts.
    result["wall_split_s"] = {
        "build": round(t_built - t_wall, 3),
        "simulate": round(t_simulated - t_built, 3),
        "write": round(t_end - t_simulated, 3),
    }
    result["simulator"] = ep.simulator_statistics
    (out / "episode.json").write_text(json.dumps(result, indent=2))
    if verbose:
        print_summary(scenario, result, out, reason, meshcat is not None)
    return result
