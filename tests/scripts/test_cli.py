"""Every command line (pile_retrieval.cli, one module a verb of `pile-retrieval`, and a thin
scripts/*.py each) parses with cli.args.OneLineParser: --help documents each option, and a
command-line error is one line on stderr with exit status 2. In process (main(argv)), so that
it stays fast."""

import argparse
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

import pile_retrieval.cli as verbs
from pile_retrieval.cli import args as cli

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = sorted(p.name for p in (ROOT / "scripts").glob("*.py"))
FOUR = str(ROOT / "models" / "scenarios" / "four_square.yaml")


def _module(script: str):
    return importlib.import_module("pile_retrieval.cli." + Path(script).stem)


def _run(script: str, argv, capsys, monkeypatch=None):
    """(exit status, stdout, stderr, the parsers it built) of main(argv)."""
    parsers = []
    if monkeypatch is not None:
        parse_args = cli.OneLineParser.parse_args

        def recording(self, *args, **kwargs):
            parsers.append(self)
            return parse_args(self, *args, **kwargs)

        monkeypatch.setattr(cli.OneLineParser, "parse_args", recording)
    main = _module(script).main
    try:
        status = main(argv)
    except SystemExit as e:
        status = e.code
    out, err = capsys.readouterr()
    return status, out, err, parsers


def test_every_command_line_is_a_verb_and_a_script():
    modules = {p.stem for p in (ROOT / "cli").glob("*.py")} - {"__init__", "args"}
    assert sorted(verbs.VERBS.values()) == sorted(modules)
    assert SCRIPTS == sorted(f"{m}.py" for m in modules)


@pytest.mark.parametrize("script", SCRIPTS)
def test_a_script_only_calls_its_verbs_main(script):
    text = (ROOT / "scripts" / script).read_text()
    code = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith(("#", '"""'))]
    assert code == [
        "import sys",
        f"from pile_retrieval.cli.{Path(script).stem} import main",
        'if __name__ == "__main__":',
        "    sys.exit(main())",
    ]


def test_the_verbs_are_listed_and_dispatched(capsys, monkeypatch):
    assert verbs.main(["--help"]) == 0
    out = capsys.readouterr().out
    for verb in verbs.VERBS:
        assert f"\n  {verb} " in out
    assert verbs.main(["fly"]) == 2
    assert capsys.readouterr().err.startswith("error: unknown verb 'fly'; allowed verbs: run, ")
    seen = []
    monkeypatch.setattr(_module("report.py"), "main", lambda argv: seen.append(argv) or 7)
    assert verbs.main(["report", "runs/x"]) == 7 and seen == [["runs/x"]]


def test_the_console_entry_point_runs_the_verbs():
    exe = Path(sys.executable).with_name("pile-retrieval")
    r = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "bench-grasp-metric" in r.stdout, r.stderr


@pytest.mark.parametrize("script", SCRIPTS)
def test_help_documents_every_option(script, capsys, monkeypatch):
    status, out, err, parsers = _run(script, ["--help"], capsys, monkeypatch)
    assert status == 0 and out.startswith("usage: "), (status, err)
    (parser,) = parsers
    assert isinstance(parser, cli.OneLineParser)
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        name = action.option_strings[0] if action.option_strings else action.dest
        assert action.help and action.help != argparse.SUPPRESS, f"{script} {name}: no help"
        assert name in out, f"{script} {name}"
        assert " ".join(action.help.split()[:2]).split("%")[0] in " ".join(out.split()), (
            f"{script} {name}: its help is not printed"
        )


@pytest.mark.parametrize("script", SCRIPTS)
def test_an_unknown_option_is_one_line_and_exit_2(script, capsys):
    status, out, err, _ = _run(script, ["--no-such-option"], capsys)
    assert status == 2 and out == ""
    assert len(err.splitlines()) == 1 and "error: " in err, err


