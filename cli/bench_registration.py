"""Times the registration: one modified TPS-RPM on ~200 boundary points at Table I's anneal
rate (0.98), for the default start temperature and Table I's (and the paper's held targets
y_a = c - lambda3 n_hat, occluded_target="occluder"), and the whole Algorithm 3
(rigid stage included). Prints a table of medians.

    .venv/bin/python scripts/bench_registration.py [--repeats N] [--points N]
"""

import os
import time

import numpy as np

from pile_retrieval.cli.args import OneLineParser, integer
from pile_retrieval.systems.geometry2d import apply_xy, h2
from pile_retrieval.systems.registration import register_target
from pile_retrieval.systems.registration_config import TABLE_I_T0, RegistrationConfig
from pile_retrieval.systems.segmentation_types import Region
from pile_retrieval.systems.templates import template_from_size
from pile_retrieval.systems.tps_rpm import OccluderField, occluder_normals, tps_rpm


def problem(n_points: int, seed: int = 0):
    """A template outline of ~n_points, its bent and shifted copy with 40 % of it under an
    occluder (the fixed set is the visible ~60 % of it), and the
    occluder's lookup field."""
    rng = np.random.default_rng(seed)
    spacing = 0.54 / n_points  # perimeter of a 0.16 x 0.11 bag
    tpl = template_from_size((0.16, 0.11, 0.04), spacing)
    V = apply_xy(h2(0.3, [0.6, 0.0]), tpl.outline)
    u = tpl.outline[:, 0] / 0.08
    bent = tpl.outline + np.stack([np.zeros_like(u), 0.012 * u**2], 1)
    X_all = apply_xy(h2(0.32, [0.603, 0.002]), bent) + rng.normal(0, 0.0008, bent.shape)
    occ_c = np.array([0.54, 0.0])
    hidden = np.linalg.norm(X_all - occ_c, axis=1) < 0.06
    gx, gy = np.meshgrid(np.arange(-0.06, 0.06, 0.003), np.arange(-0.06, 0.06, 0.003))
    o = np.column_stack([gx.ravel(), gy.ravel()])
    o = o[np.linalg.norm(o, axis=1) < 0.06] + occ_c
    occ = np.column_stack([o, np.full(len(o), 0.08)])
    field = OccluderField(occ, occluder_normals(occ), V.min(0) - 0.1, V.max(0) + 0.1, 0.002)
    return tpl, V, X_all, X_all[~hidden], field, occ


def median_ms(fn, repeats):
    fn()  # warm-up
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(1e3 * (time.perf_counter() - t0))
    return float(np.median(ts)), float(np.min(ts)), float(np.max(ts))


def main(argv=None):
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=integer(1), default=15, help="timed runs per row (median)")
    ap.add_argument("--points", type=integer(1), default=200, help="movable boundary points")
    args = ap.parse_args(argv)
    tpl, V, X_all, X_vis, field, occ = problem(args.points)
    print(
        f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; "
        f"N = {len(V)} movable, K = {len(X_vis)} fixed points, anneal rate 0.98"
    )
    rows = []
    for label, cfg in (
        ("default t0 = 1e-4", RegistrationConfig()),
        ("t0 = 1e-4, paper's y_a", RegistrationConfig(occluded_target="occluder")),
        ("Table I t0 = 1e-3", RegistrationConfig(t0=TABLE_I_T0)),
    ):
        res = tps_rpm(V, X_vis, cfg, field)
        med, lo, hi = median_ms(lambda cfg=cfg: tps_rpm(V, X_vis, cfg, field), args.repeats)
        rows.append(
            (
                f"modified TPS-RPM, {label}",
                med,
                lo,
                hi,
                f"{res.iterations} it, {res.sinkhorn_sweeps / res.iterations:.1f} sweeps/it",
            )
        )
        if cfg.occluded_target == "icp":
            med, lo, hi = median_ms(lambda cfg=cfg: tps_rpm(V, X_vis, cfg, None), args.repeats)
            rows.append((f"plain TPS-RPM, {label}", med, lo, hi, ""))
    # The whole Algorithm 3 on a region (rigid RANSAC + ICP stage, lookup field, TPS, lift).
    pts = np.column_stack([X_vis, np.full(len(X_vis), 0.04)])
    target = Region(
        id=0, mask=np.zeros((1, 1), bool), points=pts, boundary=pts, mean_rgb=np.zeros(3)
    )
    other = Region(
        id=1, mask=np.zeros((1, 1), bool), points=occ, boundary=occ, mean_rgb=np.zeros(3)
    )
    tpl5 = template_from_size((0.16, 0.11, 0.04), 0.54 / args.points)
    for method in ("icp", "modified_tps_rpm"):
        cfg = RegistrationConfig(boundary_spacing=0.54 / args.points)
        med, lo, hi = median_ms(
            lambda cfg=cfg, method=method: register_target(tpl5, target, [other], [0], cfg, method),
            args.repeats,
        )
        rows.append((f"Algorithm 3 end to end, {method}", med, lo, hi, ""))
    print(f"{'what':48s} {'median ms':>10s} {'min':>8s} {'max':>8s}  notes")
    for name, med, lo, hi, note in rows:
        print(f"{name:48s} {med:10.1f} {lo:8.1f} {hi:8.1f}  {note}")


if __name__ == "__main__":
    main()
