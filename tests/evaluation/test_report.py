"""evaluation/report.py on hand-made results: the intervals against known values, the pairing
of piles, the reasons and the report's sections."""

import json
import math

import numpy as np
import pytest

from pile_retrieval.evaluation import report


def _r(scen, planner, actions, success=True, trial=0, reason="ok", decide=(100.0,)):
    return dict(
        scenario=scen,
        planner=planner,
        trial=trial,
        actions=actions,
        success=success,
        reason=reason,
        decisions=[{"timing_ms": {"decide_ms": m}} for m in decide],
    )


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
    res = [
        _r("p1", "nbo", 2),
        _r("p1", "baseline", 3),
        _r("p1", "oracle", 2),
        _r("p2", "nbo", 4),
        _r("p2", "baseline", 4),
        _r("p2", "oracle", 3),
        _r("p3", "nbo", None, False, reason="max_actions (15) reached"),
        _r("p3", "baseline", None, False, reason="max_actions (15) reached"),
        _r("p3", "oracle", 5),
    ]
    rows = {r["planner"]: r for r in report.planner_rows(res)}
    assert rows["nbo"]["successes"] == 2 and rows["nbo"]["n"] == 3
    assert rows["nbo"]["regret"][0] == pytest.approx(0.5) and rows["nbo"]["regret_n"] == 2
    assert rows["baseline"]["actions"][0] == pytest.approx(3.5)
    pr = report.paired(res)
    assert pr["actions_n"] == 2 and pr["fewer"] == 1 and pr["same"] == 1
    assert pr["actions"][0] == pytest.approx(-0.5) and pr["success"][0] == 0.0
    assert report.failure_reasons(res) == {
        "nbo": {"max_actions (..) reached": 1},
        "baseline": {"max_actions (..) reached": 1},
    }
    assert report.step_times(res)["nbo"][2] == 3
    md = report.markdown(res, "t")
    assert "| nbo | 3 | 2/3 (66.7 %)" in md and "Paired nbo - baseline" in md


def test_bins_read_the_piles_file(tmp_path, monkeypatch):
    (tmp_path / "piles.json").write_text(
        json.dumps(
            [
                {"file": "pile_000.yaml", "seed": 7, "index": 0, "bags": 6, "target_hidden": 0.1},
                {"file": "pile_001.yaml", "seed": 7, "index": 1, "bags": 11, "target_hidden": 0.9},
            ]
        )
    )
    res = [
        dict(_r("pile_7_000", "nbo", 1), scenario_path=str(tmp_path / "pile_000.yaml")),
        dict(_r("pile_7_001", "nbo", None, False), scenario_path=str(tmp_path / "pile_001.yaml")),
    ]
    info = report.pile_info(res)
    b = report.binned(res, info, "target_hidden", (0.0, 0.5, 1.01))["nbo"]
    assert [(n, rate) for _, _, n, rate, _ in b] == [(1, 1.0), (1, 0.0)]
    saved = _keep_saved_axes(monkeypatch)
    report.plots(res, tmp_path / "r.png")
    # The success-by-cover panel: nbo's two bins at their middles.
    (lines,) = [ax["lines"] for ax in saved[0] if ax["title"] == "success by target cover"]
    assert lines == [("nbo", [0.1, 0.875], [1.0, 0.0])]


def test_packed_piles_are_found_by_their_kind_and_reported_by_layout(tmp_path):
    rows = [
        {"file": "pile_000.yaml", "seed": 9, "index": 0, "bags": 6, "kind": "rows"},
        {"file": "pile_001.yaml", "seed": 9, "index": 1, "bags": 8, "kind": "corner"},
        {"file": "pile_002.yaml", "seed": 9, "index": 2, "bags": 8, "kind": "rows"},
    ]
    (tmp_path / "piles.json").write_text(json.dumps(rows))
    res = [
        dict(
            _r(f"pile_{row['kind']}_9_00{k}", "nbo", a, ok),
            scenario_path=str(tmp_path / row["file"]),
        )
        for k, (row, a, ok) in enumerate(zip(rows, (2, None, 4), (True, False, True)))
    ]
    info = report.pile_info(res)
    assert report.by_kind(res, info) == {
        "nbo": {"corner": (1, 0, pytest.approx(np.nan, nan_ok=True)), "rows": (2, 2, 3.0)}
    }
    lines = report.layout_markdown(res, info)
    assert "| nbo | rows | 2 | 2/2 | 3.0 |" in lines and "| nbo | corner | 1 | 0/1 | - |" in lines


