"""NBO through PileRetrieval-v0 (pile_retrieval.gym): at each step the agent plans with NBO
(systems/nbo.py) on what the robot perceives at that decision (the env's
planner_observation: the segmentation, the exclusions and the target estimate) and takes the
slot of the region NBO picks. The agent planner's slot holds the grasp NBO takes of that
region, so the episode goes as an NBO episode on the same pile and seed goes, as long as NBO
picks one of the listed grasps: a push, a yielding grasp or the least obstructed grasp
(systems/stuck.py) is none of them, and the rollout stops there.

    .venv/bin/python examples/gym_nbo.py --scenario models/scenarios/hierarchical_line.yaml \
        --trial 0 [--max-actions 15]
"""

import argparse

import gymnasium
import numpy as np

from pile_retrieval.diagrams.scenario import SCENARIO_DIR
from pile_retrieval.gym import ENV_ID
from pile_retrieval.systems.nbo import nbo_plan, needs_estimate


def nbo_action(env, info: dict):
    """(the slot of NBO's decision at the env's current decision, the decision); the slot is
    None when NBO's decision is none of the listed grasps (or gives up)."""
    obs = env.unwrapped.planner_observation()
    te = obs.target_estimate if needs_estimate(obs.scene, obs.target) else None
    d = nbo_plan(obs.scene, obs.target, te, obs.config)
    k = d.region_index
    mask, rows = info["action_mask"], info["grasps"]
    if not d.ok or k is None or not 0 <= k < len(mask) or not mask[k]:
        return None, d
    if not np.allclose(rows[k, :3], (d.grasp.x, d.grasp.y, d.grasp.theta), atol=1e-9):
        return None, d
    return int(k), d


def rollout(env, seed: int, verbose: bool = True) -> list:
    """One episode of NBO through `env` from reset(seed); returns [(slot, NBO's decision,
    reward), ...], the last slot None when NBO's decision was none of the listed grasps."""
    _, info = env.reset(seed=seed)
    steps = []
    while True:
        k, d = nbo_action(env, info)
        if k is None:
            steps.append((None, d, 0.0))
            if verbose:
                print(f"NBO's decision is none of the listed grasps: {d.reason}")
            return steps
        _, reward, terminated, truncated, info = env.step(k)
        steps.append((k, d, reward))
        if verbose:
            print(f"slot {k} ({d.bag_name}): {d.reason} -> reward {reward:+.0f}")
        if terminated or truncated:
            if verbose:
                print(f"episode over: {info['reason'] or info.get('error', '')}")
            return steps


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default=str(SCENARIO_DIR / "hierarchical_line.yaml"))
    p.add_argument("--trial", type=int, default=0)
    p.add_argument("--max-actions", type=int, default=None)
    args = p.parse_args(argv)
    env = gymnasium.make(
        ENV_ID, scenarios=[(args.scenario, args.trial)], max_actions=args.max_actions
    )
    steps = rollout(env, seed=0)
    print(f"return {sum(r for _, _, r in steps):+.0f} over {len(steps)} steps")
    env.close()


if __name__ == "__main__":
    main()
