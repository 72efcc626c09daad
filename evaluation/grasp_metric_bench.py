"""The grasp-metric ranking benchmark behind scripts/bench_grasp_metric.py (its target: ranking
50 candidates against 18 demonstrations takes at most TARGET_S).

Per case (object, task): the scripted demonstrations (diagrams/demo_scene.py, cached), the first
n_demos of them as the demonstration set, and n_cands antipodal candidates sampled on the
isolated object of the first held-out shot that yields that many. Both paths rank the same
candidates against the same demonstration set:

    shared          systems.grasp_ranking.rank_candidates (registrations shared by the candidates)
    per-candidate   systems.grasp_metric.score_candidates (every candidate registered on its own)

Times are wall and CPU seconds of the whole ranking (isolation included), mean over the runs.
The agreement of the two rankings: Spearman's rho of the m_suit values, whether the top-1 is the
same candidate, the rank the shared top-1 has in the per-candidate ranking, the top-5 overlap,
the median and 90th percentile of |m_suit difference|. The same figures for each path against
itself run with the metric's seed + 1 (the shared one always, the per-candidate one with two or
more per-candidate runs) are the noise floor: how much an arbitrary seed alone moves a ranking.
The average precision of contacts on the task's part (the part box in the object's ground-truth
pose, as in evaluation/grasp_metric.py) says which ranking serves the task.
"""

import dataclasses
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import spearmanr

from pile_retrieval.diagrams.demo_scene import DemoConfig, cached_demonstrations
from pile_retrieval.evaluation.grasp_metric import PART_MARGIN, EvalError, average_precision
from pile_retrieval.models.household import load_object_dir
from pile_retrieval.systems import grasp_metric as gm
from pile_retrieval.systems import grasp_ranking as gr
from pile_retrieval.systems.antipodal import sample_antipodal_grasps
from pile_retrieval.systems.checks import ConfigError, at_least, require
from pile_retrieval.systems.suitability import NORMALIZATIONS

TARGET_S = 2.0  # wall-time target of one ranking, 50 candidates x 18 demonstrations, s


@dataclass
class BenchConfig:
    objects: str = "models/objects"
    # (object, task) pairs.
    cases: list = field(default_factory=lambda: [("mug_a", "pour"), ("mug_a", "handover")])
    n_demos: int = 18
    n_cands: int = 50
    # Runs of the shared ranking, and of the per-candidate one (>= 2 adds its noise floor).
    repeats: int = 3
    reference_repeats: int = 1
    cache: str = "runs/grasp_metric_cache"
    seed: int = 0
    normalization: str = "minmax"
    symmetry: bool = True
    demo: DemoConfig = field(default_factory=DemoConfig)
    metric: gm.MetricParams = field(default_factory=gm.MetricParams)
    rank: gr.RankParams = field(default_factory=gr.RankParams)


def check_bench_config(cfg: BenchConfig) -> None:
    """Raises ConfigError naming the first field the benchmark cannot use."""
    for f, low in (("n_demos", 2), ("n_cands", 2), ("repeats", 1), ("reference_repeats", 1)):
        v = getattr(cfg, f)
        require(isinstance(v, int) and v >= low, f, v, f"an integer >= {low}")
    require(
        cfg.normalization in NORMALIZATIONS,
        "normalization",
        cfg.normalization,
        ", ".join(NORMALIZATIONS),
    )
    require(len(cfg.cases) > 0, "cases", cfg.cases, "at least one OBJECT:TASK")
    at_least(cfg, ("seed",), 0)
    for sub, check in (("metric", gm.check_metric_params), ("rank", gr.check_rank_params)):
        try:
            check(getattr(cfg, sub))
        except ConfigError as e:
            raise e.within(sub) from None


@dataclass
class View:
    """One case's inputs: the demonstration set, the scene cloud (C) of the held-out shot, its
    candidates (X_CG, p_C) and whether each contact lies on the task's part."""

    name: str
    demo: gm.DemoSet
    cloud_C: np.ndarray
    candidates: list
    on_part: np.ndarray
    shot: int