def _keep_saved_axes(monkeypatch) -> list:
    """The list every figure saved from now on adds its axes to: title, x label, the heights of
    its bars and the (label, x, y) of its lines."""
    from matplotlib.figure import Figure

    saved, savefig = [], Figure.savefig

    def keep(fig, *args, **kwargs):
        saved.append(
            [
                {
                    "title": a.get_title(),
                    "xlabel": a.get_xlabel(),
                    "bars": [float(p.get_height()) for p in a.patches],
                    "lines": [
                        (
                            ln.get_label(),
                            [float(v) for v in ln.get_xdata()],
                            [float(v) for v in ln.get_ydata()],
                        )
                        for ln in a.get_lines()
                        if not ln.get_label().startswith("_")
                    ],
                }
                for a in fig.axes
            ]
        )
        return savefig(fig, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    return saved


# A hand-written sweep of four piles: nbo retrieves three, the baseline two, the oracle all.
SWEEP = [
    _r("p1", "nbo", 2),
    _r("p2", "nbo", 3),
    _r("p3", "nbo", 4),
    _r("p4", "nbo", None, False, reason="max_actions (15) reached"),
    _r("p1", "baseline", 3),
    _r("p2", "baseline", 3, decide=(300.0,)),
    _r("p3", "baseline", None, False, reason="max_actions (15) reached"),
    _r("p4", "baseline", None, False, reason="planner: no graspable region"),
    _r("p1", "oracle", 1),
    _r("p2", "oracle", 2),
    _r("p3", "oracle", 3),
    _r("p4", "oracle", 4),
]


def _wilson_by_hand(k, n, z=1.959964):
    p = k / n
    mid = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return mid - half, mid + half


def test_the_report_of_a_hand_written_sweep_says_its_known_figures(tmp_path, capsys):
    from pile_retrieval.cli import report as verb

    (tmp_path / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in SWEEP))
    assert verb.main([str(tmp_path), "--title", "four piles"]) == 0
    md = (tmp_path / "report.md").read_text()
    assert md.startswith("# four piles\n") and "12 episodes, 4 piles." in md
    for planner, k, acts, regret in (
        ("nbo", 3, "3.00", "1.00 [1.00, 1.00] (n=3)"),
        ("baseline", 2, "3.00 [3.00, 3.00]", "1.50"),
        ("oracle", 4, "2.50", "0.00 [0.00, 0.00] (n=4)"),
    ):
        lo, hi = _wilson_by_hand(k, 4)
        row = next(ln for ln in md.splitlines() if ln.startswith(f"| {planner} |"))
        assert row.startswith(
            f"| {planner} | 4 | {k}/4 ({25 * k:.1f} %) | {100 * lo:.1f}-{100 * hi:.1f} % | {acts}"
        ), row
        assert f"| {regret}" in row and row.endswith("| 0 |")
    assert "| nbo | 4 | 3/4 (75.0 %) | 30.1-95.4 % |" in md  # the figures, written out
    assert "| baseline | 4 | 2/4 (50.0 %) | 15.0-85.0 % |" in md
    # Both retrieved p1 (2 - 3 actions) and p2 (3 - 3); nbo alone p3: success +1 of 4 piles.
    assert (
        "- actions, on the 2 piles both retrieved: mean -0.50 [-1.00, 0.00]; NBO fewer on "
        "1, the same on 1, more on 0"
    ) in md
    assert "- success, on 4 piles: mean difference 0.250 [0.000, 0.750]" in md
    assert "- baseline: 1 x max_actions (..) reached; 1 x planner: no graspable region" in md
    assert "- nbo: 1 x max_actions (..) reached" in md
    assert (
        "| baseline | 100 | 240 | 4 |" in md
    )  # p90 of 100, 100, 100, 300 and "| nbo | 100 | 100 | 4 |" in md
    assert "## By " not in md  # no piles.json beside the scenarios
    assert capsys.readouterr().out.startswith("# four piles")


