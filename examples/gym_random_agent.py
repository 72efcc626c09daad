"""A random agent on PileRetrieval-v0 (pile_retrieval.gym): each step a slot drawn uniformly
among those info["action_mask"] marks (the first slot, which gives up, when none is marked),
a new pile at the end of each episode; prints each episode's return and the steps per
second.

    .venv/bin/python examples/gym_random_agent.py --steps 200 [--seed 0] \
        [--scenarios models/scenarios/single_visible.yaml ...] [--max-actions 15]
"""

import argparse
import time

import gymnasium
import numpy as np

from pile_retrieval.gym import ENV_ID


def run(env, steps: int, seed: int = 0, verbose: bool = True) -> dict:
    """`steps` steps of the random agent on `env`; returns the episodes' returns, the steps
    taken, the wall time of the loop (resets included) and of the steps alone, s."""
    rng = np.random.default_rng(seed)
    t_loop = time.perf_counter()
    _, info = env.reset(seed=seed)
    returns, ret, t_steps = [], 0.0, 0.0
    for _ in range(steps):
        valid = np.flatnonzero(info["action_mask"])
        action = int(rng.choice(valid)) if len(valid) else 0
        t0 = time.perf_counter()
        _, reward, terminated, truncated, info = env.step(action)
        t_steps += time.perf_counter() - t0
        ret += reward
        if terminated or truncated:
            returns.append(ret)
            if verbose:
                print(
                    f"episode {len(returns)} ({info['scenario']} trial {info['trial']}): "
                    f"return {ret:+.0f}, {info['reason'] or info.get('error', '')}"
                )
            ret = 0.0
            _, info = env.reset()
    return {
        "returns": returns,
        "steps": steps,
        "wall_s": time.perf_counter() - t_loop,
        "step_s": t_steps,
    }


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scenarios", nargs="*", default=None, help="default: the Table II files")
    p.add_argument("--max-actions", type=int, default=None)
    args = p.parse_args(argv)
    env = gymnasium.make(ENV_ID, scenarios=args.scenarios, max_actions=args.max_actions)
    r = run(env, args.steps, args.seed)
    print(
        f"{r['steps']} steps, {len(r['returns'])} episodes finished: "
        f"{r['steps'] / r['wall_s']:.3f} steps/s ({r['wall_s']:.1f} s, resets included; "
        f"{r['steps'] / max(r['step_s'], 1e-9):.3f} steps/s stepping alone)"
    )
    env.close()


if __name__ == "__main__":
    main()
