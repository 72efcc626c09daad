"""The grasp-metric evaluation's bookkeeping (evaluation/grasp_metric.py) on hand-made pair
matrices: splits, negatives, rank statistics, classification and the random baseline."""

import dataclasses

import numpy as np
import pytest

from pile_retrieval.evaluation import grasp_metric as ev
from pile_retrieval.systems import grasp_metric as gm
from pile_retrieval.systems.checks import ConfigError
from pile_retrieval.systems.rigid_registration import PreprocessParams, RigidRegistrationParams


def test_rank_stats_and_average_precision_known_answers():
    st = ev.rank_stats([0.1, 0.3, 0.2, 0.4], [True, False, True, False])
    assert st == {"p_correct": 100.0, "first": True, "ap": 1.0}
    st = ev.rank_stats([0.3, 0.1, 0.2, 0.4], [True, False, True, False])
    # ranked: F, T, T, F -> top-2 holds one positive; AP = (1/2 + 2/3) / 2
    assert (
        st["p_correct"] == 50.0 and not st["first"] and st["ap"] == pytest.approx((0.5 + 2 / 3) / 2)
    )


def test_splits_are_disjoint_and_negatives_come_evenly_from_the_other_tasks():
    n = {"a": 10, "b": 9, "c": 10}
    splits = ev.make_splits(n, list(n), 2, seed=0, n_demos=5, n_cands=4)
    for sp in splits:
        for t, (dem, cand) in sp.items():
            assert len(dem) == 5 and len(cand) == 4 and not set(dem) & set(cand)
            assert max(dem.max(), cand.max()) < n[t]
    neg = ev.negatives("a", list(n), splits[0], 4)
    assert [t for t, _ in neg] == ["b", "b", "c", "c"]


def _pool(rng):
    """Two tasks of 6 grasps each (global indices 0-5 and 6-11) whose pairs say: a grasp is close
    to the grasps of its own task and far from the other task's."""
    tasks = ["p", "q"]
    pool = ev.ObjectPool(
        "thing",
        tasks,
        {"p": list(range(6)), "q": list(range(6, 12))},
        [None] * 12,
        {"p": 0, "q": 6},
    )
    pool.splits = ev.make_splits({"p": 6, "q": 6}, tasks, 3, seed=1, n_demos=3, n_cands=3)
    pool.pairs = {}
    for i in range(12):
        for j in range(12):
            same = (i < 6) == (j < 6)
            d = rng.uniform(0.0, 0.1) if same else rng.uniform(0.5, 1.0)
            pool.pairs[i, j] = np.array([d, d, d, 0.01 * d])
    return pool


def test_evaluate_object_ranks_and_classifies_a_separable_object_perfectly():
    pool = _pool(np.random.default_rng(0))
    rows = ev.evaluate_object(pool, n_demos=3, n_cands=3, seed=0)
    metric = ev.find_rows(rows, scorer="metric")
    assert len(metric) == 2 * 2 * 3 * 2
    for r in metric:
        assert r["p_correct"]["m_suit"] == 100.0 and r["c_correct"]["m_suit"] == 100.0
        assert r["first_rank"]["m_suit"] == 1.0 and r["map"]["m_suit"] == pytest.approx(1.0)


@pytest.mark.slow
def test_random_baseline_classification_is_measured_and_near_chance():
    pool = _pool(np.random.default_rng(1))
    pool.splits = ev.make_splits({"p": 6, "q": 6}, pool.tasks, 400, seed=2, n_demos=3, n_cands=3)
    rnd = ev.find_rows(ev.evaluate_object(pool, n_demos=3, n_cands=3, seed=3), scorer="random")
    assert len(rnd) == 2
    for r in rnd:
        # two tasks: a random pick is right half the time (400 splits x 3 candidates)
        assert r["c_correct"]["m_suit"] == pytest.approx(50.0, abs=5.0)
        assert r["c_correct"]["m_suit"] != 50.0
        assert r["p_correct"]["m_suit"] == pytest.approx(50.0, abs=5.0)


def test_metric_overrides_and_config_checks():
    p = ev.metric_params_with(
        ["dreg_k=5", "registration.preprocess.voxel=0.004"], gm.MetricParams()
    )
    assert p.dreg_k == 5 and p.registration.preprocess.voxel == 0.004
    with pytest.raises(ConfigError, match="metric.nope"):
        ev.metric_params_with(["nope=1"], gm.MetricParams())
    with pytest.raises(ConfigError, match="has no '='"):
        ev.metric_params_with(["dreg_k"], gm.MetricParams())
    cfg = ev.EvalConfig()
    ev.check_eval_config(cfg)
    for change, field in (
        ({"n_demos": 1}, "n_demos"),
        ({"antipodal_scenes": 13}, "antipodal_scenes"),
        (
            {
                "metric": gm.MetricParams(
                    registration=RigidRegistrationParams(PreprocessParams(voxel=0.0))
                )
            },
            "metric.registration.preprocess.voxel",
        ),
    ):
        with pytest.raises(ConfigError) as e:
            ev.check_eval_config(dataclasses.replace(cfg, **change))
        assert e.value.field == field