@pytest.mark.parametrize(
    "script, argv, says",
    [
        ("run_episode.py", ["--scenario", FOUR, "--out", "x", "--trial", "1.5"], "--trial"),
        ("run_episode.py", ["--scenario", FOUR, "--out", "x", "--seed", "-1"], "--seed"),
        ("run_episode.py", ["--scenario", FOUR, "--out", "x", "--seed", "x"], "--seed"),
        ("run_episode.py", ["--out", "x"], "--scenario"),
        (
            "evaluate_planners.py",
            ["--scenarios", FOUR, "--out", "x", "--workers", "-1"],
            "--workers",
        ),
        (
            "evaluate_planners.py",
            ["--scenarios", FOUR, "--out", "x", "--trials", "1.5"],
            "--trials",
        ),
        (
            "evaluate_planners.py",
            ["--scenarios", FOUR, "--out", "x", "--executor", "slurm"],
            "--executor",
        ),
        ("make_piles.py", ["--out", "x", "--n", "0"], "--n"),
        ("make_piles.py", ["--out", "x", "--n", "2.5"], "--n"),
        ("make_piles.py", ["--out", "x", "--seed", "-4"], "--seed"),
        ("make_piles.py", ["--out", "x", "--bags", "9-3"], "--bags"),
        ("make_piles.py", ["--out", "x", "--length", "0.3-0.2"], "--length"),
        ("make_piles.py", ["--out", "x", "--thickness", "thin"], "--thickness"),
        ("eval_perception.py", ["--scenarios", FOUR, "--trials", "-2"], "--trials"),
        ("eval_perception.py", ["--scenarios", FOUR, "--settle", "-1"], "--settle"),
        ("eval_registration.py", ["--sim-seeds", "1.5"], "--sim-seeds"),
        ("evaluate_grasp_metric.py", ["--objects", "o", "--out", "x", "--seed", "-1"], "--seed"),
        (
            "evaluate_grasp_metric.py",
            ["--objects", "o", "--out", "x", "--splits", "two"],
            "--splits",
        ),
        ("bench_cpd.py", ["--trials", "0"], "--trials"),
        ("bench_cpd.py", ["--seed", "-1"], "--seed"),
        ("bench_planner.py", ["--repeats", "0"], "--repeats"),
        ("bench_registration.py", ["--points", "many"], "--points"),
        ("bench_sim.py", ["--settle", "soon"], "--settle"),
        ("report.py", [], "dir"),
        # Output paths that cannot be written (afile is a file in the working folder).
        ("run_episode.py", ["--scenario", FOUR, "--out", "afile"], "--out: 'afile' is a file"),
        ("evaluate_planners.py", ["--scenarios", FOUR, "--out", "afile/sub"], "--out"),
        ("make_piles.py", ["--out", "afile"], "--out"),
        ("eval_perception.py", ["--scenarios", FOUR, "--json", "afile/x.json"], "--json"),
        ("eval_perception.py", ["--scenarios", FOUR, "--plot", "."], "--plot: '.' is a folder"),
        ("evaluate_grasp_metric.py", ["--objects", "o", "--out", "afile"], "--out"),
        # Output paths where no file can be made, found before any work; an empty one.
        (
            "run_episode.py",
            ["--scenario", FOUR, "--out", "/proc/self"],
            "--out: '/proc/self' cannot be written: no file can be made in '/proc/self'",
        ),
        ("evaluate_planners.py", ["--scenarios", FOUR, "--out", "/proc/x/y"], "--out: '/proc/x/y'"),
        ("run_episode.py", ["--scenario", FOUR, "--out", ""], "--out: is empty; give a folder"),
        ("compare.py", ["a", "b", "--out", "/proc/x.md"], "--out: '/proc/x.md' cannot be written"),
        ("report.py", ["/proc/self"], "argument dir: '/proc/self' cannot be written"),
        ("eval_registration.py", ["--json", "/proc/x/r.json"], "--json: '/proc/x/r.json'"),
    ],
)
def test_bad_values_are_one_line_and_exit_2(script, argv, says, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("")
    status, out, err, _ = _run(script, argv, capsys)
    assert status == 2 and out == ""
    assert len(err.splitlines()) == 1 and "error: " in err and says in err, err


def test_a_bad_option_from_the_shell_is_one_line_and_status_2(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            str(ROOT / "scripts" / "make_piles.py"),
            "--out",
            str(tmp_path),
            "--n",
            "-3",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.splitlines() == ["error: argument --n: must be an integer >= 1, got '-3'"]


def test_an_option_without_help_is_a_programming_error():
    with pytest.raises(ValueError, match="--quiet has no help"):
        cli.OneLineParser().add_argument("--quiet", action="store_true")


def test_workers_beyond_the_cpus_are_capped_with_a_warning(capsys, tmp_path):
    import os

    parse_args = _module("evaluate_planners.py").parse_args
    cpus = os.cpu_count() or 1
    args = parse_args(["--scenarios", FOUR, "--out", str(tmp_path), "--workers", "1000"])
    err = capsys.readouterr().err
    assert args.workers == cpus
    assert err.splitlines() == [
        f"warning: --workers 1000 is more than this machine's {cpus} CPUs; running {cpus} at once"
    ]
    args = parse_args(["--scenarios", FOUR, "--out", str(tmp_path), "--workers", str(cpus)])
    assert args.workers == cpus and capsys.readouterr().err == ""
    # a Ray cluster joined by address has CPUs of its own
    argv = ["--scenarios", FOUR, "--out", str(tmp_path), "--workers", "1000", "--address", "a:1"]
    assert parse_args(argv).workers == 1000


def test_a_sweep_refuses_a_trial_with_no_valid_start_before_any_episode(
    capsys, tmp_path, monkeypatch
):
    import numpy as np

    from pile_retrieval.diagrams import scenario as sc
    from pile_retrieval.diagrams.scenario_checks import check_start
    from pile_retrieval.diagrams.scenario_loader import load_scenario

    s = load_scenario(FOUR, ["perturbation.xy_std=0.03"])

    def first_draw_fails(k):
        try:
            check_start(sc._drawn_start(s, s.seed + k, np.random.default_rng(s.seed + k)))
        except sc.ScenarioError:
            return True
        return False

    k = next(k for k in range(100) if first_draw_fails(k))
    monkeypatch.setattr(sc, "MAX_START_DRAWS", 1)
    out = tmp_path / "sweep"
    argv = ["--scenarios", FOUR, "--out", str(out), "--trials", f"0-{k}", "--planners", "nbo"]
    status, stdout, err, _ = _run(
        "evaluate_planners.py", [*argv, "--set", "perturbation.xy_std=0.03"], capsys
    )
    assert status == 2 and stdout == "" and not out.exists()
    assert err.splitlines() == [err.strip()] and f"trial {k}: none of 1 draws" in err, err


def test_the_grasp_metric_caps_its_workers_too(capsys, tmp_path):
    import os

    cpus = os.cpu_count() or 1
    ap = _module("evaluate_grasp_metric.py").parser()
    args = ap.parse_args(["--objects", str(tmp_path), "--out", str(tmp_path), "--workers", "999"])
    assert args.workers == cpus and "more than this machine's" in capsys.readouterr().err


def test_the_benchs_default_output_folder_is_checked_before_work(capsys, tmp_path, monkeypatch):
    suite = tmp_path / "tiny.yaml"
    suite.write_text(f"name: tiny\ntest:\n  scenarios: [{{files: [{FOUR}], trials: '0'}}]\n")
    (tmp_path / "runs").write_text("a file where the default folder's parent must be")
    monkeypatch.chdir(tmp_path)
    status, out, err, _ = _run("bench.py", ["--suite", str(suite), "--planners", "nbo"], capsys)
    assert status == 2 and len(err.strip().splitlines()) == 1
    assert "argument --out (default runs/bench_tiny_test)" in err and "is a file" in err
    assert "episodes" not in out