def prepare_view(spec, task, cfg: BenchConfig) -> View:
    """The case's demonstration set and candidates; EvalError if no held-out shot gives n_cands."""
    tspec = spec.task(task)
    demo_cfg = dataclasses.replace(
        cfg.demo, seed=cfg.seed, grasps=max(cfg.demo.grasps, cfg.n_demos + 1)
    )
    d = cached_demonstrations(spec, task, demo_cfg, os.path.join(cfg.cache, "demos"))
    n = cfg.n_demos
    records = [gm.GraspRecord(c, X, p) for c, X, p in zip(d.clouds[:n], d.X_CG[:n], d.p_C[:n])]
    demo = gm.build_demo_set(task, records, cfg.metric)
    rng = np.random.default_rng(cfg.seed)
    half = 0.5 * np.asarray(tspec.part.size) + PART_MARGIN
    for i in range(n, len(d.clouds)):
        try:
            obj = gm.isolate_object(d.clouds[i], d.p_C[i], cfg.metric)
        except gm.Unscorable:
            continue
        cands = sample_antipodal_grasps(obj, cfg.n_cands, rng, demo_cfg.gripper)
        if len(cands) < cfg.n_cands:
            continue
        X_OC = np.linalg.inv(d.X_CO[i])
        q = np.array([p for _, p in cands]) @ X_OC[:3, :3].T + X_OC[:3, 3]
        on_part = np.all(np.abs(q - tspec.part.center) <= half, axis=1)
        return View(f"{spec.name}/{task}", demo, d.clouds[i], cands, on_part, i)
    raise EvalError(
        f"{spec.name}/{task}: no held-out shot (of {len(d.clouds) - n}) gives {cfg.n_cands} "
        f"antipodal candidates"
    )


@dataclass
class TimedRow:
    name: str
    wall_s: float  # mean over the runs
    wall_sd: float
    cpu_s: float
    runs: int


def timed_row(name: str, step: Callable[[], object], repeats: int):
    """(TimedRow, the last result) of `step` (no arguments) run `repeats` times.

    The place for more rows of the benchmark: a step that includes the ranking (e.g. a
    "perceive-plan step with ranking", left to whoever builds that step) is a callable passed
    to run(..., extra_steps=[(name, callable)]); it is timed here like the rankings are."""
    walls, cpus, out = [], [], None
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        out = step()
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    return TimedRow(
        name, float(np.mean(walls)), float(np.std(walls)), float(np.mean(cpus)), repeats
    ), out


def agreement(reference, other) -> dict:
    """Agreement of two m_suit rankings of the same candidates (lower = better)."""
    a, b = np.asarray(reference, float), np.asarray(other, float)
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    rank_a = np.argsort(np.argsort(a, kind="stable"), kind="stable")
    top = min(5, len(a))
    diff = np.abs(a - b)
    return {
        "spearman": float(spearmanr(a, b)[0]),
        "top1_same": bool(np.argmin(a) == np.argmin(b)),
        "top1_rank": int(rank_a[np.argmin(b)]),
        "top5": len(set(np.argsort(a)[:top]) & set(np.argsort(b)[:top])),
        "dm_p50": float(np.median(diff)),
        "dm_p90": float(np.percentile(diff, 90)),
        "scored": int(ok.sum()),
    }


def _m(scores):
    return np.array([s.m_suit for s in scores])


def bench_case(view: View, cfg: BenchConfig) -> dict:
    """Times both rankings of one view and compares them; per-candidate run k > 1 and one more
    shared run use the metric's seed + 1 (the noise floors: how much the seed alone moves each
    ranking)."""
    c = cfg
    reseeded = dataclasses.replace(c.metric, seed=c.metric.seed + 1)

    def shared(params=c.metric):
        return gr.rank_candidates(
            view.demo,
            view.cloud_C,
            view.candidates,
            params,
            c.normalization,
            None,
            c.symmetry,
            c.rank,
        )

    def per_candidate(params):
        return gm.score_candidates(
            view.demo, view.cloud_C, view.candidates, params, c.normalization, None, c.symmetry
        )

    load0 = os.getloadavg()
    row_s, sh = timed_row("shared", shared, c.repeats)
    ref_runs, rows_r = [], []
    for k in range(c.reference_repeats):  # one at a time: each result is kept
        r, out = timed_row(
            "per-candidate", lambda k=k: per_candidate(c.metric if k == 0 else reseeded), 1
        )
        ref_runs.append(out)
        rows_r.append(r)
    row_r = TimedRow(
        "per-candidate",
        float(np.mean([r.wall_s for r in rows_r])),
        float(np.std([r.wall_s for r in rows_r])),
        float(np.mean([r.cpu_s for r in rows_r])),
        len(rows_r),
    )
    ref = _m(ref_runs[0])
    return {
        "case": view.name,
        "shot": view.shot,
        "demos": len(view.demo.clouds),
        "cands": len(view.candidates),
        "shared": row_s,
        "reference": row_r,
        "agree": agreement(ref, _m(sh)),
        "floor": agreement(ref, _m(ref_runs[1])) if len(ref_runs) > 1 else None,
        "shared_floor": agreement(_m(sh), _m(shared(reseeded))),
        "ap_shared": average_precision(_m(sh), view.on_part),
        "ap_reference": average_precision(ref, view.on_part),
        "on_part": int(view.on_part.sum()),
        "load": (load0, os.getloadavg()),
    }


