"""PileRetrieval-v0: the retrieval episode as a Gymnasium environment, on Drake's own
pydrake.gym.DrakeGymEnv.

The episode is the one diagrams/episode.py builds for a scenario, with the planner replaced
by the agent planner (systems/agent_planner.py): the supervisor asks it for a decision
whenever the arm is free, and it answers with the slot the env's action names.

    reset(seed)  draws a pile, (scenario file, trial), from the env's list with the env's
                 np_random (so the seed picks both), builds its episode (kept for the next
                 draws of that pile) and simulates it until the supervisor first asks for a
                 decision;
    step(a)      the agent planner picks slot a; the simulator runs the pick-and-place, as in
                 an episode, until the supervisor asks for the next decision or finishes (a
                 monitor of the Simulator stops it there, not a fixed time step).

Observation (observation.py): the camera's rgb and depth, the segmentation's labels and the
target estimate's mask, at the instant the supervisor's decision reads them.
Action: Discrete(slots), slot i = region i of the labels; info["action_mask"] (int8) marks the
slots with a grasp, info["grasps"] their x, y, theta, opening (systems/agent_planner.py
grasp_rows). An action on an empty slot gives up: the episode ends (terminated, no success).
Reward: -1 per step (one pick, whether or not the arm could reach it), +10 when the target
rests at its place. terminated: the supervisor finished (success, give-up, the target carried
off to the drop bin, too many unreachable picks, a pick timed out); truncated: the action
budget (supervisor.max_actions: picks that moved the arm) is spent, a step's simulated time
ran past its limit, or the simulation failed (info["error"]).
"""

import json
from collections import OrderedDict
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from pydrake.gym import DrakeGymEnv
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus

from pile_retrieval.diagrams.episode import build_episode
from pile_retrieval.diagrams.scenario import SCENARIO_DIR, ScenarioError, perturbed
from pile_retrieval.diagrams.scenario_loader import load_scenario
from pile_retrieval.gym.observation import estimate_mask, observation, observation_space
from pile_retrieval.systems.agent_planner import AgentPlanner, grasp_rows
from pile_retrieval.systems.camera import intrinsics
from pile_retrieval.systems.supervisor import EpisodeMode

# The agent planner, by the name a scenario's planner.name takes (diagrams/plugins.py).
AGENT_PLANNER = "pile_retrieval.systems.agent_planner:AgentPlanner"
# The shipped scenarios of paper 000's Table II (the bag piles), the default pool.
TABLE_II = (
    "single_visible",
    "twin_touching",
    "hierarchical_line",
    "four_square",
    "fan",
    "buried",
    "mixed_pile",
)
# Trials of each scenario file a pool entry without a trial stands for (the ones the shipped
# scenarios were tuned on).
DEFAULT_TRIALS = 5
# Reward of a step, and of the target resting at its place.
STEP_REWARD = -1.0
SUCCESS_REWARD = 10.0
# Built episodes kept across resets (and envs of one process), the least recently used
# dropped first.
_EPISODES: OrderedDict = OrderedDict()


def table_ii_files() -> list[str]:
    return [str(SCENARIO_DIR / f"{name}.yaml") for name in TABLE_II]


def scenario_pool(scenarios=None, trials: int = DEFAULT_TRIALS) -> list[tuple[str, int]]:
    """The (scenario file, trial) piles of `scenarios`: files (each standing for its trials
    0 .. trials - 1) or (file, trial) pairs; None: the Table II files."""
    if trials < 1:
        raise ScenarioError(f"trials must be an integer >= 1, got {trials!r}")
    out: list[tuple[str, int]] = []
    for entry in table_ii_files() if scenarios is None else scenarios:
        if isinstance(entry, (str, Path)):
            out.extend((str(Path(entry)), k) for k in range(trials))
        else:
            path, trial = entry
            if isinstance(trial, bool) or not isinstance(trial, (int, np.integer)) or trial < 0:
                raise ScenarioError(f"{path}: trial must be an integer >= 0, got {trial!r}")
            out.append((str(Path(path)), int(trial)))
    if not out:
        raise ScenarioError("scenarios is empty: name at least one scenario file")
    return out


def suite_pool(suite: str, split: str) -> list[tuple[str, int]]:
    """The (scenario file, trial) piles of a benchmark suite's split (benchmarks/; generated
    piles are written on first use, evaluation/suites.py)."""
    from pile_retrieval.evaluation import suites

    return scenario_pool(suites.split_scenarios(suite, split))


def agent_scenario(path: str, trial: int, overrides=()):
    """The scenario of pile (path, trial) with `overrides` ("field=value", diagrams/
    scenario.py apply_overrides) and the agent planner, perturbed as trial `trial`."""
    planner = f"planner.name={json.dumps(AGENT_PLANNER)}"
    return perturbed(load_scenario(path, [*overrides, planner]), trial)


