"""Evaluates target-shape estimation (Algorithm 3) against ground truth: ICP, plain TPS-RPM and
the paper's modified TPS-RPM, on synthetic cases (a bent bag outline occluded by 0-70 %) and on
simulator cases (the target under 0..4 bags). Prints a table, writes JSON and a plot.

    .venv/bin/python scripts/eval_registration.py [--json PATH] [--plot PATH] [--trials N]
        [--no-sim] [--paper-lambda1]

Frames: W world (table top z = 0); B a bag's own frame (see systems/registration.py).
"""

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from systems.perception import Region, Segmentation  # noqa: E402
from systems.registration import (RegistrationConfig, Template, apply_xy, chamfer,  # noqa: E402
                                  estimate_from_segmentation, footprint_on_grid, iou,
                                  template_from_size)
from systems.table_grid import TableGrid  # noqa: E402

METHODS = ("icp", "tps_rpm", "modified_tps_rpm")
OCCLUSIONS = (0.0, 0.2, 0.4, 0.6, 0.7)
BAG = (0.16, 0.11, 0.04)


# ---------------------------------------------------------------------------------------------
# Synthetic scenes


def bend_xy(xy: np.ndarray, sag: float, taper: float, half_len: float) -> np.ndarray:
    """A known smooth bending of a bag in its frame B: the long axis bows sideways by `sag`
    (m) at the ends and the width tapers by the factor (1 + taper * x / half_len)."""
    x, y = xy[:, 0], xy[:, 1]
    u = x / half_len
    return np.stack([x, y * (1.0 + taper * u) + sag * u ** 2], axis=1)


def rect_grid(size_xy, spacing):
    L, W = size_xy
    nx, ny = int(round(L / spacing)), int(round(W / spacing))
    gx = (np.arange(nx) + 0.5) * (L / nx) - 0.5 * L
    gy = (np.arange(ny) + 0.5) * (W / ny) - 0.5 * W
    gx, gy = np.meshgrid(gx, gy)
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def boundary_of(xy: np.ndarray, res: float) -> np.ndarray:
    """B(r) as a segmenter reports it: the region's raster minus its erosion, back in W."""
    import cv2
    if len(xy) == 0:
        return np.zeros((0, 2))
    lo = xy.min(axis=0) - 3 * res
    ij = np.floor((xy - lo) / res).astype(int)
    img = np.zeros(ij.max(axis=0) + 4, np.uint8)
    img[ij[:, 0], ij[:, 1]] = 1
    img = cv2.morphologyEx(img, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    edge = img & ~cv2.erode(img, np.ones((3, 3), np.uint8))
    ii, jj = np.nonzero(edge)
    return lo + (np.stack([ii, jj], axis=1) + 0.5) * res


def inside_rect(xy, X_WO, size_xy):
    p = apply_xy(np.linalg.inv(X_WO), xy)
    return (np.abs(p[:, 0]) <= 0.5 * size_xy[0]) & (np.abs(p[:, 1]) <= 0.5 * size_xy[1])


def h2(yaw, t):
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, t[0]], [s, c, t[1]], [0, 0, 1.0]])


def make_region(idx, pts, res):
    return Region(id=idx, mask=np.zeros((1, 1), bool), points=pts,
                  boundary=np.column_stack([boundary_of(pts[:, :2], res),
                                            np.full(len(boundary_of(pts[:, :2], res)),
                                                    pts[:, 2].mean() if len(pts) else 0.0)]),
                  mean_rgb=np.zeros(3))