def test_the_report_figure_is_four_titled_panels_of_1700_by_380_pixels(tmp_path, monkeypatch):
    import struct

    saved = _keep_saved_axes(monkeypatch)
    report.plots(SWEEP, tmp_path / "r.png")
    assert [[(ax["title"], ax["xlabel"]) for ax in fig] for fig in saved] == [
        [
            ("success, Wilson 95 %", ""),
            ("actions / regret vs oracle, bootstrap 95 %", ""),
            ("paired difference", "nbo - baseline actions, per pile"),
            ("success by target cover", "fraction of the target hidden"),
        ]
    ]
    success = saved[0][0]
    assert success["bars"] == pytest.approx([50.0, 75.0, 100.0])  # baseline, nbo, oracle
    # The paired histogram: one pile 1 action fewer, one the same.
    assert saved[0][2]["bars"] == [1.0, 1.0]
    head = (tmp_path / "r.png").read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    assert struct.unpack(">II", head[16:24]) == (1700, 380)  # figsize (17, 3.8) at 100 dpi


def _push(outcome, predicted, measured, direction=(1.0, 0.0)):
    return {
        "kind": "push",
        "outcome": outcome,
        "push": {
            "direction": list(direction),
            "distance": 0.03,
            "predicted_displacement": list(predicted),
            "measured_displacement": None if measured is None else list(measured),
        },
    }


def _pushing(scen, planner, actions, pushes, yielding, records, success=True, reason="ok"):
    return dict(
        _r(scen, planner, actions, success, reason=reason),
        pushes=pushes,
        yielding_grasps=yielding,
        records=records + [{"kind": "pick", "outcome": "done", "yielding": 0.0}],
    )


# A hand-written sweep of two piles that pushes: nbo pushes twice on p1 (one done, one blocked)
# and is stuck on p2 after an unreachable push; the baseline pushes once; the oracle never.
PUSH_SWEEP = [
    _pushing(
        "p1",
        "nbo",
        3,
        2,
        1,
        [_push("done", (0.03, 0.0), (0.02, 0.0)), _push("blocked", (0.0, 0.0), (0.001, 0.0))],
    ),
    _pushing(
        "p2",
        "nbo",
        None,
        0,
        0,
        [_push("unreachable", (0.03, 0.0), None)],
        success=False,
        reason="planner: 2 regions; no region has a valid grasp",
    ),
    # The direction is not unit length: the report normalises it.
    _pushing("p1", "baseline", 4, 1, 0, [_push("done", (0.0, 0.04), (0.0, 0.05), (0.0, 2.0))]),
    _pushing("p2", "baseline", None, 0, 0, [], False, "max_actions (15) reached"),
    _pushing("p1", "oracle", 2, 0, 0, []),
    _pushing("p2", "oracle", None, 0, 0, [], False, "max_actions (15) reached"),
]


def test_pushes_yielding_grasps_and_outcomes_per_planner():
    rows = {r["planner"]: r for r in report.push_rows(PUSH_SWEEP)}
    # nbo: pushes 2 and 0 -> mean 1, the bootstrap of two values spans both; yielding 1 and 0.
    assert rows["nbo"]["pushes"] == (1.0, 0.0, 2.0) and rows["nbo"]["pushes_total"] == 2
    assert rows["nbo"]["yielding"] == (0.5, 0.0, 1.0)
    assert rows["nbo"]["outcomes"] == {"done": 1, "blocked": 1, "unreachable": 1}
    assert rows["baseline"]["outcomes"] == {"done": 1, "blocked": 0, "unreachable": 0}
    assert rows["oracle"]["pushes"] == (0.0, 0.0, 0.0)
    assert report.planner_label("oracle", PUSH_SWEEP) == report.ORACLE_BOUND
    assert report.planner_label("oracle", SWEEP) == "oracle"  # old results: no label
    pushing_oracle = PUSH_SWEEP + [_pushing("p3", "oracle", 1, 1, 0, [])]
    assert report.planner_label("oracle", pushing_oracle) == "oracle"
    # An old result (no keys) among new ones counts 0 pushes.
    old = [_r("p3", "nbo", 1)]
    assert report.push_rows(PUSH_SWEEP + old)[1]["pushes"][0] == pytest.approx(2 / 3)
    assert report.stuck_episodes(PUSH_SWEEP) == {
        "nbo": (1, 1, 2),
        "baseline": (0, 1, 2),
        "oracle": (0, 1, 2),
    }