def run(cfg: BenchConfig, extra_steps=(), progress=print) -> tuple:
    """(case results, extra TimedRows): every case of cfg, then each (name, callable) of
    extra_steps timed over cfg.repeats. Raises ConfigError, SpecError or EvalError on input it
    cannot use, before the heavy work where it can."""
    check_bench_config(cfg)
    specs = {s.name: s for s in load_object_dir(cfg.objects)}
    for o, t in cfg.cases:
        require(
            o in specs, "cases", f"{o}:{t}", f"objects in {cfg.objects}: {', '.join(sorted(specs))}"
        )
        specs[o].task(t)  # SpecError naming the allowed tasks
    results = []
    for o, t in cfg.cases:
        progress(f"{o}/{t}: demonstrations, demonstration set, candidates ...")
        view = prepare_view(specs[o], t, cfg)
        progress(
            f"{o}/{t}: ranking {len(view.candidates)} candidates x "
            f"{len(view.demo.clouds)} demonstrations ..."
        )
        results.append(bench_case(view, cfg))
    extra = [timed_row(name, step, cfg.repeats)[0] for name, step in extra_steps]
    return results, extra


def table_lines(results, extra=()) -> list:
    """Markdown table of the case results (and of any extra timed steps)."""
    head = (
        "| case | demos x cands | shared s (CPU) | per-candidate s (CPU) | speed-up | Spearman | "
        "top-1 same | shared top-1's rank | top-5 overlap | abs dm_suit p50 / p90 | "
        "AP on part shared / per-cand |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in results:
        s, f, a = r["shared"], r["reference"], r["agree"]
        lines.append(
            f"| {r['case']} | {r['demos']} x {r['cands']} | "
            f"{s.wall_s:.2f} +- {s.wall_sd:.2f} ({s.cpu_s:.2f}) | "
            f"{f.wall_s:.1f} ({f.cpu_s:.1f}) | {f.wall_s / max(s.wall_s, 1e-9):.0f}x | "
            f"{a['spearman']:.2f} | "
            f"{'yes' if a['top1_same'] else 'no'} | {a['top1_rank']} | {a['top5']}/5 | "
            f"{a['dm_p50']:.3f} / {a['dm_p90']:.3f} | "
            f"{r['ap_shared']:.2f} / {r['ap_reference']:.2f} |"
        )
        for key, what in (
            ("floor", "per-candidate vs per-candidate, seed + 1"),
            ("shared_floor", "shared vs shared, seed + 1"),
        ):
            b = r[key]
            if b:
                lines.append(
                    f"| {r['case']}: {what} | | | | | {b['spearman']:.2f} | "
                    f"{'yes' if b['top1_same'] else 'no'} | {b['top1_rank']} | {b['top5']}/5 | "
                    f"{b['dm_p50']:.3f} / {b['dm_p90']:.3f} | |"
                )
    if extra:
        lines += ["", "| step | mean s | sd s | CPU s | runs |", "|---|---|---|---|---|"]
        lines += [
            f"| {e.name} | {e.wall_s:.3f} | {e.wall_sd:.3f} | {e.cpu_s:.3f} | {e.runs} |"
            for e in extra
        ]
    return lines


def summary_lines(results) -> list:
    out = []
    for r in results:
        s = r["shared"].wall_s
        l0, l1 = r["load"]
        out.append(
            f"{r['case']} (shot {r['shot']}, {r['on_part']} contacts on the part): shared ranking "
            f"{s:.2f} s, {'within' if s <= TARGET_S else 'OVER'} the {TARGET_S:.0f} s target; "
            f"load average {l0[0]:.1f} -> {l1[0]:.1f} on {os.cpu_count()} cores"
        )
    return out


# ---------------------------------------------------------------------------------------------
# The perceive-plan step of an episode, with ranking.


def perceive_plan_step(scenario_path, overrides=("planner.name=nbo-task",)):
    """(row name, step): the step renders the camera of `scenario_path`'s pile (settled as the
    episode's supervisor lets it) and runs segmentation, the target's pose estimate, the
    candidates, their ranking and nbo-task's decision, the way the episode's diagram does;
    each call starts from fresh caches (the plant's positions set anew)."""
    from pydrake.systems.analysis import Simulator

    from pile_retrieval.diagrams.episode import build_episode
    from pile_retrieval.diagrams.scenario_loader import load_scenario

    s = load_scenario(scenario_path, list(overrides))
    ep = build_episode(s, figures=False)
    sim = Simulator(ep.diagram)
    ctx = sim.get_mutable_context()
    sim.Initialize()
    sim.AdvanceTo(max(s.supervisor.settle_s - 0.01, 0.0))
    plant_ctx = ep.handles.plant.GetMyMutableContextFromRoot(ctx)
    planner_ctx = ep.planner.GetMyContextFromRoot(ctx)

    def step():
        ep.handles.plant.SetPositions(plant_ctx, ep.handles.plant.GetPositions(plant_ctx))
        return ep.planner.GetOutputPort("decision").Eval(planner_ctx)

    return (
        f"perceive-plan step with ranking ({s.name}, {s.grasp_metric.candidates.candidates} "
        f"candidates)",
        step,
    )
