"""Reproduces the thesis's experiment (Chapter 4, Tables 4.2-4.5) in simulation, and goes past it.

    .venv/bin/python scripts/evaluate_grasp_metric.py --objects models/objects --out runs/grasp_metric \
        [--splits 3] [--seed 0] [--cache runs/grasp_metric_cache] [--workers 2]

Per object and task: 30 scripted demonstrations (diagrams/demo_scene.py, cached), 3 random
splits into 18 demonstrations and 12 candidates. Ranking of 24 candidates per task (its 12 and
12 of the object's other task(s)): p_correct, 1st rank, AP / Hit@1 for d_rot, d_cp and m_suit,
with min-max and z-score normalisation, all / best 50% / best 3 demonstrations by d_reg, with
and without gripper symmetry; task classification (c_correct); a random-score baseline; and
antipodal candidates sampled on the isolated cloud, ranked by m_suit. Writes OUT/tables.md and
OUT/results.json and prints per-stage timing.

Every candidate-demonstration and demonstration-demonstration registration the splits need is
computed once per object (in parallel processes) and cached, so reruns are fast.
"""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one thread per worker process; we parallelise pairs

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from dataclasses import asdict  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from diagrams.demo_scene import DemoConfig, _cache_key, cached_demonstrations  # noqa: E402
from models.household import SpecError, load_object_dir  # noqa: E402
from systems import grasp_metric as gm  # noqa: E402

