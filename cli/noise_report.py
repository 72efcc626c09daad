"""Runs planners and the perception scores at several noise levels of a camera preset and writes
every figure against the level.

    pile-retrieval noise --scenarios runs/piles_5150/pile_*.yaml --trials 1 \\
        --preset d435 --levels 0,0.5,1,2 --out runs/noise_5150 --workers 2 \\
        --set camera.calibration_error.xyz_std=0.003

Each level runs in OUT/level_<k>/ (results.jsonl as a sweep writes it, perception.json); the
same command run again skips what is done. Writes OUT/report.md and OUT/noise.png (see
evaluation/noise_report.py). --set applies to every level (calibration error, randomization,
a planner's config). Bad input is one line on stderr and exit status 2.
"""

import json
import math
import sys
from pathlib import Path

from pile_retrieval.cli.args import (
    OneLineParser,
    add_sweep_options,
    episode_bar,
    print_error,
)

WHAT = ("planners", "perception")


def parse_args(argv=None):
    from pile_retrieval.diagrams.sensor_model import PRESETS

    ap = OneLineParser(description=__doc__.splitlines()[0])
    add_sweep_options(ap, trials="1")
    ap.add_argument(
        "--preset",
        default="d435",
        choices=[p for p in PRESETS if p != "ideal"],
        help="the camera whose noise is scaled (default d435)",
    )
    ap.add_argument(
        "--levels",
        default="0,0.5,1,2",
        help="comma-separated noise levels, times the preset's (default 0,0.5,1,2)",
    )
    ap.add_argument(
        "--what",
        default=",".join(WHAT),
        help="what to run at each level: planners, perception or both (default both)",
    )
    return ap.parse_args(argv)


def parse_levels(text: str) -> list:
    """The --levels value as floats in [0, MAX_LEVEL]; ValueError naming what is wrong."""
    from pile_retrieval.diagrams.sensor_model import MAX_LEVEL

    levels = []
    for part in text.split(","):
        try:
            v = float(part)
        except ValueError:
            raise ValueError(f"--levels: {part.strip()!r} is not a number") from None
        if not (math.isfinite(v) and 0 <= v <= MAX_LEVEL):
            raise ValueError(f"--levels: {v:g} is outside [0, {MAX_LEVEL:g}]")
        if v not in levels:
            levels.append(v)
    return levels


def parse_what(text: str) -> list:
    what = [w.strip() for w in text.split(",") if w.strip()]
    bad = [w for w in what if w not in WHAT]
    if bad or not what:
        raise ValueError(f"--what: {', '.join(bad) or 'nothing'} given; allowed: {', '.join(WHAT)}")
    return what


def perception_level(paths: list, overrides: list, trials: list, path: Path) -> list:
    """The perception rows of every scenario and trial at one level, resumed from and written
    to `path` after each frame (a killed run loses one frame at most)."""
    from tqdm import tqdm

    from pile_retrieval.diagrams.scenario import perturbed
    from pile_retrieval.diagrams.scenario_loader import load_scenario
    from pile_retrieval.evaluation import perception as ev

    rows = json.loads(path.read_text())["scenarios"] if path.exists() else []
    done = {(r["name"], int(r["trial"])) for r in rows}
    bases = [load_scenario(p, overrides) for p in paths]
    todo = [(b, k) for b in bases for k in trials if (b.name, k) not in done]
    for base, k in tqdm(todo, desc=f"perception {path.parent.name}", unit="frame"):
        row, _, _ = ev.evaluate_frame(perturbed(base, k), base.name, k)
        rows.append(row)
        path.write_text(json.dumps({"scenarios": rows, "summary": ev.summary_of(rows)}, indent=1))
    return rows


def main(argv=None) -> int:
    args = parse_args(argv)
    from pile_retrieval.cli.evaluate_planners import planner_names
    from pile_retrieval.diagrams.scenario import ScenarioError
    from pile_retrieval.evaluation import noise_report as nr
    from pile_retrieval.evaluation import planners as ev

    try:
        levels = parse_levels(args.levels)
        what = parse_what(args.what)
        planners = planner_names(args.planners) if "planners" in what else []
        for item in args.set:
            key = item.partition("=")[0].strip()
            if key in ("camera.noise", "camera.noise.preset", "camera.noise.level"):
                raise ScenarioError(f"--set {key}: set by --preset and --levels here")
        # Every scenario loads at every level before anything runs.
        overrides = {lv: list(args.set) + nr.level_overrides(args.preset, lv) for lv in levels}
        for lv in levels:
            trials, names = ev.checked_sweep(
                args.scenarios, overrides[lv], args.trials, args.executor
            )
    except (ScenarioError, ValueError) as e:
        return print_error(e)
    out = Path(args.out)
    for lv in levels:
        d = nr.level_dir(out, lv)
        d.mkdir(parents=True, exist_ok=True)
        if planners:
            jobs = [
                ev.Job(p, pl, k, tuple(overrides[lv]))
                for p in names
                for pl in planners
                for k in trials
            ]
            done = len(jobs) - len(ev.pending_jobs(jobs, d))
            print(f"level {lv:g}: {len(jobs)} episodes, {done} already in {d / 'results.jsonl'}")
            bar, finished = episode_bar(len(jobs), done)
            ev.sweep(jobs, d, args.workers, False, False, finished, args.executor, args.address)
            bar.close()
        if "perception" in what:
            perception_level(args.scenarios, overrides[lv], trials, d / "perception.json")
    figures = nr.collect(out, levels)
    text = nr.markdown(figures, args.preset)
    (out / "report.md").write_text(text)
    nr.plot(figures, out / "noise.png")
    print(text)
    print(f"report: {out / 'report.md'}\nplot:   {out / 'noise.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
