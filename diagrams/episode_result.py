"""episode.json of a run episode: the recorder's result (diagrams/recording.py) with the fields the
run adds (fault, derived config, the drawn world, task grasp, replay size), and the summary
printed after it."""

from pile_retrieval.diagrams import recording


def task_grasp_result(scenario, record) -> dict:
    """episode.json's task fields: the task, and whether the target was carried by its part
    throughout (truth.task_grasp; False when it was never carried, None without a task)."""
    if record is None:
        return {"task": scenario.task, "task_grasp_success": None, "task_grasp": None}
    return {
        "task": scenario.task,
        "task_grasp_success": bool(record.success),
        "task_grasp": {
            "carried_samples": record.carried,
            "inside_samples": record.inside,
            "contact_points_O": record.points_O[::10],
        },
    }


def assemble_result(
    scenario, ep, state, final: dict, sim_time: float, reason: str, error, trial
) -> dict:
    """The episode.json dict of the simulated episode `ep` (a diagrams.episode.Episode, its run's
    outcome from diagrams.episode_simulation.simulate_episode), before its replay size, figures
    and wall time."""
    labels = ep.handles.bag_labels
    result = recording.episode_result(
        scenario, state, ep.recorder, final, labels, sim_time, reason, trial
    )
    result["fault"] = error  # the simulation or a system failed (the reason says where)
    result["derived_config"] = recording.derived_config(ep.segmenter_setup, ep.planner_config)
    # The world the simulator drew for the trial (scenario.randomization; null: none given).
    draw = ep.handles.draw
    result["randomization"] = None if draw.is_empty else draw.to_dict()
    result.update(task_grasp_result(scenario, ep.task_grasp))
    result["replay_bytes"] = None  # size of recording.html (with sim_time_s: bytes per minute)
    return result


def print_summary(scenario, result: dict, out, reason: str, replayed: bool) -> None:
    """The lines run_episode prints: the outcome, where the log, the replay (replayed) and the
    step figures are."""
    task = (
        f" task {result['task']}: grasp {'ok' if result['task_grasp_success'] else 'not'} "
        f"by its part"
        if result["task"]
        else ""
    )
    print(
        f"episode {scenario.name}: success={result['success']}{task} actions={result['actions']} "
        f"removed={result['removed']} sim {result['sim_time_s']:.1f} s, "
        f"wall {result['wall_time_s']:.1f} s ({reason})"
    )
    print(f"log:    {out / 'episode.json'} (resolved scenario: {out / 'scenario.yaml'})")
    if replayed:
        per_min = result["replay_bytes"] / max(result["sim_time_s"], 1e-9) * 60
        print(
            f"replay: {out / 'recording.html'} (open it in a browser; "
            f"{result['replay_bytes'] / 1e6:.1f} MB, {per_min / 1e6:.1f} MB per simulated "
            "minute)"
        )
    if result["figures"]:
        print(
            f"step figures: {out}/decision_<k>.png ({len(result['figures'])}: "
            f"{', '.join(result['figures'])})"
        )