N_DEMOS, N_CANDS = 18, 12
SUBSETS = {"all": None, "best50": N_DEMOS // 2, "best3": 3}
METRICS = ("d_rot", "d_cp", "m_suit")
KEYS = ("d_reg", "d_rot", "d_rot_sym", "d_cp")

# ---------------------------------------------------------------------------------------------
# Pair registrations in worker processes.

_W = {}


def _worker_pairs(args):
    obj, clouds, pairs, params = args
    cache = _W.setdefault(obj, {})
    for i, pts in clouds.items():
        if i not in cache:
            cache[i] = gm.prepare_cloud(pts, params)
    out = np.zeros((len(pairs), 4))
    t0 = time.perf_counter()
    for k, (i, j) in enumerate(pairs):
        pm = gm.register(cache[i], cache[j], params)
        out[k] = [pm.d_reg, pm.d_rot, pm.d_rot_sym, pm.d_cp]
    return pairs, out, time.perf_counter() - t0


def make_splits(n_per_task, tasks, n_splits, seed):
    """splits[s][task] = (demo indices, candidate indices) into that task's grasps."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_splits):
        sp = {}
        for t in tasks:
            perm = rng.permutation(n_per_task[t])
            # fewer candidates only if some grasps were unscorable (reported in the timing block)
            sp[t] = (np.sort(perm[:N_DEMOS]), np.sort(perm[N_DEMOS:N_DEMOS + min(N_CANDS, n_per_task[t] - N_DEMOS)]))
        out.append(sp)
    return out


def negatives(task, tasks, split):
    """12 candidates of the object's other task(s) (evenly from each), as (task, index) pairs."""
    others = [t for t in tasks if t != task]
    per = [N_CANDS // len(others) + (1 if k < N_CANDS % len(others) else 0) for k in range(len(others))]
    return [(t, i) for t, n in zip(others, per) for i in split[t][1][:n]]


# ---------------------------------------------------------------------------------------------
# Scores from the pair matrices.


def average_precision(scores, labels):
    order = np.argsort(scores, kind="stable")
    lab = np.asarray(labels)[order]
    hits = np.cumsum(lab)
    prec = hits / np.arange(1, len(lab) + 1)
    return float(np.sum(prec * lab) / max(lab.sum(), 1))


def rank_stats(scores, labels):
    scores = np.asarray(scores, float)
    labels = np.asarray(labels, bool)
    order = np.argsort(scores, kind="stable")
    n = int(labels.sum())
    return {"p_correct": 100.0 * labels[order[:n]].mean(), "first": bool(labels[order[0]]),
            "ap": average_precision(scores, labels)}


def candidate_metrics(pairs, cand, demos, norm, rot_key, normalization, k):
    """(m_suit, d_rot*, d_cp*) of candidate `cand` (global index) against demo indices."""
    v = np.array([pairs[(cand, d)] for d in demos])  # (n, 4): d_reg, d_rot, d_rot_sym, d_cp
    rot = v[:, 2] if rot_key == "d_rot_sym" else v[:, 1]
    m, r, c, _ = gm.m_suit(rot, v[:, 3], v[:, 0], norm[rot_key], norm["d_cp"], normalization, k)
    return {"m_suit": m, "d_rot": r, "d_cp": c}


def evaluate_object(obj, tasks, gidx, splits, pairs, rng_seed):
    """Rows for one object. gidx[task][i] = global grasp index of the task's i-th grasp."""
    rows = []
    rng = np.random.default_rng(rng_seed)
    acc = {}  # (task, normalization, subset, symmetry) -> lists
    rand_acc = {t: [] for t in tasks}
    for split in splits:
        dem = {t: [gidx[t][i] for i in split[t][0]] for t in tasks}
        cands = {t: [gidx[t][i] for i in split[t][1]] for t in tasks}
        norm = {}
        for t in tasks:
            D = dem[t]
            vals = np.array([pairs[(D[a], D[b])] for a in range(len(D)) for b in range(a + 1, len(D))])
            norm[t] = {"d_rot": gm.NormParams.of(vals[:, 1]), "d_rot_sym": gm.NormParams.of(vals[:, 2]),
                       "d_cp": gm.NormParams.of(vals[:, 3])}
        for t in tasks:
            ranked = cands[t] + [gidx[tt][i] for tt, i in negatives(t, tasks, split)]
            labels = [True] * len(cands[t]) + [False] * (len(ranked) - len(cands[t]))
            for normalization in gm.NORMALIZATIONS:
                for sub, k in SUBSETS.items():
                    for sym in (False, True):
                        rk = "d_rot_sym" if sym else "d_rot"
                        ms = [candidate_metrics(pairs, c, dem[t], norm[t], rk, normalization, k) for c in ranked]
                        st = {m: rank_stats([x[m] for x in ms], labels) for m in METRICS}
                        # classification of the task's own candidates: lowest score over tasks
                        cc = {m: [] for m in METRICS}
                        for c in cands[t]:
                            per_task = {tt: candidate_metrics(pairs, c, dem[tt], norm[tt], rk, normalization, k)
                                        for tt in tasks}
                            for m in METRICS:
                                cc[m].append(min(tasks, key=lambda tt: per_task[tt][m]) == t)
                        a = acc.setdefault((t, normalization, sub, sym), {"st": [], "cc": []})
                        a["st"].append(st)
                        a["cc"].append({m: 100.0 * np.mean(cc[m]) for m in METRICS})
            rand_acc[t].append(rank_stats(rng.random(len(ranked)), labels))
    for (t, normalization, sub, sym), a in acc.items():
        row = {"object": obj, "task": t, "normalization": normalization, "subset": sub, "symmetry": sym,
               "scorer": "metric",
               "p_correct": {m: float(np.mean([s[m]["p_correct"] for s in a["st"]])) for m in METRICS},
               "first_rank": {m: float(np.mean([s[m]["first"] for s in a["st"]])) for m in METRICS},
               "c_correct": {m: float(np.mean([c[m] for c in a["cc"]])) for m in METRICS},
               "map": {m: float(np.mean([s[m]["ap"] for s in a["st"]])) for m in METRICS},
               "hit1": {m: float(np.mean([s[m]["first"] for s in a["st"]])) for m in METRICS}}
        rows.append(row)
    for t, sts in rand_acc.items():
        r = {"p_correct": float(np.mean([s["p_correct"] for s in sts])),
             "first": float(np.mean([s["first"] for s in sts])), "ap": float(np.mean([s["ap"] for s in sts]))}
        rows.append({"object": obj, "task": t, "normalization": "none", "subset": "all", "symmetry": False,
                     "scorer": "random",
                     "p_correct": {m: r["p_correct"] for m in METRICS}, "first_rank": {m: r["first"] for m in METRICS},
                     "c_correct": {m: 50.0 for m in METRICS}, "map": {m: r["ap"] for m in METRICS},
                     "hit1": {m: r["first"] for m in METRICS}})
    return rows


# ---------------------------------------------------------------------------------------------
# Tables.


def _tick(x):
    return "✓" if x >= 1.0 - 1e-9 else ("✗" if x <= 1e-9 else f"✗ ({x * 3:.0f}/3)" if False else f"{x:.2f}")


def _find(rows, **kw):
    return [r for r in rows if all(r.get(k) == v for k, v in kw.items())]


def write_tables(rows, timing, antipodal, path):
    L = ["# Task-oriented grasp metric: simulated reproduction of thesis Tables 4.2-4.5", ""]
    L.append("Rankings of 24 candidates per object/task (12 of the task, 12 of the other task), "
             "18 demonstrations, averaged over the random splits. 1st rank: ✓ if the top-ranked candidate "
             "is task-suitable in every split (else the fraction of splits).")
    L.append("")
    names = {"all": "all demonstrations", "best50": "best 50% of demonstrations (by d_reg)",
             "best3": "best 3 demonstrations (by d_reg)"}
    norms = {"minmax": "min-max", "zscore": "z-score"}
    tables = [(s, n, False) for s in SUBSETS for n in gm.NORMALIZATIONS] + [(s, "minmax", True) for s in SUBSETS]
    for sub, norm, sym in tables:
        sel = _find(rows, scorer="metric", normalization=norm, subset=sub, symmetry=sym)
        head = f"## Ranking: {names[sub]}, {norms[norm]} normalisation" + (", gripper symmetry in d_rot (past the thesis)" if sym else "")
        L += [head, "", "| Object/Task | p_correct d_rot | d_cp | m_suit | 1st rank d_rot | d_cp | m_suit | mAP m_suit | Hit@1 m_suit |",
              "|---|---|---|---|---|---|---|---|---|"]
        for r in sel:
            p, f = r["p_correct"], r["first_rank"]
            L.append(f"| {r['object']}/{r['task']} | {p['d_rot']:.1f} | {p['d_cp']:.1f} | {p['m_suit']:.1f} | "
                     f"{_tick(f['d_rot'])} | {_tick(f['d_cp'])} | {_tick(f['m_suit'])} | {r['map']['m_suit']:.3f} | {r['hit1']['m_suit']:.2f} |")
        if sel:
            L.append(f"| **mean** | {np.mean([r['p_correct']['d_rot'] for r in sel]):.1f} | "
                     f"{np.mean([r['p_correct']['d_cp'] for r in sel]):.1f} | {np.mean([r['p_correct']['m_suit'] for r in sel]):.1f} | "
                     f"{np.mean([r['first_rank']['d_rot'] for r in sel]):.2f} | {np.mean([r['first_rank']['d_cp'] for r in sel]):.2f} | "
                     f"{np.mean([r['first_rank']['m_suit'] for r in sel]):.2f} | {np.mean([r['map']['m_suit'] for r in sel]):.3f} | "
                     f"{np.mean([r['hit1']['m_suit'] for r in sel]):.2f} |")
        L.append("")
    for sym in (False, True):
        L += [f"## Task classification c_correct (%), min-max" + (", gripper symmetry" if sym else "") + " (Table 4.5)", "",
              "| Object/Task | all: d_rot | d_cp | m_suit | best 50%: d_rot | d_cp | m_suit | best 3: d_rot | d_cp | m_suit |",
              "|---|---|---|---|---|---|---|---|---|---|"]
        base = _find(rows, scorer="metric", normalization="minmax", subset="all", symmetry=sym)
        means = np.zeros(9)
        for r in base:
            cells = []
            for k, sub in enumerate(SUBSETS):
                rr = _find(rows, scorer="metric", normalization="minmax", subset=sub, symmetry=sym,
                           object=r["object"], task=r["task"])[0]
                cells += [rr["c_correct"][m] for m in METRICS]
            means += np.array(cells) / len(base)
            L.append(f"| {r['object']}/{r['task']} | " + " | ".join(f"{c:.1f}" for c in cells) + " |")
        L.append("| **mean** | " + " | ".join(f"{c:.1f}" for c in means) + " |")
        L.append("")
    rnd = _find(rows, scorer="random")
    L += ["## Random-score baseline (same rankings, uniform random scores)", "",
          "| Object/Task | p_correct | 1st rank (fraction) | mAP |", "|---|---|---|---|"]
    for r in rnd:
        L.append(f"| {r['object']}/{r['task']} | {r['p_correct']['m_suit']:.1f} | {r['first_rank']['m_suit']:.2f} | {r['map']['m_suit']:.3f} |")
    if rnd:
        L.append(f"| **mean** | {np.mean([r['p_correct']['m_suit'] for r in rnd]):.1f} | "
                 f"{np.mean([r['first_rank']['m_suit'] for r in rnd]):.2f} | {np.mean([r['map']['m_suit'] for r in rnd]):.3f} |")
    L.append("")
    if antipodal:
        L += ["## Antipodal candidates ranked by m_suit (past the thesis; min-max, all demonstrations, symmetry)", "",
              "Candidates sampled on the isolated cloud of held-out scenes; a candidate is task-suitable if its contact "
              "point lies in the task's part box (1 cm margin).", "",
              "| Object/Task | scenes | candidates/scene | base rate in part | top-1 in part | top-3 precision |",
              "|---|---|---|---|---|---|"]
        for a in antipodal:
            L.append(f"| {a['object']}/{a['task']} | {a['scenes']} | {a['candidates']:.1f} | {100 * a['base_rate']:.1f}% | "
                     f"{100 * a['top1']:.1f}% | {100 * a['top3']:.1f}% |")
        L.append("")
    L += ["## Timing", "", "| stage | value |", "|---|---|"]
    for k, v in timing.items():
        L.append(f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |")
    Path(path).write_text("\n".join(L) + "\n")


# ---------------------------------------------------------------------------------------------


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", required=True, help="directory of object specs (*.yaml + meshes)")
    ap.add_argument("--out", required=True, help="output directory (tables.md, results.json)")
    ap.add_argument("--splits", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache", default="runs/grasp_metric_cache", help="cache of demonstrations and pair registrations")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--only", nargs="*", default=None, help="evaluate only these object names")
    ap.add_argument("--antipodal-scenes", type=int, default=1, help="held-out scenes per object/task for the antipodal check (0: skip)")
    ap.add_argument("--antipodal-candidates", type=int, default=10, help="antipodal candidates sampled per scene")
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                    help="override MetricParams fields, e.g. --set ransac_max_iterations=2000")
    args = ap.parse_args(argv)
    overrides = {}
    fields = {f.name: f.type for f in dataclasses.fields(gm.MetricParams)}
    for kv in args.set:
        k, _, v = kv.partition("=")
        if k not in fields:
            sys.exit(f"error: --set {kv}: unknown MetricParams field '{k}' (allowed: {', '.join(fields)})")
        overrides[k] = fields[k](v) if fields[k] in (int, float) else v
    try:
        specs = load_object_dir(args.objects)
    except SpecError as e:
        sys.exit(f"error: {e}")
    if args.only:
        specs = [s for s in specs if s.name in args.only]
    for s in specs:
        if len(s.tasks) < 2:
            sys.exit(f"error: object '{s.name}' has {len(s.tasks)} task(s); the evaluation needs >= 2")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cache = Path(args.cache)
    cfg = DemoConfig(seed=args.seed)
    params = gm.MetricParams(**{"seed": args.seed, **overrides})
    timing = {}
    t_all = time.perf_counter()

    # 1. demonstrations (recorded or from cache)
    t0 = time.perf_counter()
    demos = {}
    with tqdm(total=sum(cfg.grasps * len(s.tasks) for s in specs), desc="demonstrations", unit="grasp") as bar:
        for s in specs:
            for t in s.tasks:
                demos[s.name, t] = cached_demonstrations(s, t, cfg, cache / "demos", progress=bar)
    timing["demonstrations (record or load), s"] = time.perf_counter() - t0

    # 2. isolation + transformation of every grasp
    t0 = time.perf_counter()
    iso = {}
    n_iso, unscorable = 0, 0
    for s in tqdm(specs, desc="isolation", unit="object"):
        for t in s.tasks:
            d = demos[s.name, t]
            lst = []
            for c, X, p in zip(d.clouds, d.X_CG, d.p_C):
                try:
                    lst.append(gm.to_gripper_frame(gm.isolate_object(c, p, params), X, p))
                except gm.Unscorable as e:
                    lst.append(None)
                    unscorable += 1
                    tqdm.write(f"unscorable demonstration {s.name}/{t} #{len(lst) - 1}: {e}")
                n_iso += 1
            iso[s.name, t] = lst
    timing["isolation + transform per grasp, ms"] = 1000 * (time.perf_counter() - t0) / max(n_iso, 1)
    timing["unscorable grasps"] = unscorable

    # 3. pair registrations needed by the splits
    t0 = time.perf_counter()
    reg_cpu = 0.0
    n_pairs_total = 0
    all_rows, per_object_pairs = [], {}
    ex = ProcessPoolExecutor(args.workers) if args.workers > 1 else None
    for s in specs:
        tasks = list(s.tasks)
        gidx, clouds, k = {}, [], 0
        for t in tasks:
            gidx[t] = []
            for pts in iso[s.name, t]:
                gidx[t].append(k if pts is not None else None)
                clouds.append(pts)
                k += 1
        # drop unscorable grasps from the pools
        n_per_task = {}
        for t in tasks:
            gidx[t] = [g for g in gidx[t] if g is not None]
            n_per_task[t] = len(gidx[t])
            if n_per_task[t] < N_DEMOS + 2:
                sys.exit(f"error: {s.name}/{t}: only {n_per_task[t]} usable grasps (< {N_DEMOS + 2})")
            if n_per_task[t] < N_DEMOS + N_CANDS:
                tqdm.write(f"warning: {s.name}/{t}: {N_DEMOS + N_CANDS - n_per_task[t]} unscorable grasp(s); "
                           f"{n_per_task[t] - N_DEMOS} candidates per split")
        splits = make_splits(n_per_task, tasks, args.splits, args.seed)
        need = set()
        for sp in splits:
            dem = {t: [gidx[t][i] for i in sp[t][0]] for t in tasks}
            cands = [gidx[t][i] for t in tasks for i in sp[t][1]]
            for t in tasks:
                D = dem[t]
                need |= {(D[a], D[b]) for a in range(len(D)) for b in range(a + 1, len(D))}
                need |= {(c, d) for c in cands for d in D}
        keyh = hashlib.sha1(json.dumps({"demos": [_cache_key(s, t, cfg) for t in tasks], "params": asdict(params),
                                        "v": gm.PIPELINE_VERSION},
                                       sort_keys=True).encode()).hexdigest()[:16]
        pfile = cache / "pairs" / f"{s.name}_{keyh}.npz"
        pairs = {}
        if pfile.exists():
            z = np.load(pfile)
            pairs = {(int(i), int(j)): v for (i, j), v in zip(z["ij"], z["v"])}
        todo = sorted(need - set(pairs))
        if todo:
            chunk = 40
            jobs = []
            for a in range(0, len(todo), chunk):
                part = todo[a:a + chunk]
                idx = sorted({i for ij in part for i in ij})
                jobs.append((s.name, {i: clouds[i] for i in idx}, part, params))
            bar = tqdm(total=len(todo), desc=f"registrations {s.name}", unit="pair")
            results = ex.map(_worker_pairs, jobs) if ex else map(_worker_pairs, jobs)
            for part, vals, cpu in results:
                for ij, v in zip(part, vals):
                    pairs[tuple(ij)] = v
                reg_cpu += cpu
                n_pairs_total += len(part)
                bar.update(len(part))
            bar.close()
            pfile.parent.mkdir(parents=True, exist_ok=True)
            ij = np.array(sorted(pairs))
            np.savez(pfile, ij=ij, v=np.array([pairs[tuple(x)] for x in ij]))
        per_object_pairs[s.name] = (tasks, gidx, splits, pairs, clouds)
    if ex:
        ex.shutdown()
    timing["registrations computed (not cached)"] = n_pairs_total
    timing["registration per pair (RANSAC+ICP+CPD+metrics), ms CPU"] = 1000 * reg_cpu / max(n_pairs_total, 1)
    timing["registrations wall time, s"] = time.perf_counter() - t0

    # 4. rankings and classification from the pair matrices
    t0 = time.perf_counter()
    for name, (tasks, gidx, splits, pairs, _) in tqdm(per_object_pairs.items(), desc="scoring", unit="object"):
        all_rows += evaluate_object(name, tasks, gidx, splits, pairs, args.seed)
    timing["rankings + classification, s"] = time.perf_counter() - t0

    # 5. one candidate against 18 demonstrations, end to end (isolation, features, 18 registrations)
    s = specs[0]
    tasks, gidx, splits, pairs, clouds = per_object_pairs[s.name]
    t = tasks[0]
    d = demos[s.name, t]
    dem_idx = [gidx[t][i] for i in splits[0][t][0]]
    demo_prep = [gm.prepare_cloud(clouds[i], params) for i in dem_idx]
    ds = gm.DemoSet(t, demo_prep, gm.NormParams(0, 1, 0, 1), gm.NormParams(0, 1, 0, 1), gm.NormParams(0, 1, 0, 1))
    ci = int(splits[0][t][1][0])
    for workers in (1, 2):
        ts, cs = [], []
        for _ in range(3):
            t1, c1 = time.perf_counter(), time.process_time()
            prep = gm.process_grasp(d.clouds[ci], d.X_CG[ci], d.p_C[ci], params)
            gm.score_candidate(ds, prep, params, workers=workers)
            ts.append(time.perf_counter() - t1)
            cs.append(time.process_time() - c1)
        lab = f"{workers} thread{'s' if workers > 1 else ''}"
        timing[f"m_suit of one candidate vs 18 demos ({lab}), wall s"] = float(np.median(ts))
        if workers == 1:
            timing[f"m_suit of one candidate vs 18 demos ({lab}), CPU s"] = float(np.median(cs))

    # 6. antipodal candidates on held-out scenes, ranked by m_suit (min-max, all, symmetry)
    antipodal = []
    if args.antipodal_scenes > 0:
        t0 = time.perf_counter()
        antipodal = antipodal_check(specs, demos, per_object_pairs, params, args)
        timing["antipodal check, s"] = time.perf_counter() - t0
    timing["total, s"] = time.perf_counter() - t_all

    (out / "results.json").write_text(json.dumps({"rows": all_rows, "timing": timing, "antipodal": antipodal,
                                                  "config": {"demo": asdict(cfg), "metric": asdict(params),
                                                             "objects": str(args.objects), "splits": args.splits}},
                                                 indent=1))
    write_tables(all_rows, timing, antipodal, out / "tables.md")
    plot_rows(all_rows, out / "p_correct.png")
    print("\nper-stage timing:")
    for k, v in timing.items():
        print(f"  {k:60s} {v:.4g}" if isinstance(v, float) else f"  {k:60s} {v}")
    summary(all_rows)
    print(f"\nwrote {out / 'tables.md'} and {out / 'results.json'}")


def antipodal_check(specs, demos, per_object_pairs, params, args):
    out = []
    rng = np.random.default_rng(args.seed + 7)
    for s in tqdm(specs, desc="antipodal", unit="object"):
        tasks, gidx, splits, pairs, clouds = per_object_pairs[s.name]
        sp = splits[0]
        for t in tasks:
            dem = [gidx[t][i] for i in sp[t][0]]
            D = dem
            vals = np.array([pairs[(D[a], D[b])] for a in range(len(D)) for b in range(a + 1, len(D))])
            ds = gm.DemoSet(t, [gm.prepare_cloud(clouds[i], params) for i in dem], gm.NormParams.of(vals[:, 1]),
                            gm.NormParams.of(vals[:, 2]), gm.NormParams.of(vals[:, 3]))
            part = s.tasks[t].part
            top1, top3, base, ncand, nsc = [], [], [], [], 0
            # held-out scenes of this task (its part is visible there by construction)
            scenes = [(t, int(sp[t][1][k])) for k in range(args.antipodal_scenes)]
            for tt, i in scenes:
                d = demos[s.name, tt]
                try:
                    obj_C = gm.isolate_object(d.clouds[i], d.p_C[i], params)
                except gm.Unscorable:
                    continue
                cands = gm.sample_antipodal_grasps(obj_C, args.antipodal_candidates, rng)
                X_OC = np.linalg.inv(d.X_CO[i])
                sc, lab = [], []
                for X, p in cands:
                    try:
                        prep = gm.process_grasp(d.clouds[i], X, p, params)
                    except gm.Unscorable:
                        continue
                    g = gm.score_candidate(ds, prep, params, "minmax", None, True, workers=args.workers)
                    q = X_OC[:3, :3] @ p + X_OC[:3, 3]
                    lab.append(bool(np.all(np.abs(q - part.center) <= 0.5 * np.asarray(part.size) + 0.01)))
                    sc.append(g.m_suit)
                if not sc or not any(lab):
                    # no candidate landed on the part in this scene: nothing to pick, skip
                    base.append(0.0 if sc else np.nan)
                    continue
                o = np.argsort(sc)
                lab = np.array(lab)
                top1.append(float(lab[o[0]]))
                top3.append(float(lab[o[:3]].mean()))
                base.append(float(lab.mean()))
                ncand.append(len(sc))
                nsc += 1
            out.append({"object": s.name, "task": t, "scenes": nsc, "candidates": float(np.mean(ncand)) if ncand else 0.0,
                        "base_rate": float(np.nanmean(base)) if base else 0.0,
                        "top1": float(np.mean(top1)) if top1 else 0.0, "top3": float(np.mean(top3)) if top3 else 0.0})
    return out


def plot_rows(rows, path):
    """Bar chart of m_suit p_correct per object/task (min-max, all demonstrations)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    base = _find(rows, scorer="metric", normalization="minmax", subset="all", symmetry=False)
    sym = {(r["object"], r["task"]): r for r in _find(rows, scorer="metric", normalization="minmax", subset="all", symmetry=True)}
    rnd = {(r["object"], r["task"]): r for r in _find(rows, scorer="random")}
    names = [f"{r['object']}/{r['task']}" for r in base]
    x = np.arange(len(base))
    fig, ax = plt.subplots(figsize=(max(6, 0.7 * len(base)), 4))
    ax.bar(x - 0.27, [r["p_correct"]["m_suit"] for r in base], 0.27, label="m_suit (thesis)")
    ax.bar(x, [sym[(r["object"], r["task"])]["p_correct"]["m_suit"] for r in base], 0.27, label="m_suit + gripper symmetry")
    ax.bar(x + 0.27, [rnd[(r["object"], r["task"])]["p_correct"]["m_suit"] for r in base], 0.27, label="random scores")
    ax.axhline(95, color="k", lw=0.5, ls="--")
    ax.set_xticks(x, names, rotation=60, ha="right", fontsize=8)
    ax.set_ylabel("p_correct (%)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("Task-suitability ranking, min-max, all demonstrations")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def summary(rows):
    sel = _find(rows, scorer="metric", normalization="minmax", subset="all", symmetry=False)
    sel_s = _find(rows, scorer="metric", normalization="minmax", subset="all", symmetry=True)
    b50 = _find(rows, scorer="metric", normalization="minmax", subset="best50", symmetry=False)
    rnd = _find(rows, scorer="random")
    print("\nsummary (min-max, all demonstrations):")
    print(f"  m_suit p_correct mean {np.mean([r['p_correct']['m_suit'] for r in sel]):.1f}%, "
          f"min {np.min([r['p_correct']['m_suit'] for r in sel]):.1f}% ; with symmetry mean "
          f"{np.mean([r['p_correct']['m_suit'] for r in sel_s]):.1f}%, min {np.min([r['p_correct']['m_suit'] for r in sel_s]):.1f}%")
    print(f"  1st rank task-suitable in all splits: {sum(r['first_rank']['m_suit'] == 1.0 for r in sel)}/{len(sel)} rows")
    print(f"  c_correct m_suit best 50%: mean {np.mean([r['c_correct']['m_suit'] for r in b50]):.1f}%")
    print(f"  random baseline p_correct mean {np.mean([r['p_correct']['m_suit'] for r in rnd]):.1f}%")


if __name__ == "__main__":
    main()
