"""evaluation/compare.py and `pile-retrieval compare` on hand-made results: the pairing, the
agreement counts, the within-sweep NBO - baseline difference and the episodes that differ."""

import json

import pytest

from pile_retrieval.cli import compare as cli
from pile_retrieval.evaluation import compare


def _r(scen, planner, actions, success=True, wall=10.0):
    return dict(
        scenario=scen,
        planner=planner,
        trial=0,
        actions=actions,
        success=success,
        reason="ok" if success else "target not seen",
        wall_time_s=wall,
    )


def _sweeps():
    piles = [f"p{i}" for i in range(6)]
    a = [_r(p, "nbo", 2) for p in piles] + [_r(p, "baseline", 3) for p in piles]
    # B: slower, NBO one more action on p0, the baseline fails p5; p9 only in B.
    b = [_r(p, "nbo", 3 if p == "p0" else 2, wall=30.0) for p in piles]
    b += [_r(p, "baseline", 3, success=p != "p5", wall=30.0) for p in piles]
    return a, b + [_r("p9", "nbo", 1)]


def test_rows_pair_the_episodes_and_count_agreement():
    a, b = _sweeps()
    pairs = compare.paired_episodes(a, b)
    assert len(pairs) == 12  # p9 is in B only
    rows = {r["planner"]: r for r in compare.planner_rows(pairs)}
    nbo, base = rows["nbo"], rows["baseline"]
    assert nbo["success"] == (6, 6) and nbo["success_agree"] == 6
    assert nbo["actions_same"] == 5 and nbo["actions_b_minus_a"][0] == pytest.approx(1 / 6)
    assert base["success"] == (6, 5) and base["success_agree"] == 5 and base["both"] == 5
    assert nbo["wall_s"] == (10.0, 30.0)
    d = compare.planner_difference(pairs)
    assert d["A"]["actions"][0] == -1.0 and d["B"]["actions"][0] == pytest.approx(-0.8)
    assert [k for k, _, _ in compare.differing(pairs)] == [("p0", "nbo", 0), ("p5", "baseline", 0)]


def test_markdown_and_the_command(tmp_path, capsys):
    a, b = _sweeps()
    for name, rs in (("a", a), ("b", b)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rs))
    out = tmp_path / "cmp.md"
    argv = [str(tmp_path / "a"), str(tmp_path / "b"), "--labels", "lumped,fem", "--out", str(out)]
    assert cli.main(argv) == 0
    text = out.read_text()
    assert "| baseline | 6 | 6/6 (61-100 %) | 5/6 (44-97 %) | 5/6 |" in text
    assert "- lumped: -1.00 [-1.00, -1.00] (n=6)" in text and "the two agree" in text
    assert "| p5 | baseline | 0 | 3 actions | failed: target not seen |" in text
    assert "## Episodes that differ (2)" in text
    capsys.readouterr()
    # Refused in one line: a sweep without results, bad labels, sweeps of other piles.
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "results.jsonl").write_text(json.dumps(_r("q", "nbo", 1)) + "\n")
    for argv, message in (
        ([str(tmp_path / "a"), str(tmp_path / "none")], "no results to compare"),
        ([str(tmp_path / "a"), str(tmp_path / "b"), "--labels", "x"], "--labels: give two"),
        ([str(tmp_path / "a"), str(tmp_path / "c")], "share no episode"),
    ):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1