def agent_episode(path: str, trial: int, overrides=(), keep: int = 4):
    """The built episode of agent_scenario(path, trial, overrides), kept for the next call
    (at most `keep` episodes are kept)."""
    key = (str(Path(path).resolve()), int(trial), tuple(overrides))
    if key in _EPISODES:
        _EPISODES.move_to_end(key)
        return _EPISODES[key]
    scenario = agent_scenario(path, trial, overrides)
    ep = build_episode(scenario, None, figures=False)
    _EPISODES[key] = (scenario, ep)
    while len(_EPISODES) > max(keep, 1):
        _EPISODES.popitem(last=False)
    return scenario, ep


class _Port:
    """What DrakeGymEnv evaluates as a port (observation, render): Eval(root context)."""

    def __init__(self, calc):
        self.Eval = calc


class PileRetrievalEnv(DrakeGymEnv):
    """PileRetrieval-v0 (the module docstring).

    scenarios: scenario files or (file, trial) pairs (scenario_pool; None: Table II);
    trials: how many trials a file stands for; suite, split: a benchmark suite's split
    instead (suite_pool; split default "dev", the one to tune and train on); overrides:
    "field=value" for every scenario (e.g. "camera.width=320"); max_actions:
    supervisor.max_actions; render_mode: None or "rgb_array" (the camera's image); keep:
    built episodes kept across resets."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(
        self,
        scenarios=None,
        trials: int = DEFAULT_TRIALS,
        suite: str | None = None,
        split: str | None = None,
        overrides=(),
        max_actions: int | None = None,
        render_mode: str | None = None,
        keep: int = 4,
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode is {render_mode!r}: allowed None, 'rgb_array'")
        if suite is not None:
            self._pool = suite_pool(suite, split or "dev")
        else:
            self._pool = scenario_pool(scenarios, trials)
        self._overrides = tuple(overrides) + (
            (f"supervisor.max_actions={int(max_actions)}",) if max_actions is not None else ()
        )
        self._keep = keep
        first = agent_scenario(*self._pool[0], self._overrides)
        cam = first.camera
        self._shape = (cam.height, cam.width)
        self._far = float(cam.depth_range[1])
        sup = first.supervisor
        # A step's simulated time: settling, one pick, settling again, and a margin.
        limit = sup.settle_s + sup.pick_timeout_s + sup.between_s + 5.0
        self.metadata = {"render_modes": ["rgb_array"]}  # DrakeGymEnv writes into its own
        super().__init__(
            simulator=self._make_simulator,
            time_step=limit,
            action_space=gym.spaces.Discrete(AgentPlanner.slots),
            observation_space=observation_space(cam.height, cam.width, self._far),
            reward=lambda system, context: 0.0,  # step() computes the reward
            reset_handler=self._advance_to_decision,  # type: ignore[arg-type]
            hardware=True,
        )
        self.metadata = {"render_modes": ["rgb_array"]}
        self.render_mode = render_mode  # type: ignore[assignment]
        self.info_handler = self._info
        self._ep: Any = None  # diagrams.episode.Episode of the pile drawn last
        self._scenario: Any = None  # its Scenario
        self._pile = self._pool[0]
        self._wait_for = 0  # the decisions the supervisor must have made before a stop
        self._error = ""

    # -- building ------------------------------------------------------------------------

    def _make_simulator(self, generator) -> Simulator:
        """The simulator of a pile drawn with np_random (DrakeGymEnv calls this at reset)."""
        self._pile = self._pool[int(self.np_random.integers(len(self._pool)))]
        scenario, ep = agent_episode(*self._pile, self._overrides, self._keep)
        cam = scenario.camera
        if (cam.height, cam.width, float(cam.depth_range[1])) != (*self._shape, self._far):
            raise ScenarioError(
                f"{self._pile[0]}: camera.width x height is {cam.width} x {cam.height}, its "
                f"far depth {cam.depth_range[1]}; the env's piles must share the first's "
                f"({self._shape[1]} x {self._shape[0]}, {self._far})"
            )
        self._scenario, self._ep = scenario, ep
        ep.recorder.captures.clear()
        simulator = Simulator(ep.diagram)
        simulator.set_target_realtime_rate(0.0)
        simulator.set_monitor(self._monitor)
        return simulator

    def _setup(self):
        """The ports DrakeGymEnv reads, on the episode's systems: the agent planner's
        "action", the observation and the camera's image."""
        ep = self._ep
        self.action_port = ep.planner.GetInputPort("action")
        self.observation_port = _Port(self._observe)
        self.render_rgb_port = _Port(
            lambda root: ep.station.GetOutputPort("camera.color_image").Eval(
                ep.station.GetMyContextFromRoot(root)
            )
        )

    # -- the simulator's stops -----------------------------------------------------------

    def supervisor_state(self, root=None):
        """The supervisor's SupervisorState (in `root`, default the simulator's context)."""
        root = root if root is not None else self.simulator.get_context()
        sup = self._ep.supervisor
        return sup.GetOutputPort("state").Eval(sup.GetMyContextFromRoot(root))

    def _monitor(self, root):
        """Stops the simulator where the supervisor asks for decision number _wait_for + 1
        (its next update reads the planner's decision), or has finished."""
        sup = self._ep.supervisor
        ctx = sup.GetMyContextFromRoot(root)
        state = sup.GetOutputPort("state").Eval(ctx)
        if state.finished:
            return EventStatus.ReachedTermination(sup, "the supervisor finished")
        if (
            state.mode == EpisodeMode.PLAN
            and len(state.decisions) >= self._wait_for
            and sup.GetOutputPort("awaiting_decision").Eval(ctx)
        ):
            return EventStatus.ReachedTermination(sup, "the supervisor asks for a decision")
        return EventStatus.Succeeded()

    def _fix_action(self, root, action: int) -> None:
        planner = self._ep.planner
        self.action_port.FixValue(planner.GetMyContextFromRoot(root), [float(action)])

    def _advance(self) -> None:
        """Runs the simulator to its next stop (the monitor) or the step's time limit; a
        failure is kept in _error."""
        self._error = ""
        ctx = self.simulator.get_context()
        try:
            self.simulator.AdvanceTo(ctx.get_time() + self.time_step)
            bags = self._ep.monitor.GetOutputPort("bags").Eval(
                self._ep.monitor.GetMyContextFromRoot(ctx)
            )
            if not all(np.isfinite(b.p_WO).all() for b in bags.values()):
                self._error = "the simulation diverged (a bag's pose is not finite)"
        except RuntimeError as e:
            self._error = f"{type(e).__name__}: {' '.join(str(e).split())[:300]}"

    def _advance_to_decision(self, simulator, context, seed) -> None:
        """reset_handler: from the pile's start to the supervisor's first decision."""
        self._fix_action(context, -1)  # read only by observers before the first step
        self._wait_for = 0
        simulator.Initialize()
        self._advance()

    # -- observations --------------------------------------------------------------------

    def _observe(self, root) -> dict:
        ep = self._ep
        st = ep.station.GetMyContextFromRoot(root)
        rgba = ep.station.GetOutputPort("camera.color_image").Eval(st).data
        depth = ep.station.GetOutputPort("camera.depth_image").Eval(st).data
        pose = ep.camera_pose
        X_WC = pose.GetOutputPort("X_WC").Eval(pose.GetMyContextFromRoot(root))
        segmenter, estimator = ep.perception
        seg = segmenter.GetOutputPort("segmentation").Eval(segmenter.GetMyContextFromRoot(root))
        te = estimator.GetOutputPort("target_estimate").Eval(estimator.GetMyContextFromRoot(root))
        cam = self._scenario.camera
        K = intrinsics(cam.width, cam.height, cam.fov_y_deg)
        mask = estimate_mask(te.points, te.outline, X_WC, K, self._shape)
        return observation(rgba, depth, seg.region_image, mask, self._far)

    def _candidates(self, root):
        planner = self._ep.planner
        return planner.GetOutputPort("candidates").Eval(planner.GetMyContextFromRoot(root))

    def _info(self, simulator) -> dict:
        root = simulator.get_context()
        cands = self._candidates(root)
        state = self.supervisor_state(root)
        return {
            "action_mask": cands.mask.astype(np.int8),
            "grasps": grasp_rows(cands.grasps),
            "scenario": self._scenario.name,
            "trial": int(self._pile[1]),
            "actions": int(state.n_actions),
            "decisions": len(state.decisions),
            "sim_time": float(root.get_time()),
            "reason": state.reason,
        }

    def planner_observation(self):
        """What a planner sees at the decision the env waits for: the agent planner's
        Observation (systems/user_planner.py: segmentation, exclusions, a fresh Scene, the
        target estimate on demand), for agents that plan on the robot's perception."""
        planner = self._ep.planner
        return planner.observe(planner.GetMyContextFromRoot(self.simulator.get_context()))

    # -- gym -----------------------------------------------------------------------------

    def step(self, action):
        """One pick-and-place of slot `action` (the module docstring)."""
        assert self.simulator, "You must call reset() first"
        root = self.simulator.get_mutable_context()
        before = self.supervisor_state(root)
        if before.finished:  # stepping past the end: nothing moves
            info = self._info(self.simulator)
            return self.observation_port.Eval(root), 0.0, True, False, info
        self._fix_action(root, int(action))
        self._wait_for = len(before.decisions) + 1
        self._advance()
        state = self.supervisor_state(root)
        sup = self._ep.supervisor
        asks = state.mode == EpisodeMode.PLAN and sup.GetOutputPort("awaiting_decision").Eval(
            sup.GetMyContextFromRoot(root)
        )
        success = state.mode == EpisodeMode.DONE
        budget = state.mode == EpisodeMode.FAILED and (
            state.n_actions >= self._scenario.supervisor.max_actions
        )
        reward = STEP_REWARD + (SUCCESS_REWARD if success else 0.0)
        stopped = state.finished or asks
        truncated = bool(self._error) or budget or not stopped
        terminated = state.finished and not truncated
        info = self._info(self.simulator)
        if self._error:
            info["error"] = self._error
        elif not stopped:
            info["error"] = f"the step ran past its simulated time limit ({self.time_step} s)"
        return self.observation_port.Eval(root), reward, terminated, truncated, info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = super().reset(seed=seed, options=options)
        if self._error:
            info["error"] = self._error
        return obs, info
