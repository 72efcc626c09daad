"""The grasp-metric experiment (thesis Chapter 4, Tables 4.2-4.5) in simulation, and past it; the
library behind scripts/evaluate_grasp_metric.py.

Per object and task: scripted demonstrations (diagrams/demo_scene.py, cached), random splits into
n_demos demonstrations and n_cands candidates. Each task ranks 2 n_cands candidates (its own and
as many of the object's other task(s)): p_correct, 1st rank, AP / Hit@1 for d_rot, d_cp and
m_suit, with min-max and z-score normalisation, all / best 50% / best 3 demonstrations by d_reg,
with and without gripper symmetry; task classification (c_correct); a random-score baseline for
both; and antipodal candidates sampled on the isolated cloud of held-out scenes, ranked by m_suit.

Every candidate-demonstration and demonstration-demonstration registration the splits need is
computed once per object (in worker processes when workers > 1) and cached on disk, keyed by the
demonstrations, the metric parameters and PIPELINE_VERSION.

Ground truth (the object pose X_CO of each shot, the task's part box) is used only to label the
antipodal candidates.
"""

import dataclasses
import hashlib
import json
import time
import typing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from pile_retrieval.diagrams.demo_scene import DemoConfig, cached_demonstrations, demo_cache_key
from pile_retrieval.models.files import written_whole
from pile_retrieval.models.household import ObjectSpec, load_object_dir
from pile_retrieval.systems import grasp_metric as gm
from pile_retrieval.systems import suitability
from pile_retrieval.systems.antipodal import sample_antipodal_grasps
from pile_retrieval.systems.checks import ConfigError, at_least, require
from pile_retrieval.systems.grasp_frames import to_gripper_frame

METRICS = ("d_rot", "d_cp", "m_suit")
# Columns of a pair's row in the pair matrices.
KEYS = gm.METRIC_KEYS
# Registrations per worker job.
PAIR_CHUNK = 40
# The part-box margin within which an antipodal candidate's contact counts as on the part, m.
PART_MARGIN = 0.01


class EvalError(ValueError):
    """Data the evaluation cannot use (an object with too few tasks or usable grasps)."""


@dataclass
class EvalConfig:
    # Directory of object specs (*.yaml + meshes) and the output directory.
    objects: str = "models/objects"
    out: str = "runs/grasp_metric"
    # Cache of demonstrations and pair registrations.
    cache: str = "runs/grasp_metric_cache"
    # Random splits per object, and the seed of the splits, the baseline and the metric.
    splits: int = 3
    seed: int = 0
    # Processes for the pair registrations (1: in this process) and threads for scoring.
    workers: int = 1
    # Evaluate only these object names (None: all).
    only: list = None
    # Demonstrations and candidates per task in a split (thesis: 18 and 12).
    n_demos: int = 18
    n_cands: int = 12
    # Held-out scenes per object/task for the antipodal check (0: skip) and candidates per scene.
    antipodal_scenes: int = 1
    antipodal_candidates: int = 10
    # Show progress bars.
    progress: bool = True
    demo: DemoConfig = field(default_factory=DemoConfig)
    metric: gm.MetricParams = field(default_factory=gm.MetricParams)


def check_eval_config(cfg: EvalConfig) -> None:
    """Raises ConfigError naming the first field the evaluation cannot use."""
    at_least(cfg, ("splits", "workers", "n_cands", "antipodal_candidates"), 1)
    at_least(cfg, ("n_demos",), 2)
    at_least(cfg, ("antipodal_scenes",), 0)
    for f in (
        "splits",
        "workers",
        "n_cands",
        "n_demos",
        "antipodal_scenes",
        "antipodal_candidates",
    ):
        require(isinstance(getattr(cfg, f), int), f, getattr(cfg, f), "an integer")
    require(
        cfg.antipodal_scenes <= cfg.n_cands,
        "antipodal_scenes",
        cfg.antipodal_scenes,
        f"at most n_cands ({cfg.n_cands}): the scenes are held-out candidates",
    )
    need = cfg.n_demos + cfg.n_cands
    require(
        cfg.demo.grasps >= need,
        "demo.grasps",
        cfg.demo.grasps,
        f"at least n_demos + n_cands = {need}",
    )
    try:
        gm.check_metric_params(cfg.metric)
    except ConfigError as e:
        raise e.within("metric") from None


def metric_params_with(overrides, base: gm.MetricParams) -> gm.MetricParams:
    """`base` with FIELD=VALUE overrides (strings; FIELD a dotted path into nested dataclasses,
    e.g. registration.preprocess.voxel); raises ConfigError (field 'metric.FIELD') on an unknown
    field or a value of the wrong type."""
    out = base
    for kv in overrides:
        k, sep, v = kv.partition("=")
        if not sep:
            raise ConfigError("metric", f"override {kv!r} has no '=': expected FIELD=VALUE")
        out = _replaced(out, k.split("."), v, f"metric.{k}")
    return out


