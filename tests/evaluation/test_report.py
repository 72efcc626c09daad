"""evaluation/report.py on hand-made results: the intervals against known values, the pairing
of piles, the reasons and the report's sections."""

import json
import math

import pytest

from pile_retrieval.evaluation import report


def _r(scen, planner, actions, success=True, trial=0, reason="ok", decide=(100.0,)):
    return dict(scenario=scen, planner=planner, trial=trial, actions=actions, success=success,
                reason=reason, decisions=[{"timing_ms": {"decide_ms": m}} for m in decide])


def test_wilson_interval_known_values():
    lo, hi = report.wilson(95, 100)
    assert (lo, hi) == pytest.approx((0.8883, 0.9785), abs=1e-3)  # the textbook 95/100
    assert report.wilson(0, 10)[0] == 0.0 and report.wilson(10, 10)[1] == 1.0
    lo, hi = report.wilson(5, 10)
    assert lo < 0.5 < hi and hi - 0.5 == pytest.approx(0.5 - lo)


def test_bootstrap_is_seeded_and_brackets_the_mean():
    v = [1, 2, 2, 3, 5, 8]
    a, b = report.bootstrap_ci(v), report.bootstrap_ci(v)
    assert a == b and a[1] < a[0] < a[2] and a[0] == pytest.approx(3.5)
    assert report.bootstrap_ci([4.0]) == (4.0, 4.0, 4.0)


def test_ratio_interval_pools_the_counts_and_resamples_frames():
    # One frame all right, one all wrong: the pooled rate is 0.5 and the interval spans it.
    r, lo, hi = report.ratio_ci([10, 0], [10, 10])
    assert r == 0.5 and 0.0 <= lo < 0.5 < hi <= 1.0
    assert report.ratio_ci([10, 0], [10, 10]) == (r, lo, hi)  # seeded
    # Pooled, not averaged per frame: 9 of 10 and 0 of 1 is 9 of 11.
    assert report.ratio_ci([9, 0], [10, 1])[0] == pytest.approx(9 / 11)
    assert report.ratio_ci([3, 3], [4, 4]) == (0.75, 0.75, 0.75)
    assert all(math.isnan(v) for v in report.ratio_ci([0, 0], [0, 0]))


def test_rows_pairing_reasons_and_times():
    res = [_r("p1", "nbo", 2), _r("p1", "baseline", 3), _r("p1", "oracle", 2),
           _r("p2", "nbo", 4), _r("p2", "baseline", 4), _r("p2", "oracle", 3),
           _r("p3", "nbo", None, False, reason="max_actions (15) reached"),
           _r("p3", "baseline", None, False, reason="max_actions (15) reached"),
           _r("p3", "oracle", 5)]
    rows = {r["planner"]: r for r in report.planner_rows(res)}
    assert rows["nbo"]["successes"] == 2 and rows["nbo"]["n"] == 3
    assert rows["nbo"]["regret"][0] == pytest.approx(0.5) and rows["nbo"]["regret_n"] == 2
    assert rows["baseline"]["actions"][0] == pytest.approx(3.5)
    pr = report.paired(res)
    assert pr["actions_n"] == 2 and pr["fewer"] == 1 and pr["same"] == 1
    assert pr["actions"][0] == pytest.approx(-0.5) and pr["success"][0] == 0.0
    assert report.failure_reasons(res) == {"nbo": {"max_actions (..) reached": 1},
                                           "baseline": {"max_actions (..) reached": 1}}
    assert report.step_times(res)["nbo"][2] == 3
    md = report.markdown(res, "t")
    assert "| nbo | 3 | 2/3 (66.7 %)" in md and "Paired nbo - baseline" in md


def test_bins_read_the_piles_file(tmp_path):
    (tmp_path / "piles.json").write_text(json.dumps([
        {"file": "pile_000.yaml", "seed": 7, "index": 0, "bags": 6, "target_hidden": 0.1},
        {"file": "pile_001.yaml", "seed": 7, "index": 1, "bags": 11, "target_hidden": 0.9}]))
    res = [dict(_r("pile_7_000", "nbo", 1), scenario_path=str(tmp_path / "pile_000.yaml")),
           dict(_r("pile_7_001", "nbo", None, False), scenario_path=str(tmp_path / "pile_001.yaml"))]
    info = report.pile_info(res)
    b = report.binned(res, info, "target_hidden", (0.0, 0.5, 1.01))["nbo"]
    assert [(n, rate) for _, _, n, rate, _ in b] == [(1, 1.0), (1, 0.0)]
    report.plots(res, tmp_path / "r.png")
    assert (tmp_path / "r.png").stat().st_size > 0
