"""PileRetrieval-v0 (pile_retrieval.gym): Gymnasium's env checker passes on it; the action mask
marks the slots of the regions in view that have a grasp; one step is one pick-and-place with
its reward, termination and truncation; NBO through the env takes the decisions NBO takes in
an episode on the same pile and seed (examples/gym_nbo.py)."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import pile_retrieval.gym  # noqa: E402
from pile_retrieval.diagrams.scenario import SCENARIO_DIR  # noqa: E402
from pile_retrieval.gym.env import suite_pool  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
# The target (red) lies free on the table; three other bags away from it.
SINGLE = (str(SCENARIO_DIR / "single_visible.yaml"), 0)


def make(max_actions: int = 2, pile=SINGLE):
    return gymnasium.make(pile_retrieval.gym.ENV_ID, scenarios=[pile], max_actions=max_actions)


def slot_of(env, colour: str) -> int:
    """The slot (region index) of the region of the bag coloured `colour`."""
    regions = env.unwrapped.planner_observation().segmentation.regions
    return next(r.id for r in regions if r.color_name == colour)


def example(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", ROOT / "examples" / name)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_estimate_mask_is_the_outline_seen_by_the_camera():
    from pile_retrieval.gym.observation import estimate_mask
    from pile_retrieval.systems.camera import intrinsics, look_at, project

    X_WC = look_at([0.6, 0.0, 1.0], [0.6, 0.0, 0.0])
    K = intrinsics(64, 48, 45.0)
    square = np.array([[0.55, -0.05, 0.0], [0.65, -0.05, 0.0], [0.65, 0.05, 0.0], [0.55, 0.05, 0]])
    mask = estimate_mask(np.zeros((0, 3)), square, X_WC, K, (48, 64))
    # 0.1 m at 1 m: fx * 0.1 pixels a side, around the image centre.
    side = K[0] * 0.1
    assert mask.dtype == np.uint8 and abs(mask.sum() - side**2) < 4 * side
    u, v = project(np.array([[0.6, 0.0, 0.0]]), X_WC, *K)[0]
    assert mask[int(round(v)), int(round(u))] == 1 and mask[0, 0] == 0
    # Without an outline, the hull of the points; without either, nothing.
    dense = np.array([[x, y, 0.0] for x in np.linspace(0.55, 0.65, 5) for y in (-0.05, 0.05)])
    assert (
        abs(int(estimate_mask(dense, np.zeros((0, 3)), X_WC, K, (48, 64)).sum()) - mask.sum())
        < 4 * side
    )
    assert estimate_mask(np.zeros((0, 3)), np.zeros((0, 3)), X_WC, K, (48, 64)).sum() == 0


def test_an_observation_is_new_arrays_in_its_space():
    from pile_retrieval.gym.observation import observation, observation_space

    rgba = np.full((4, 6, 4), 200, np.uint8)
    depth = np.full((4, 6, 1), 0.9, np.float32)
    depth[0, 0, 0], depth[1, 1, 0] = np.inf, np.nan
    obs = observation(rgba, depth, None, np.zeros((4, 6), np.uint8), far=3.0)
    assert observation_space(4, 6, 3.0).contains(obs)
    assert obs["depth"][0, 0, 0] == 3.0 and obs["depth"][1, 1, 0] == 0.0
    assert np.all(obs["labels"] == -1) and not np.shares_memory(obs["rgb"], rgba)


def test_it_is_registered():
    env = gymnasium.spec(pile_retrieval.gym.ENV_ID)
    assert env.entry_point == pile_retrieval.gym.ENTRY_POINT


def test_a_suite_split_is_the_pool_of_piles(tmp_path):
    (tmp_path / "tiny.yaml").write_text(
        "name: tiny\n"
        "dev:\n  scenarios:\n    - {files: [single_visible.yaml], trials: 0-1}\n"
        "test:\n  scenarios:\n    - {files: [fan.yaml], trials: 100}\n"
    )
    for name in ("single_visible.yaml", "fan.yaml"):
        (tmp_path / name).write_text((SCENARIO_DIR / name).read_text())
    dev = [(Path(f).name, k) for f, k in suite_pool(str(tmp_path / "tiny.yaml"), "dev")]
    assert dev == [("single_visible.yaml", 0), ("single_visible.yaml", 1)]
    test = [(Path(f).name, k) for f, k in suite_pool(str(tmp_path / "tiny.yaml"), "test")]
    assert test == [("fan.yaml", 100)]


@pytest.mark.slow
def test_check_env_passes():
    env = make(max_actions=1)
    check_env(env.unwrapped)
    env.close()


@pytest.mark.slow
def test_the_mask_marks_the_regions_in_view_with_a_grasp():
    env = make()
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    mask, rows = info["action_mask"], info["grasps"]
    assert mask.dtype == np.int8 and set(np.unique(mask)) <= {0, 1}
    seen = set(np.unique(obs["labels"])) - {-1}
    # Four bags, apart on the table: each is a region in view with a grasp.
    assert set(np.flatnonzero(mask)) == seen and len(seen) == 4
    assert np.all(rows[mask == 0] == 0) and np.all(rows[mask == 1, 3] > 0)  # openings
    # The target estimate's mask lies on the target's region.
    target = slot_of(env, "red")
    on = obs["target_mask"] == 1
    assert on.sum() > 0 and (obs["labels"][on] == target).mean() > 0.8
    env.close()


@pytest.mark.slow
def test_picking_the_target_ends_with_success():
    env = make()
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(slot_of(env, "red"))
    assert (reward, terminated, truncated) == (9.0, True, False)
    assert info["actions"] == 1 and info["reason"] == "the target rests at its place"
    env.close()


@pytest.mark.slow
def test_the_budget_truncates_and_an_empty_slot_gives_up():
    env = make(max_actions=1)
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(slot_of(env, "blue"))
    assert (reward, terminated, truncated) == (-1.0, False, True)
    assert info["actions"] == 1 and "max_actions" in info["reason"]
    _, info = env.reset(seed=0)
    empty = int(np.flatnonzero(info["action_mask"] == 0)[0])
    obs, reward, terminated, truncated, info = env.step(empty)
    assert (reward, terminated, truncated) == (-1.0, True, False)
    assert info["actions"] == 0 and "names no grasp" in info["reason"]
    env.close()


@pytest.mark.slow
def test_nbo_through_the_env_decides_as_nbo_in_an_episode():
    from pile_retrieval.diagrams.episode import build_episode
    from pile_retrieval.diagrams.episode_simulation import simulate_episode
    from pile_retrieval.diagrams.scenario import perturbed
    from pile_retrieval.diagrams.scenario_loader import load_scenario

    pile = (str(SCENARIO_DIR / "hierarchical_line.yaml"), 0)
    scenario = perturbed(load_scenario(pile[0], ["planner.name=nbo"]), pile[1])
    ep = build_episode(scenario, None, figures=False)
    state, _, reason, *_ = simulate_episode(ep, 60.0, progress=False)
    episode = state.decisions

    env = gymnasium.make(pile_retrieval.gym.ENV_ID, scenarios=[pile])
    steps = example("gym_nbo.py").rollout(env, seed=0, verbose=False)
    executed = env.unwrapped.supervisor_state().decisions
    env.close()
    # NBO chose, through the env, the regions it chose in the episode, every one a slot...
    assert all(k is not None for k, _, _ in steps)
    assert [d.bag_name for _, d, _ in steps] == [e.decision.bag_name for e in episode], reason
    # ... and the env's pick-and-places were the episode's, grasp for grasp, at the same times.
    assert len(executed) == len(episode)
    for mine, theirs in zip(executed, episode):
        a, b = mine.decision, theirs.decision
        assert mine.t == theirs.t and a.region_index == b.region_index
        np.testing.assert_array_equal(a.grasp.X_WG.GetAsMatrix4(), b.grasp.X_WG.GetAsMatrix4())
        np.testing.assert_array_equal(a.p_WO, b.p_WO)
    assert reason == "the target rests at its place" and steps[-1][2] == 9.0