def test_predicted_against_measured_displacement():
    disp = report.push_displacements(PUSH_SWEEP)
    assert sorted(disp) == ["baseline", "nbo"] and disp["nbo"].shape == (2, 3, 2)
    # nbo: errors 1 cm and 0.1 cm; p90 interpolates 0.1 + 0.9 * 0.9; the ratio only of the push
    # predicted to move (2 / 3 cm), the blocked one is left out.
    s = report.displacement_stats(disp["nbo"])
    assert s["n"] == 2 and s["mean_cm"] == pytest.approx(0.55)
    assert s["p90_cm"] == pytest.approx(0.91) and s["ratio_n"] == 1
    assert s["ratio"] == pytest.approx(2 / 3)
    s = report.displacement_stats(disp["baseline"])
    assert (s["mean_cm"], s["ratio"]) == pytest.approx((1.0, 1.25))
    assert report.displacement_stats(np.zeros((0, 3, 2)))["n"] == 0


def test_the_report_of_a_pushing_sweep(tmp_path, monkeypatch):
    from pile_retrieval.cli import report as verb

    (tmp_path / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in PUSH_SWEEP))
    saved = _keep_saved_axes(monkeypatch)
    assert verb.main([str(tmp_path)]) == 0
    md = (tmp_path / "report.md").read_text()
    bound = "| oracle (grasp-only bound: it does not push) |"
    assert f"{bound} 2 | 1/2 (50.0 %)" in md  # the main table's row
    assert "| nbo | 2 | 1/2 (50.0 %)" in md and "| 1.00 [1.00, 1.00] (n=1) |" in md
    assert "computed only on the piles where the oracle succeeded" in md
    assert (
        "| nbo | 2 | 1.00 [0.00, 2.00] (total 2) | 1 / 1 / 1 | 0.50 [0.00, 1.00] (total 1) |" in md
    )
    assert "| baseline | 2 | 0.50 [0.00, 1.00] (total 1) | 1 / 0 / 0 | 0.00 [0.00, 0.00]" in md
    assert f"{bound} 2 | 0.00 [0.00, 0.00] (total 0) | 0 / 0 / 0 |" in md
    assert "| nbo | 2 | 0.55 | 0.91 | 0.67 (n=1) |" in md
    assert "| baseline | 1 | 1.00 | 1.00 | 1.25 (n=1) |" in md
    assert "- nbo: 1 of 2 episodes (1 failed)" in md and "- oracle: 0 of 2 episodes" in md
    assert (tmp_path / "report_pushes.png").stat().st_size > 0
    # The scatter: along the direction in cm, one series per planner, and y = x.
    (scatter,) = [fig for fig in saved if fig[0]["title"] == "push displacement"]
    lines = {name: x + y for name, x, y in scatter[0]["lines"]}
    assert lines["baseline (1)"] == pytest.approx([4.0, 5.0])
    assert lines["nbo (2)"] == pytest.approx([3.0, 0.0, 2.0, 0.1])
    assert lines["y = x"][:2] == lines["y = x"][2:]


def test_old_results_get_no_push_sections_and_no_push_figure(tmp_path):
    md = report.markdown(SWEEP, "old")
    assert "## Pushes" not in md and "## Push displacement" not in md
    assert "| oracle | 4 | 4/4" in md
    # Its stuck count: p4's baseline reason is another one.
    assert "- baseline: 0 of 4 episodes (2 failed)" in md
    assert not report.push_plot(SWEEP, tmp_path / "p.png") and not (tmp_path / "p.png").exists()