def _leaf_paths(tp) -> list:
    """The dotted paths of the non-dataclass fields of the dataclass type `tp`."""
    hints = typing.get_type_hints(tp)
    return [
        f"{f.name}.{sub}" if sub else f.name
        for f in dataclasses.fields(tp)
        for sub in (_leaf_paths(hints[f.name]) if dataclasses.is_dataclass(hints[f.name]) else [""])
    ]


def _replaced(obj, path: list, value: str, where: str):
    """A copy of the dataclass `obj` with the field at `path` set from the string `value`."""
    types = typing.get_type_hints(type(obj))
    name = path[0]
    if name not in types or (len(path) > 1) != dataclasses.is_dataclass(types[name]):
        raise ConfigError(
            where,
            f"is not a MetricParams field (allowed: {', '.join(_leaf_paths(gm.MetricParams))})",
        )
    if len(path) > 1:
        return dataclasses.replace(
            obj, **{name: _replaced(getattr(obj, name), path[1:], value, where)}
        )
    tp = types[name]
    try:
        return dataclasses.replace(obj, **{name: tp(value)})
    except ValueError:
        kind = {int: "an integer", float: "a number"}.get(tp, tp.__name__)
        raise ConfigError(where, f"is {value!r}; allowed: {kind}") from None


def subsets(n_demos: int) -> dict:
    """Demonstration subsets by d_reg: all, the best half, the best 3 (Sec. 4.1.2)."""
    return {"all": None, "best50": max(1, n_demos // 2), "best3": min(3, n_demos)}


# ---------------------------------------------------------------------------------------------
# Demonstrations, isolation and the grasp pools.


def load_specs(objects, only=None) -> list:
    """Specs of the objects directory (SpecError if unusable), restricted to `only`."""
    specs = load_object_dir(objects)
    if only:
        names = [s.name for s in specs]
        for n in only:
            require(n in names, "only", n, f"object names in {objects}: {', '.join(names)}")
        specs = [s for s in specs if s.name in only]
    for s in specs:
        if len(s.tasks) < 2:
            raise EvalError(
                f"object '{s.name}' has {len(s.tasks)} task(s); the evaluation needs >= 2"
            )
    return specs


def record_all(specs, demo: DemoConfig, cache_dir, progress=True) -> dict:
    """(object, task) -> Demonstrations, recorded or loaded from cache_dir."""
    demos = {}
    total = sum(demo.grasps * len(s.tasks) for s in specs)
    with tqdm(total=total, desc="demonstrations", unit="grasp", disable=not progress) as bar:
        for s in specs:
            for t in s.tasks:
                demos[s.name, t] = cached_demonstrations(s, t, demo, cache_dir, progress=bar)
    return demos


def isolate_all(specs, demos, params: gm.MetricParams, progress=True):
    """(object, task) -> list of normalised gripper-frame clouds (None: unscorable), and the
    number of grasps processed."""
    iso, n = {}, 0
    for s in tqdm(specs, desc="isolation", unit="object", disable=not progress):
        for t in s.tasks:
            d = demos[s.name, t]
            lst = []
            for k, (c, X, p) in enumerate(zip(d.clouds, d.X_CG, d.p_C)):
                try:
                    lst.append(to_gripper_frame(gm.isolate_object(c, p, params), X, p))
                except gm.Unscorable as e:
                    lst.append(None)
                    tqdm.write(f"unscorable demonstration {s.name}/{t} #{k}: {e}")
                n += 1
            iso[s.name, t] = lst
    return iso, n


@dataclass
class ObjectPool:
    """One object's grasps, numbered globally task after task: clouds[g] is grasp g's normalised
    cloud (None: unscorable), gidx[task] the global indices of the task's usable grasps, and
    first[task] the global index of the task's first recorded grasp."""

    name: str
    tasks: list
    gidx: dict
    clouds: list
    first: dict
    splits: list = None
    pairs: dict = None


def grasp_pool(spec: ObjectSpec, iso, n_demos, n_cands) -> ObjectPool:
    """The object's usable grasps; EvalError if a task has fewer than n_demos + 2."""
    tasks, gidx, clouds, first = list(spec.tasks), {}, [], {}
    for t in tasks:
        gidx[t], first[t] = [], len(clouds)
        for pts in iso[spec.name, t]:
            if pts is not None:
                gidx[t].append(len(clouds))
            clouds.append(pts)
        n = len(gidx[t])
        if n < n_demos + 2:
            raise EvalError(f"{spec.name}/{t}: only {n} usable grasps (< {n_demos + 2})")
        if n < n_demos + n_cands:
            tqdm.write(
                f"warning: {spec.name}/{t}: {n_demos + n_cands - n} unscorable grasp(s); "
                f"{n - n_demos} candidates per split"
            )
    return ObjectPool(spec.name, tasks, gidx, clouds, first)


def recorded_index(pool: ObjectPool, task, i) -> int:
    """Index into the task's Demonstrations of its i-th usable grasp."""
    return pool.gidx[task][int(i)] - pool.first[task]


def make_splits(n_per_task, tasks, n_splits, seed, n_demos, n_cands):
    """splits[s][task] = (demo indices, candidate indices) into that task's usable grasps."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_splits):
        sp = {}
        for t in tasks:
            perm = rng.permutation(n_per_task[t])
            # fewer candidates only if some grasps were unscorable
            nc = min(n_cands, n_per_task[t] - n_demos)
            sp[t] = (np.sort(perm[:n_demos]), np.sort(perm[n_demos : n_demos + nc]))
        out.append(sp)
    return out


def negatives(task, tasks, split, n_cands):
    """n_cands candidates of the object's other task(s) (evenly from each), as (task, index)."""
    others = [t for t in tasks if t != task]
    per = [
        n_cands // len(others) + (1 if k < n_cands % len(others) else 0) for k in range(len(others))
    ]
    return [(t, i) for t, n in zip(others, per) for i in split[t][1][:n]]


def split_grasps(pool: ObjectPool, split):
    """(demonstrations, candidates) of a split: task -> global grasp indices."""
    dem = {t: [pool.gidx[t][i] for i in split[t][0]] for t in pool.tasks}
    cands = {t: [pool.gidx[t][i] for i in split[t][1]] for t in pool.tasks}
    return dem, cands


def demo_pairs(D):
    return [(D[a], D[b]) for a in range(len(D)) for b in range(a + 1, len(D))]


def needed_pairs(pool: ObjectPool) -> set:
    """Every registration the splits need: demonstration pairs of each task, and every candidate
    against every task's demonstrations."""
    need = set()
    for sp in pool.splits:
        dem, cands = split_grasps(pool, sp)
        all_cands = [c for t in pool.tasks for c in cands[t]]
        for t in pool.tasks:
            need |= set(demo_pairs(dem[t]))
            need |= {(c, d) for c in all_cands for d in dem[t]}
    return need


# ---------------------------------------------------------------------------------------------
# Pair registrations (cached, in worker processes).

_PREPARED = {}  # in each worker: pair-cache key -> {grasp index: PreparedCloud}


def _register_job(args):
    key, clouds, pairs, params = args
    if key not in _PREPARED:
        _PREPARED.clear()
        _PREPARED[key] = {}
    cache = _PREPARED[key]
    for i, pts in clouds.items():
        if i not in cache:
            cache[i] = gm.prepare_cloud(pts, params)
    out = np.zeros((len(pairs), len(KEYS)))
    t0 = time.process_time()
    for k, (i, j) in enumerate(pairs):
        pm = gm.register(cache[i], cache[j], params)
        out[k] = [getattr(pm, f) for f in KEYS]
    return pairs, out, time.process_time() - t0


def pair_cache_key(spec: ObjectSpec, demo: DemoConfig, params: gm.MetricParams) -> str:
    keys = [demo_cache_key(spec, t, demo) for t in spec.tasks]
    text = json.dumps(
        {"demos": keys, "params": asdict(params), "v": gm.PIPELINE_VERSION}, sort_keys=True
    )
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def register_pairs(pool: ObjectPool, key, params, pfile, executor=None, progress=True):
    """Fills pool.pairs[(i, j)] = row of KEYS from pfile and new registrations (saved back).
    Returns (registrations computed, their CPU seconds)."""
    pairs = {}
    if pfile.exists():
        with np.load(pfile) as z:
            pairs = {(int(i), int(j)): v for (i, j), v in zip(z["ij"], z["v"])}
    todo = sorted(needed_pairs(pool) - set(pairs))
    cpu = 0.0
    if todo:
        jobs = []
        for a in range(0, len(todo), PAIR_CHUNK):
            part = todo[a : a + PAIR_CHUNK]
            idx = sorted({i for ij in part for i in ij})
            jobs.append((key, {i: pool.clouds[i] for i in idx}, part, params))
        results = executor.map(_register_job, jobs) if executor else map(_register_job, jobs)
        with tqdm(
            total=len(todo), desc=f"registrations {pool.name}", unit="pair", disable=not progress
        ) as bar:
            for part, vals, c in results:
                pairs.update({tuple(ij): v for ij, v in zip(part, vals)})
                cpu += c
                bar.update(len(part))
        pfile.parent.mkdir(parents=True, exist_ok=True)
        ij = np.array(sorted(pairs))
        with written_whole(pfile, ".npz") as tmp:
            np.savez(tmp, ij=ij, v=np.array([pairs[tuple(x)] for x in ij]))
    pool.pairs = pairs
    return len(todo), cpu


# ---------------------------------------------------------------------------------------------
# Scores from the pair matrices.


def average_precision(scores, labels):
    order = np.argsort(scores, kind="stable")
    lab = np.asarray(labels)[order]
    hits = np.cumsum(lab)
    prec = hits / np.arange(1, len(lab) + 1)
    return float(np.sum(prec * lab) / max(lab.sum(), 1))


def rank_stats(scores, labels):
    """p_correct (% of the top-n that are positives, n the number of positives), whether the
    top-ranked one is a positive, and the average precision. Lower score = better."""
    scores = np.asarray(scores, float)
    labels = np.asarray(labels, bool)
    order = np.argsort(scores, kind="stable")
    n = int(labels.sum())
    return {
        "p_correct": 100.0 * labels[order[:n]].mean(),
        "first": bool(labels[order[0]]),
        "ap": average_precision(scores, labels),
    }


def norm_params(pairs, D) -> dict:
    """Normalisation parameters of a demonstration set (global indices D) from its pairs."""
    vals = np.array([pairs[ij] for ij in demo_pairs(D)])
    return {
        k: suitability.NormParams.of(vals[:, KEYS.index(k)]) for k in ("d_rot", "d_rot_sym", "d_cp")
    }


def candidate_metrics(pairs, cand, demos, norm, rot_key, normalization, k):
    """(m_suit, d_rot*, d_cp*) of candidate `cand` (global index) against demo indices."""
    v = np.array([pairs[(cand, d)] for d in demos])
    rot = v[:, KEYS.index(rot_key)]
    m, r, c, _ = suitability.m_suit(
        rot,
        v[:, KEYS.index("d_cp")],
        v[:, KEYS.index("d_reg")],
        norm[rot_key],
        norm["d_cp"],
        normalization,
        k,
    )
    return {"m_suit": m, "d_rot": r, "d_cp": c}


def split_scores(pool: ObjectPool, split, n_demos, n_cands):
    """One split: (task, normalization, subset, symmetry) -> (rank stats per metric,
    c_correct per metric)."""
    dem, cands = split_grasps(pool, split)
    norm = {t: norm_params(pool.pairs, dem[t]) for t in pool.tasks}
    out = {}
    for t in pool.tasks:
        ranked = cands[t] + [pool.gidx[tt][i] for tt, i in negatives(t, pool.tasks, split, n_cands)]
        labels = [True] * len(cands[t]) + [False] * (len(ranked) - len(cands[t]))
        for normalization in suitability.NORMALIZATIONS:
            for sub, k in subsets(n_demos).items():
                for sym in (False, True):
                    rk = suitability.rot_key(sym)

                    def score(c, task, rk=rk, normalization=normalization, k=k):
                        return candidate_metrics(
                            pool.pairs, c, dem[task], norm[task], rk, normalization, k
                        )

                    ms = [score(c, t) for c in ranked]
                    st = {m: rank_stats([x[m] for x in ms], labels) for m in METRICS}
                    # classification of the task's own candidates: lowest score over the tasks
                    per = [{tt: score(c, tt) for tt in pool.tasks} for c in cands[t]]
                    cc = {
                        m: 100.0
                        * np.mean([min(pool.tasks, key=lambda tt: p[tt][m]) == t for p in per])
                        for m in METRICS
                    }
                    out[t, normalization, sub, sym] = (st, cc)
    return out


def random_split_scores(pool: ObjectPool, split, n_cands, rng_rank, rng_class):
    """The random-score baseline of one split: task -> (rank stats, c_correct): uniform random
    scores rank the same candidates, and classify each own candidate by the lowest of one random
    score per task."""
    _, cands = split_grasps(pool, split)
    out = {}
    for t in pool.tasks:
        n_neg = len(negatives(t, pool.tasks, split, n_cands))
        labels = [True] * len(cands[t]) + [False] * n_neg
        st = rank_stats(rng_rank.random(len(labels)), labels)
        picks = [pool.tasks[int(np.argmin(rng_class.random(len(pool.tasks))))] for _ in cands[t]]
        out[t] = (st, 100.0 * np.mean([p == t for p in picks]))
    return out


def _row(obj, task, normalization, subset, symmetry, scorer, st, cc):
    """A result row from per-split rank stats st[s][metric] and c_correct cc[s][metric]."""
    mean = lambda key: {m: float(np.mean([s[m][key] for s in st])) for m in METRICS}  # noqa: E731
    first = mean("first")
    return {
        "object": obj,
        "task": task,
        "normalization": normalization,
        "subset": subset,
        "symmetry": symmetry,
        "scorer": scorer,
        "p_correct": mean("p_correct"),
        "first_rank": first,
        "c_correct": {m: float(np.mean([c[m] for c in cc])) for m in METRICS},
        "map": mean("ap"),
        "hit1": dict(first),
    }


def evaluate_object(pool: ObjectPool, n_demos, n_cands, seed):
    """Rows of one object: the metric's (per normalization, subset, symmetry) and the random
    baseline's, each averaged over the splits."""
    acc, rnd = {}, {t: ([], []) for t in pool.tasks}
    rng_rank, rng_class = np.random.default_rng(seed), np.random.default_rng([seed, 1])
    for split in pool.splits:
        for key, (st, cc) in split_scores(pool, split, n_demos, n_cands).items():
            a = acc.setdefault(key, ([], []))
            a[0].append(st)
            a[1].append(cc)
        for t, (st, cc) in random_split_scores(pool, split, n_cands, rng_rank, rng_class).items():
            rnd[t][0].append({m: st for m in METRICS})
            rnd[t][1].append({m: cc for m in METRICS})
    rows = [
        _row(pool.name, t, n, sub, sym, "metric", st, cc)
        for (t, n, sub, sym), (st, cc) in acc.items()
    ]
    rows += [
        _row(pool.name, t, "none", "all", False, "random", st, cc) for t, (st, cc) in rnd.items()
    ]
    return rows


def find_rows(rows, **kw):
    return [r for r in rows if all(r.get(k) == v for k, v in kw.items())]


# ---------------------------------------------------------------------------------------------
# Timing of the online use, and the antipodal check.


def time_one_candidate(pool: ObjectPool, demos, params, repeats=3) -> dict:
    """Wall (and CPU) seconds to score one candidate end to end (isolation, features, one
    registration per demonstration) against the first split's demonstrations of the first task."""
    t = pool.tasks[0]
    d = demos[pool.name, t]
    split = pool.splits[0]
    dem = [pool.gidx[t][i] for i in split[t][0]]
    unit = suitability.NormParams(0, 1, 0, 1)
    ds = gm.DemoSet(t, [gm.prepare_cloud(pool.clouds[i], params) for i in dem], unit, unit, unit)
    ci = recorded_index(pool, t, split[t][1][0])
    timing = {}
    for workers in (1, 2):
        ts, cs = [], []
        for _ in range(repeats):
            t1, c1 = time.perf_counter(), time.process_time()
            prep = gm.process_grasp(d.clouds[ci], d.X_CG[ci], d.p_C[ci], params)
            gm.score_candidate(ds, prep, params, workers=workers)
            ts.append(time.perf_counter() - t1)
            cs.append(time.process_time() - c1)
        lab = (
            f"m_suit of one candidate vs {len(dem)} demos "
            f"({workers} thread{'s' if workers > 1 else ''})"
        )
        timing[f"{lab}, wall s"] = float(np.median(ts))
        if workers == 1:
            timing[f"{lab}, CPU s"] = float(np.median(cs))
    return timing


def demo_set_of_split(pool: ObjectPool, task, split, params) -> gm.DemoSet:
    """The task's demonstrations of a split, prepared, with their normalisation parameters."""
    dem = [pool.gidx[task][i] for i in split[task][0]]
    norm = norm_params(pool.pairs, dem)
    return gm.DemoSet(
        task,
        [gm.prepare_cloud(pool.clouds[i], params) for i in dem],
        norm["d_rot"],
        norm["d_rot_sym"],
        norm["d_cp"],
    )


def antipodal_scene(d, i, ds: gm.DemoSet, part, cfg: EvalConfig, rng):
    """Antipodal candidates on shot i of `d`, scored by m_suit (min-max, all demonstrations,
    symmetry): (scores, on-part labels), or None if the shot's object cannot be isolated."""
    params = cfg.metric
    try:
        obj_C = gm.isolate_object(d.clouds[i], d.p_C[i], params)
    except gm.Unscorable:
        return None
    cands = sample_antipodal_grasps(obj_C, cfg.antipodal_candidates, rng, cfg.demo.gripper)
    X_OC = np.linalg.inv(d.X_CO[i])
    half = 0.5 * np.asarray(part.size) + PART_MARGIN
    scores, labels = [], []
    for X, p in cands:
        try:
            prep = gm.process_grasp(d.clouds[i], X, p, params)
        except gm.Unscorable:
            continue
        g = gm.score_candidate(ds, prep, params, "minmax", None, True, workers=cfg.workers)
        q = X_OC[:3, :3] @ p + X_OC[:3, 3]
        labels.append(bool(np.all(np.abs(q - part.center) <= half)))
        scores.append(g.m_suit)
    return scores, labels


def antipodal_check(specs, demos, pools, cfg: EvalConfig):
    """Per object/task: how often the m_suit-best antipodal candidate of a held-out scene of the
    task (first split) has its contact on the task's part, against the base rate."""
    out = []
    rng = np.random.default_rng(cfg.seed + 7)
    for s in tqdm(specs, desc="antipodal", unit="object", disable=not cfg.progress):
        pool = pools[s.name]
        sp = pool.splits[0]
        for t in pool.tasks:
            ds = demo_set_of_split(pool, t, sp, cfg.metric)
            top1, top3, base, ncand = [], [], [], []
            for k in range(min(cfg.antipodal_scenes, len(sp[t][1]))):
                res = antipodal_scene(
                    demos[s.name, t],
                    recorded_index(pool, t, sp[t][1][k]),
                    ds,
                    s.tasks[t].part,
                    cfg,
                    rng,
                )
                if res is None:
                    continue
                sc, lab = res
                if not sc or not any(lab):
                    # no candidate landed on the part in this scene: nothing to pick, skip
                    base.append(0.0 if sc else np.nan)
                    continue
                o, lab = np.argsort(sc), np.array(lab)
                top1.append(float(lab[o[0]]))
                top3.append(float(lab[o[:3]].mean()))
                base.append(float(lab.mean()))
                ncand.append(len(sc))
            mean = lambda v: float(np.nanmean(v)) if v and not np.all(np.isnan(v)) else 0.0  # noqa: E731
            out.append(
                {
                    "object": s.name,
                    "task": t,
                    "scenes": len(top1),
                    "candidates": mean(ncand),
                    "base_rate": mean(base),
                    "top1": mean(top1),
                    "top3": mean(top3),
                }
            )
    return out


# ---------------------------------------------------------------------------------------------
# Tables, plot, summary.

SUBSET_NAMES = {
    "all": "all demonstrations",
    "best50": "best 50% of demonstrations (by d_reg)",
    "best3": "best 3 demonstrations (by d_reg)",
}
NORM_NAMES = {"minmax": "min-max", "zscore": "z-score"}


def _tick(x):
    """✓ if the top-ranked candidate is task-suitable in every split, ✗ in none, else the
    fraction."""
    return "✓" if x >= 1.0 - 1e-9 else ("✗" if x <= 1e-9 else f"{x:.2f}")


def ranking_table(rows, sub, norm, sym) -> list:
    sel = find_rows(rows, scorer="metric", normalization=norm, subset=sub, symmetry=sym)
    head = f"## Ranking: {SUBSET_NAMES[sub]}, {NORM_NAMES[norm]} normalisation"
    if sym:
        head += ", gripper symmetry in d_rot (past the thesis)"
    L = [
        head,
        "",
        "| Object/Task | p_correct d_rot | d_cp | m_suit | 1st rank d_rot | d_cp | m_suit "
        "| mAP m_suit | Hit@1 m_suit |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sel:
        p, f = r["p_correct"], r["first_rank"]
        L.append(
            f"| {r['object']}/{r['task']} | {p['d_rot']:.1f} | {p['d_cp']:.1f} | "
            f"{p['m_suit']:.1f} | "
            f"{_tick(f['d_rot'])} | {_tick(f['d_cp'])} | {_tick(f['m_suit'])} | "
            f"{r['map']['m_suit']:.3f} | {r['hit1']['m_suit']:.2f} |"
        )
    if sel:
        mean = lambda key, m: np.mean([r[key][m] for r in sel])  # noqa: E731
        L.append(
            f"| **mean** | {mean('p_correct', 'd_rot'):.1f} | {mean('p_correct', 'd_cp'):.1f} | "
            f"{mean('p_correct', 'm_suit'):.1f} | {mean('first_rank', 'd_rot'):.2f} | "
            f"{mean('first_rank', 'd_cp'):.2f} | {mean('first_rank', 'm_suit'):.2f} | "
            f"{mean('map', 'm_suit'):.3f} | {mean('hit1', 'm_suit'):.2f} |"
        )
    return L + [""]


def classification_table(rows, sym) -> list:
    L = [
        "## Task classification c_correct (%), min-max"
        + (", gripper symmetry" if sym else "")
        + " (Table 4.5)",
        "",
        "| Object/Task | all: d_rot | d_cp | m_suit | best 50%: d_rot | d_cp | m_suit "
        "| best 3: d_rot | d_cp | m_suit |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    base = find_rows(rows, scorer="metric", normalization="minmax", subset="all", symmetry=sym)
    means = np.zeros(3 * len(SUBSET_NAMES))
    for r in base:
        cells = []
        for sub in SUBSET_NAMES:
            rr = find_rows(
                rows,
                scorer="metric",
                normalization="minmax",
                subset=sub,
                symmetry=sym,
                object=r["object"],
                task=r["task"],
            )[0]
            cells += [rr["c_correct"][m] for m in METRICS]
        means += np.array(cells) / len(base)
        L.append(f"| {r['object']}/{r['task']} | " + " | ".join(f"{c:.1f}" for c in cells) + " |")
    L.append("| **mean** | " + " | ".join(f"{c:.1f}" for c in means) + " |")
    return L + [""]


def random_table(rows) -> list:
    rnd = find_rows(rows, scorer="random")
    L = [
        "## Random-score baseline (same rankings and classifications, uniform random scores)",
        "",
        "| Object/Task | p_correct | 1st rank (fraction) | mAP | c_correct |",
        "|---|---|---|---|---|",
    ]
    for r in rnd:
        L.append(
            f"| {r['object']}/{r['task']} | {r['p_correct']['m_suit']:.1f} | "
            f"{r['first_rank']['m_suit']:.2f} | {r['map']['m_suit']:.3f} | "
            f"{r['c_correct']['m_suit']:.1f} |"
        )
    if rnd:
        mean = lambda key: np.mean([r[key]["m_suit"] for r in rnd])  # noqa: E731
        L.append(
            f"| **mean** | {mean('p_correct'):.1f} | {mean('first_rank'):.2f} | "
            f"{mean('map'):.3f} | {mean('c_correct'):.1f} |"
        )
    return L + [""]


def antipodal_table(antipodal) -> list:
    if not antipodal:
        return []
    L = [
        "## Antipodal candidates ranked by m_suit (past the thesis; min-max, all demonstrations, "
        "symmetry)",
        "",
        "Candidates sampled on the isolated cloud of held-out scenes; a candidate is task-suitable "
        f"if its contact point lies in the task's part box ({100 * PART_MARGIN:.0f} cm margin).",
        "",
        "| Object/Task | scenes | candidates/scene | base rate in part | top-1 in part "
        "| top-3 precision |",
        "|---|---|---|---|---|---|",
    ]
    for a in antipodal:
        L.append(
            f"| {a['object']}/{a['task']} | {a['scenes']} | {a['candidates']:.1f} | "
            f"{100 * a['base_rate']:.1f}% | {100 * a['top1']:.1f}% | {100 * a['top3']:.1f}% |"
        )
    return L + [""]


def write_tables(rows, timing, antipodal, path, n_demos, n_cands):
    L = [
        "# Task-oriented grasp metric: simulated reproduction of thesis Tables 4.2-4.5",
        "",
        f"Rankings of {2 * n_cands} candidates per object/task ({n_cands} of the task, "
        f"{n_cands} of the other task(s)), {n_demos} demonstrations, averaged over the random "
        "splits. 1st rank: ✓ if the top-ranked candidate is task-suitable in every split (else "
        "the fraction of splits).",
        "",
    ]
    for sub in SUBSET_NAMES:
        for norm in suitability.NORMALIZATIONS:
            L += ranking_table(rows, sub, norm, False)
    for sub in SUBSET_NAMES:
        L += ranking_table(rows, sub, "minmax", True)
    L += classification_table(rows, False) + classification_table(rows, True)
    L += random_table(rows) + antipodal_table(antipodal)
    L += ["## Timing", "", "| stage | value |", "|---|---|"]
    L += [
        f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |"
        for k, v in timing.items()
    ]
    Path(path).write_text("\n".join(L) + "\n")


def plot_rows(rows, path):
    """Bar chart of m_suit p_correct per object/task (min-max, all demonstrations)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base = find_rows(rows, scorer="metric", normalization="minmax", subset="all", symmetry=False)
    key = lambda r: (r["object"], r["task"])  # noqa: E731
    sym = {
        key(r): r
        for r in find_rows(
            rows, scorer="metric", normalization="minmax", subset="all", symmetry=True
        )
    }
    rnd = {key(r): r for r in find_rows(rows, scorer="random")}
    x = np.arange(len(base))
    fig, ax = plt.subplots(figsize=(max(6, 0.7 * len(base)), 4))
    ax.bar(x - 0.27, [r["p_correct"]["m_suit"] for r in base], 0.27, label="m_suit (thesis)")
    ax.bar(
        x,
        [sym[key(r)]["p_correct"]["m_suit"] for r in base],
        0.27,
        label="m_suit + gripper symmetry",
    )
    ax.bar(
        x + 0.27, [rnd[key(r)]["p_correct"]["m_suit"] for r in base], 0.27, label="random scores"
    )
    ax.axhline(95, color="k", lw=0.5, ls="--")
    ax.set_xticks(
        x, [f"{r['object']}/{r['task']}" for r in base], rotation=60, ha="right", fontsize=8
    )
    ax.set_ylabel("p_correct (%)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("Task-suitability ranking, min-max, all demonstrations")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def summary_lines(rows) -> list:
    """The headline numbers (min-max, all demonstrations unless said otherwise)."""
    sel = find_rows(rows, scorer="metric", normalization="minmax", subset="all", symmetry=False)
    sel_s = find_rows(rows, scorer="metric", normalization="minmax", subset="all", symmetry=True)
    b50 = find_rows(rows, scorer="metric", normalization="minmax", subset="best50", symmetry=False)
    rnd = find_rows(rows, scorer="random")
    vals = lambda rs, key: [r[key]["m_suit"] for r in rs]  # noqa: E731
    return [
        "summary (min-max, all demonstrations):",
        f"  m_suit p_correct mean {np.mean(vals(sel, 'p_correct')):.1f}%, min "
        f"{np.min(vals(sel, 'p_correct')):.1f}% ; with symmetry mean "
        f"{np.mean(vals(sel_s, 'p_correct')):.1f}%, "
        f"min {np.min(vals(sel_s, 'p_correct')):.1f}%",
        "  1st rank task-suitable in all splits: "
        f"{sum(v == 1.0 for v in vals(sel, 'first_rank'))}/{len(sel)} rows",
        f"  c_correct m_suit best 50%: mean {np.mean(vals(b50, 'c_correct')):.1f}%",
        f"  random baseline p_correct mean {np.mean(vals(rnd, 'p_correct')):.1f}%, "
        f"c_correct mean {np.mean(vals(rnd, 'c_correct')):.1f}%",
    ]


def timing_lines(timing) -> list:
    return ["per-stage timing:"] + [
        f"  {k:60s} {v:.4g}" if isinstance(v, float) else f"  {k:60s} {v}"
        for k, v in timing.items()
    ]


# ---------------------------------------------------------------------------------------------
# The whole run.


def build_pools(specs, iso, cfg: EvalConfig, timing) -> dict:
    """name -> ObjectPool with its splits and every pair registration they need."""
    pools, n_new, cpu, t0 = {}, 0, 0.0, time.perf_counter()
    ex = ProcessPoolExecutor(cfg.workers) if cfg.workers > 1 else None
    try:
        for s in specs:
            pool = grasp_pool(s, iso, cfg.n_demos, cfg.n_cands)
            n_per_task = {t: len(pool.gidx[t]) for t in pool.tasks}
            pool.splits = make_splits(
                n_per_task, pool.tasks, cfg.splits, cfg.seed, cfg.n_demos, cfg.n_cands
            )
            key = pair_cache_key(s, cfg.demo, cfg.metric)
            pfile = Path(cfg.cache) / "pairs" / f"{s.name}_{key}.npz"
            n, c = register_pairs(pool, key, cfg.metric, pfile, ex, cfg.progress)
            n_new, cpu = n_new + n, cpu + c
            pools[s.name] = pool
    finally:
        if ex:
            ex.shutdown()
    timing["registrations computed (not cached)"] = n_new
    timing["registration per pair (RANSAC+ICP+CPD+metrics), ms CPU"] = 1000 * cpu / max(n_new, 1)
    timing["registrations wall time, s"] = time.perf_counter() - t0
    return pools


def run(cfg: EvalConfig) -> dict:
    """The whole experiment; writes OUT/results.json, OUT/tables.md and OUT/p_correct.png and
    returns the results (rows, timing, antipodal, config). Raises ConfigError, SpecError or
    EvalError on input it cannot use, before any heavy work where it can."""
    check_eval_config(cfg)
    specs = load_specs(cfg.objects, cfg.only)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    timing, t_all = {}, time.perf_counter()
    t0 = time.perf_counter()
    demos = record_all(specs, cfg.demo, Path(cfg.cache) / "demos", cfg.progress)
    timing["demonstrations (record or load), s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    iso, n_iso = isolate_all(specs, demos, cfg.metric, cfg.progress)
    timing["isolation + transform per grasp, ms"] = (
        1000 * (time.perf_counter() - t0) / max(n_iso, 1)
    )
    timing["unscorable grasps"] = sum(v is None for lst in iso.values() for v in lst)
    pools = build_pools(specs, iso, cfg, timing)
    t0 = time.perf_counter()
    rows = []
    for pool in tqdm(pools.values(), desc="scoring", unit="object", disable=not cfg.progress):
        rows += evaluate_object(pool, cfg.n_demos, cfg.n_cands, cfg.seed)
    timing["rankings + classification, s"] = time.perf_counter() - t0
    timing.update(time_one_candidate(pools[specs[0].name], demos, cfg.metric))
    antipodal = []
    if cfg.antipodal_scenes > 0:
        t0 = time.perf_counter()
        antipodal = antipodal_check(specs, demos, pools, cfg)
        timing["antipodal check, s"] = time.perf_counter() - t0
    timing["total, s"] = time.perf_counter() - t_all
    config = {
        "demo": asdict(cfg.demo),
        "metric": asdict(cfg.metric),
        "objects": str(cfg.objects),
        "splits": cfg.splits,
        "n_demos": cfg.n_demos,
        "n_cands": cfg.n_cands,
    }
    results = {"rows": rows, "timing": timing, "antipodal": antipodal, "config": config}
    (out / "results.json").write_text(json.dumps(results, indent=1))
    write_tables(rows, timing, antipodal, out / "tables.md", cfg.n_demos, cfg.n_cands)
    plot_rows(rows, out / "p_correct.png")
    return results
