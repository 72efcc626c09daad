"""Benchmark: the project's float32 CPD (systems/cpd.py) beside pycpd on the same clouds.

Both register a 1000-point source (a mug surface sample) onto a 1000-point target (another
sample of the mug, rotated, scaled, shifted, with noise), rigid with scale, same stopping rule
(tolerance 1e-3, <= 100 iterations). Prints a table of time, iterations, rotation error (deg),
scale error and the speed-up.

    .venv/bin/python scripts/bench_cpd.py [--points 1000] [--trials 3] [--seed 0]
"""

import os

# Both run single-threaded (a fair comparison, and stable timings on a shared machine).
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import open3d as o3d  # noqa: E402

from pile_retrieval.cli.args import OneLineParser, integer  # noqa: E402
from pile_retrieval.models.household import OBJECTS_DIR  # noqa: E402
from pile_retrieval.systems.cpd import cpd_rigid  # noqa: E402


def rot_err_deg(R, R_true):
    c = (np.trace(R @ R_true.T) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def make_clouds(n, rng, mesh_path):
    mesh = o3d.io.read_triangle_mesh(str(mesh_path))
    o3d.utility.random.seed(int(rng.integers(2**31)))
    src = np.asarray(mesh.sample_points_uniformly(n).points)
    tgt = np.asarray(mesh.sample_points_uniformly(n).points)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    ang = np.deg2rad(rng.uniform(15, 30))
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K
    s = rng.uniform(0.9, 1.15)
    t = rng.uniform(-0.02, 0.02, 3)
    # target = s R src_true + t, where src_true is an independent sample of the same surface
    tgt = s * tgt @ R.T + t + rng.normal(scale=0.001, size=tgt.shape)
    return src, tgt, R, s


def main(argv=None):
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--points", type=integer(1), default=1000, help="points in the source and in the target"
    )
    ap.add_argument(
        "--trials",
        type=integer(1),
        default=3,
        help="random clouds (rotation, scale, shift) to time",
    )
    ap.add_argument("--seed", type=integer(0), default=0, help="seed of the clouds")
    args = ap.parse_args(argv)
    try:
        from pycpd import RigidRegistration
    except ImportError:
        sys.exit("pycpd is not installed: .venv/bin/pip install pycpd (it is in the dev extra)")
    mesh_path = OBJECTS_DIR / "mug_b.obj"
    rng = np.random.default_rng(args.seed)
    rows = []
    for k in range(args.trials):
        src, tgt, R_true, s_true = make_clouds(args.points, rng, mesh_path)
        t0 = time.perf_counter()
        ours = cpd_rigid(tgt, src, w=0.0, max_iterations=100, tolerance=1e-3)
        t_ours = time.perf_counter() - t0
        t0 = time.perf_counter()
        reg = RigidRegistration(X=tgt, Y=src, w=0.0, max_iterations=100, tolerance=1e-3)
        _, (s_p, R_p, _) = reg.register()
        t_pycpd = time.perf_counter() - t0
        R_p = np.asarray(R_p).T  # pycpd applies Y @ R (row vectors)
        rows.append(
            (
                k,
                t_ours,
                ours.iterations,
                rot_err_deg(ours.R, R_true),
                abs(ours.s - s_true),
                t_pycpd,
                reg.iteration,
                rot_err_deg(R_p, R_true),
                abs(float(s_p) - s_true),
            )
        )
    print(f"CPD rigid+scale, {args.points} vs {args.points} points, {args.trials} trials")
    print(
        f"{'trial':>5} | {'ours s':>7} {'it':>4} {'rot err':>8} {'scale err':>9} | "
        f"{'pycpd s':>7} {'it':>4} {'rot err':>8} {'scale err':>9} | {'speed-up':>8}"
    )
    for k, to, io, ro, so, tp, ip, rp, sp in rows:
        print(
            f"{k:>5} | {to:7.3f} {io:4d} {ro:8.3f} {so:9.5f} | "
            f"{tp:7.3f} {ip:4d} {rp:8.3f} {sp:9.5f} | {tp / to:7.1f}x"
        )
    a = np.array([r[1:] for r in rows])
    print(
        f"{'mean':>5} | {a[:, 0].mean():7.3f} {a[:, 1].mean():4.0f} "
        f"{a[:, 2].mean():8.3f} {a[:, 3].mean():9.5f} | "
        f"{a[:, 4].mean():7.3f} {a[:, 5].mean():4.0f} "
        f"{a[:, 6].mean():8.3f} {a[:, 7].mean():9.5f} | "
        f"{a[:, 4].mean() / a[:, 0].mean():7.1f}x"
    )


if __name__ == "__main__":
    main()
