"""evaluation/leaderboard.py on hand-written results: the rows' known numbers and order, and
results of two suite hashes (or splits) refused with one line naming the file."""

import json

import pytest

from pile_retrieval.evaluation import leaderboard

SUITE = {"suite": "v1", "suite_hash": "a" * 64, "split": "test", "code_version": "0.1.0+abc"}


def _r(scen, planner, actions, success=True, task=None, task_ok=None, decide=(200.0,)):
    return dict(
        SUITE,
        scenario=scen,
        planner=planner,
        trial=0,
        actions=actions,
        success=success,
        reason="ok" if success else "gave up",
        task=task,
        task_grasp_success=task_ok,
        decisions=[{"timing_ms": {"decide_ms": m}} for m in decide],
    )


def _results() -> list:
    out = []
    for scen in ("a", "b", "c", "d"):
        task = "pour" if scen == "d" else None
        out.append(_r(scen, "oracle", 1, decide=(5.0,)))
        # nbo and the baseline retrieve a, b, d (2 and 3 actions), fail on c
        out.append(_r(scen, "nbo", 2, scen != "c", task, task and True))
        out.append(_r(scen, "baseline", 3, scen != "c", task, task and False, decide=(100.0,)))
    out.append(_r("e", "random", 4))  # one pile only
    return out


def test_rows_give_the_known_numbers_in_rank_order():
    rows = leaderboard.rows(_results())
    assert [r["planner"] for r in rows] == ["random", "nbo", "baseline", "oracle"]
    nbo, base = rows[1], rows[2]
    assert (nbo["successes"], nbo["n"]) == (3, 4)
    # Wilson 95 % of 3/4: (0.75 + z^2/8 -+ z sqrt(3/64 + z^2/64)) / (1 + z^2/4)
    assert nbo["wilson"] == pytest.approx((0.3006, 0.9544), abs=1e-4)
    assert nbo["actions"] == (2.0, 2.0, 2.0) and nbo["regret"] == (1.0, 1.0, 1.0)
    assert nbo["vs_nbo"] is None
    assert base["vs_nbo"] == (1.0, 1.0, 1.0) and base["vs_nbo_n"] == 3
    assert base["regret"] == (2.0, 2.0, 2.0) and base["regret_n"] == 3
    assert (nbo["task_grasps"], nbo["task_n"]) == (1, 1)
    assert (base["task_grasps"], base["task_n"]) == (0, 1)
    assert nbo["decide_ms"] == (200.0, 200.0, 200.0) and nbo["decisions"] == 4
    assert base["decide_ms"][0] == 100.0 and rows[3]["decide_ms"][0] == 5.0
    assert rows[0]["vs_nbo_n"] == 0  # random shares no pile with nbo
    assert all(r["versions"] == ["0.1.0+abc"] for r in rows)


def test_markdown_names_the_suite_and_one_row_per_planner():
    md = leaderboard.markdown(_results(), SUITE)
    assert md.startswith("# Leaderboard: suite v1, split test\n")
    assert f"Suite hash `{'a' * 64}`; 5 piles" in md
    lines = [ln for ln in md.splitlines() if ln.startswith("| ") and "---" not in ln]
    assert len(lines) == 1 + 4
    nbo = next(ln for ln in lines if "| nbo |" in ln)
    assert nbo == (
        "| 2 | nbo | 4 | 3/4 (75.0 %) | 30.1-95.4 % | 2.00 [2.00, 2.00] | 1.00 [1.00, 1.00] "
        "(n=3) | - | 1/1 (20.7-100.0 %) | 200 [200, 200] (n=4) | 0 | 0.1.0+abc |"
    )
    base = next(ln for ln in lines if "| baseline |" in ln)
    assert "| 1.00 [1.00, 1.00] (n=3) | 0/1 (0.0-79.3 %) |" in base
    assert lines[-1].startswith("| - | oracle |")
    assert (
        "Incomplete (not comparable on every pile): random ran 1 of 5; nbo ran 4 of 5; "
        "baseline ran 4 of 5; oracle ran 4 of 5 piles." in md
    )


def _write(path, results):
    path.write_text("".join(json.dumps(r) + "\n" for r in results))
    return path


def test_results_of_another_suite_hash_are_refused_naming_both(tmp_path):
    a = _write(tmp_path / "a.jsonl", _results())
    other = [dict(r, suite_hash="b" * 64) for r in _results()]
    b = _write(tmp_path / "b.jsonl", other)
    results, about = leaderboard.load_checked([a])
    assert about == {"suite": "v1", "suite_hash": "a" * 64, "split": "test"}
    assert len(results) == len(_results())
    with pytest.raises(leaderboard.MixedResults) as e:
        leaderboard.load_checked([a, b])
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{b}: ")
    assert "b" * 64 in msg and "a" * 64 in msg and str(a) in msg


def test_results_of_another_split_or_without_a_hash_are_refused(tmp_path):
    a = _write(tmp_path / "a.jsonl", _results())
    dev = _write(tmp_path / "dev.jsonl", [dict(r, split="dev") for r in _results()])
    with pytest.raises(leaderboard.MixedResults, match="split dev cannot be ranked"):
        leaderboard.load_checked([a, dev])
    bare = [{k: v for k, v in r.items() if k != "suite_hash"} for r in _results()]
    with pytest.raises(leaderboard.MixedResults, match="carries no suite hash"):
        leaderboard.load_checked([_write(tmp_path / "sweep.jsonl", bare)])
