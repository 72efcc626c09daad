"""evaluation/results_file.py: a damaged results.jsonl or piles.json is read line by line, what
cannot be used counted and named in one warning, the rest kept, and the resume, report,
leaderboard and compare go on; appends cannot glue to a cut-off last line."""

import json

from pile_retrieval.evaluation import results_file as rf


def _r(scen, planner, trial, actions=1, success=True, **kw):
    return dict(scenario=scen, planner=planner, trial=trial, actions=actions, success=success, **kw)


def _damaged(path, good: list) -> None:
    """good[0], then the four kinds of damage between and after the other good lines."""
    lines = [json.dumps(good[0]).encode()]
    lines.append(b"42")  # line 2: JSON, not an object
    lines.append(json.dumps({"scenario": "s", "trial": 0}).encode())  # line 3: no planner
    lines.append(b'{"scenario": "s\xff", "planner": "nbo", "trial": 1}')  # line 4: not UTF-8
    lines += [json.dumps(g).encode() for g in good[1:]]
    path.write_bytes(b"\n".join(lines) + b'\n{"scenario": "s", "pla')  # last: cut off


def _warnings(err: str) -> list:
    return [ln for ln in err.splitlines() if ln.startswith("warning:")]


def test_damaged_lines_are_counted_and_named_in_one_warning(tmp_path, capsys):
    p = tmp_path / "results.jsonl"
    good = [_r("s", "nbo", 0), _r("s", "baseline", 0)]
    _damaged(p, good)
    assert rf.load_results(p) == good
    (line,) = _warnings(capsys.readouterr().err)
    assert f"{p}: 4 damaged lines skipped, the other results kept: " in line
    assert "line 2 (int, not an object), line 3 (no 'planner'), line 4 (byte 0xff" in line
    assert "line 6 (cut off)" in line
    rf.load_results(p)  # said once per process
    assert _warnings(capsys.readouterr().err) == []


def test_an_append_drops_a_cut_off_last_line_and_completes_a_whole_one(tmp_path):
    p = tmp_path / "results.jsonl"
    p.write_text(json.dumps(_r("s", "nbo", 0)) + "\n" + '{"scenario": "s", "pla')
    rf.append_line(p, _r("s", "nbo", 1))
    assert [json.loads(x)["trial"] for x in p.read_text().splitlines()] == [0, 1]
    p.write_text(json.dumps(_r("s", "nbo", 0)))  # whole, its newline missing
    rf.append_line(p, _r("s", "nbo", 1))
    assert [json.loads(x)["trial"] for x in p.read_text().splitlines()] == [0, 1]


def test_piles_json_rows_are_read_one_by_one(tmp_path, capsys):
    rows = [{"file": f"pile_00{k}.yaml", "seed": 7, "index": k, "bags": 6} for k in range(3)]
    p = tmp_path / "piles.json"
    p.write_text(rf.piles_json_text(rows))
    assert json.loads(p.read_text()) == rows  # still one JSON document
    assert rf.read_piles_json(p) == rows
    text = p.read_text().splitlines()
    text[2] = text[2][:30]  # row 2 cut short: the file is no JSON document any more
    p.write_text("\n".join(text) + "\n")
    assert rf.read_piles_json(p) == [rows[0], rows[2]]
    (line,) = _warnings(capsys.readouterr().err)
    assert f"{p}: 1 damaged line skipped, the other rows kept: line 3 (not JSON)" in line
    # an indented file of before, damaged: rows spanning lines are still read
    p.write_text(json.dumps(rows, indent=1).replace('"seed": 7', '"seed": 7,,', 1))
    assert rf.read_piles_json(p) == rows[1:]
    p.write_text(json.dumps([42, *rows]))  # a whole document with a row that is not one
    assert rf.read_piles_json(p) == rows
    assert "row 1 (not an object)" in capsys.readouterr().err


def test_report_compare_leaderboard_and_resume_go_on_past_damage(tmp_path, capsys, monkeypatch):
    from pile_retrieval.cli import compare, leaderboard, report
    from pile_retrieval.evaluation import planners as ev

    about = dict(suite="v1", suite_hash="1" * 64, split="test", code_version="x")
    good = [_r("s", "nbo", 0, **about), _r("s", "baseline", 0, actions=2, **about)]
    for d in ("a", "b"):
        (tmp_path / d).mkdir()
        _damaged(tmp_path / d / "results.jsonl", good)
    a, b = str(tmp_path / "a"), str(tmp_path / "b")
    assert report.main([a]) == 0
    assert compare.main([a, b]) == 0
    assert leaderboard.main([f"{a}/results.jsonl", "--out", str(tmp_path / "lb")]) == 0
    assert len(_warnings(capsys.readouterr().err)) == 2  # one per file
    jobs = [ev.Job("s.yaml", "nbo", 0), ev.Job("s.yaml", "nbo", 1)]
    monkeypatch.setattr(ev, "scenario_identity", lambda path, overrides=(): ("s", "h"))
    assert ev.pending_jobs(jobs, a) == [jobs[1]]
    ev.compact_results(tmp_path / "a" / "results.jsonl")  # a sweep's start: the damage goes
    assert [json.loads(x) for x in (tmp_path / "a" / "results.jsonl").read_text().splitlines()] == (
        good
    )
    moved = (tmp_path / "a" / "results.jsonl.damaged").read_bytes().split(b"\n")
    assert moved[0] == b"42" and moved[2].endswith(b'"trial": 1}') and len(moved) == 5