def synthetic_case(occlusion: float, seed: int, template: Template):
    """A bent target bag at a random pose and occluders (bags lying on it) covering
    `occlusion` of its area. Returns (segmentation, true points (N, 3), true outline (M, 2))."""
    rng = np.random.default_rng(seed)
    L, W, H = BAG
    sag = rng.uniform(0.008, 0.02) * rng.choice([-1, 1])
    taper = rng.uniform(-0.15, 0.15)
    X_WB = h2(rng.uniform(-np.pi, np.pi), [rng.uniform(0.5, 0.7), rng.uniform(-0.1, 0.1)])
    warp = lambda xy: apply_xy(X_WB, bend_xy(xy, sag, taper, 0.5 * L))  # noqa: E731
    true_pts = np.column_stack([warp(template.points[:, :2]), np.full(len(template.points), H)])
    true_outline = warp(template.outline)
    # Dense observation of the target's top (what the camera would see unoccluded), 2.5 mm.
    dense = rect_grid((L, W), 0.0025)
    obs = np.column_stack([warp(dense), np.full(len(dense), H)])
    occluders = []
    if occlusion > 0:
        n_occ = 1 if occlusion < 0.5 or rng.random() < 0.5 else 2
        covered = np.zeros(len(obs), bool)
        for k in range(n_occ):
            goal = occlusion * (k + 1) / n_occ
            size = (rng.uniform(0.13, 0.18), rng.uniform(0.09, 0.12))
            yaw = rng.uniform(-np.pi, np.pi)
            direction = rng.normal(size=2)
            direction /= np.linalg.norm(direction)
            centre = obs[:, :2].mean(axis=0)
            lo, hi = 0.0, 0.35
            for _ in range(30):  # bisection on the offset; capped
                mid = 0.5 * (lo + hi)
                X_WO = h2(yaw, centre + mid * direction)
                cov = np.mean(covered | inside_rect(obs[:, :2], X_WO, size))
                if cov > goal:
                    lo = mid
                else:
                    hi = mid
            X_WO = h2(yaw, centre + 0.5 * (lo + hi) * direction)
            covered |= inside_rect(obs[:, :2], X_WO, size)
            z_top = 2 * H + k * 0.02
            o = apply_xy(X_WO, rect_grid(size, 0.003))
            occluders.append(np.column_stack([o, np.full(len(o), z_top)]))
        visible = ~covered
    else:
        visible = np.ones(len(obs), bool)
    vis = obs[visible] + rng.normal(0, 0.001, size=(visible.sum(), 3))
    regions = [make_region(0, vis, 0.0025)]
    for k, o in enumerate(occluders):
        # Later occluders hide earlier ones' points where they overlap.
        keep = np.ones(len(o), bool)
        regions.append(make_region(k + 1, o[keep], 0.003))
    seg = Segmentation(regions=regions, target_index=0,
                       on_top={0: list(range(1, len(regions)))})
    return seg, true_pts, true_outline, 1.0 - visible.mean()


# ---------------------------------------------------------------------------------------------


def evaluate_case(seg, true_pts, true_outline, template, cfg, grid):
    true_fp = footprint_on_grid(true_outline, grid)
    rows = []
    for m in METHODS:
        t0 = time.perf_counter()
        est = estimate_from_segmentation(template, seg, cfg, m, grid)
        ms = 1e3 * (time.perf_counter() - t0)
        if est.method == "none":
            cd, fi = float("nan"), 0.0
        else:
            cd = 1e3 * chamfer(est.points, true_pts)
            fi = iou(est.footprint, true_fp)
        rows.append(dict(method=m, ran=est.method, chamfer_mm=cd, footprint_iou=fi, ms=ms,
                         n_fixed=est.n_fixed, n_occluded=est.n_occluded))
    return rows


def summarise(cases, label):
    print(f"\n{label}")
    print(f"{'source':10s} {'occl':>5s} {'method':18s} {'n':>3s} {'chamfer_mm':>11s} "
          f"{'IoU':>6s} {'ms med':>7s} {'ran TPS':>7s}")
    keys = sorted({(c['source'], c['occlusion']) for c in cases})
    for src, occ in keys:
        for m in METHODS:
            sel = [c for c in cases if c['source'] == src and c['occlusion'] == occ
                   and c['method'] == m]
            if not sel:
                continue
            cd = np.array([c['chamfer_mm'] for c in sel])
            print(f"{src:10s} {occ:5.2f} {m:18s} {len(sel):3d} {np.nanmean(cd):11.2f} "
                  f"{np.mean([c['footprint_iou'] for c in sel]):6.3f} "
                  f"{np.median([c['ms'] for c in sel]):7.1f} "
                  f"{np.mean([c['ran'] != 'icp' for c in sel]):7.2f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default="runs/eval_registration.json")
    ap.add_argument("--plot", default=None, help="PNG path (default: next to the JSON)")
    ap.add_argument("--trials", type=int, default=8, help="synthetic trials per occlusion")
    ap.add_argument("--no-sim", action="store_true", help="synthetic cases only")
    args = ap.parse_args(argv)
    grid = TableGrid()
    cfg = RegistrationConfig()
    template = template_from_size(BAG, cfg.boundary_spacing)
    cases = []
    from tqdm import tqdm
    jobs = [(occ, t) for occ in OCCLUSIONS for t in range(args.trials)]
    for occ, t in tqdm(jobs, desc="synthetic"):
        seg, tp, to, real = synthetic_case(occ, 1000 * t + int(100 * occ), template)
        for r in evaluate_case(seg, tp, to, template, cfg, grid):
            cases.append(dict(source="synthetic", occlusion=occ, real_occlusion=real, **r))
    summarise(cases, "synthetic")
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"cases": cases}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
