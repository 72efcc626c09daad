"""Running a built episode under one Simulator, with a progress bar, until the supervisor's
verdict, the simulated time limit or a failure."""

import numpy as np
from pydrake.all import EventStatus, Simulator


def _bags(ep, context) -> dict:
    return ep.monitor.GetOutputPort("bags").Eval(ep.monitor.GetMyContextFromRoot(context))


def _finite(bags: dict) -> bool:
    return all(np.isfinite(b.p_WO).all() for b in bags.values())


def simulate_episode(ep, max_sim_time: float, progress: bool):
    """Runs the episode `ep` (a diagrams.episode.Episode) until the supervisor finishes or
    max_sim_time; returns (state, sim time, reason, final bag states, error). The simulator stops
    at the step where the supervisor finishes, so the final state is the one its verdict was made
    on; the Simulator's counts of steps and events are left in ep.simulator_statistics. A
    simulation that fails (the solver does not converge, the state turns NaN) or a system that
    raises ends the episode with the reason; the last good state is what the episode reports."""
    from tqdm import tqdm

    simulator = Simulator(ep.diagram)
    simulator.set_target_realtime_rate(0.0)
    context = simulator.get_mutable_context()
    sup_context = ep.supervisor.GetMyContextFromRoot(context)
    state_port = ep.supervisor.GetOutputPort("state")

    def stop_when_finished(root_context):
        if state_port.Eval(ep.supervisor.GetMyContextFromRoot(root_context)).finished:
            return EventStatus.ReachedTermination(ep.supervisor, "the supervisor finished")
        return EventStatus.Succeeded()

    simulator.set_monitor(stop_when_finished)
    if ep.visualizer is not None:
        ep.visualizer.StartRecording(set_transforms_while_recording=False)
    simulator.Initialize()
    bar = tqdm(
        total=round(max_sim_time, 1),
        unit="sim s",
        disable=not progress,
        bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} sim s [{elapsed}<{remaining}]{postfix}",
    )
    state = state_port.Eval(sup_context)
    final, error = _bags(ep, context), None
    while context.get_time() < max_sim_time - 1e-9 and not state.finished:
        t0 = context.get_time()
        try:
            simulator.AdvanceTo(min(t0 + 0.25, max_sim_time))
            bags = _bags(ep, context)
            if not _finite(bags):
                raise FloatingPointError("the simulation diverged (a bag's pose is not finite)")
        except Exception as e:  # noqa: BLE001 - the episode ends with the reason, not a traceback
            error = (
                f"{type(e).__name__}: {str(e).strip().splitlines()[0] if str(e).strip() else ''}"
            )
            break
        final = bags
        bar.update(context.get_time() - t0)
        state = state_port.Eval(sup_context)
        bar.set_postfix_str(f"{state.mode.name} actions={state.n_actions}", refresh=False)
    bar.total = bar.n = round(context.get_time(), 1)  # ended early: show the bar complete
    bar.refresh()
    bar.close()
    if error is not None:
        reason = f"the episode stopped at t = {context.get_time():.2f} s: {error}"
    elif state.finished:
        reason = state.reason
    else:
        reason = f"simulated time limit ({max_sim_time:.0f} s) reached"
    ep.simulator_statistics = {
        "steps": simulator.get_num_steps_taken(),
        "unrestricted_updates": simulator.get_num_unrestricted_updates(),
        "discrete_updates": simulator.get_num_discrete_updates(),
        "publishes": simulator.get_num_publishes(),
    }
    ep.task_grasp = (
        None
        if ep.task_judge is None
        else ep.task_judge.GetOutputPort("task_grasp").Eval(
            ep.task_judge.GetMyContextFromRoot(context)
        )
    )
    return state, context.get_time(), reason, final, error
