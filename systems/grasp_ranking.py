"""Ranking all candidate grasps of one view against a demonstration set with registrations shared
by the candidates, so that a view's ranking costs a few registrations per demonstration instead
of one per candidate; the per-candidate path is systems/grasp_metric.py.

Why they can be shared. Candidate c (pose X_CG, contact p_c) sees the isolated object cloud P
(camera frame C) in its normalised gripper frame: X_c = A_c(X_ref), where X_ref is the same
cloud in a reference candidate's normalised frame and A_c the rigid motion between the two
frames (rotation R_c^T R_ref, translation R_c^T (p_ref - p_c); R the thesis frames H). A
registration S of X_ref onto a demonstration (ICP pose, then CPD's similarity) is therefore a
registration of X_c too: T_c = S A_c^-1, so that
    R_total(c) = R_total(S) R_A^T,   d_cp(c) = |S q_c|  (q_c = R_ref^T (p_c - p_ref), c's contact
    in the reference frame),         d_reg(c) = d_reg(S),
and d_rot, d_rot_sym follow from R_total (Eq. 3.11-3.13). Per demonstration only a few such S
are registered; every candidate takes one of them.

Hypotheses, per demonstration d (`register_group`):
  * local: per-candidate registration starts ICP from candidate c's identity and its 180-deg
    flip about the approach, i.e. from the poses A_c and F A_c of X_ref. `local_starts`
    representatives of these 2n starts, picked farthest-first (k-center) in the RMS displacement
    they give the object's points (`rms_displacement`, closed form from the cloud's moments;
    the same for every d), each run through the same coarse-to-fine `icp` as register().
  * global: `ransac_runs` seeded FPFH-RANSAC poses (`ransac`, seeds seed, seed + 1, ...) through
    `icp`; the global hypothesis is the best overlap (fitness, then -rmse) among them and the
    local ones. It is computed only when some candidate's local fitness leaves room for it
    (fitness + global_margin < 1), as in register().
Selection, per (candidate, demonstration), register()'s rule on the shared hypotheses: each of
c's two starts takes the local hypothesis nearest to it if it lies within `reach` (RMS
displacement, default registration.refine.coarse_distance of MetricParams: ICP's basin, the
start converges into it); the better of the two by (fitness, -rmse), identity on ties, is c's
local result; the global hypothesis replaces it when it overlaps clearly better (fitness >
local + global_margin) or when neither start lies within reach of a local hypothesis. Each
hypothesis some candidate took gets CPD and d_reg once (`refine`); `composed_metrics` gives
every candidate its d_rot, d_rot_sym and d_cp from it.

What this reproduces of the per-candidate path: its result wherever that is the global
alignment (register() took RANSAC's pose). Per-candidate ICP travels far from its start and
ends in a local optimum of its own for almost every candidate, so no handful of shared
hypotheses holds the local basins of all candidates; where register() keeps such an optimum it
flatters the candidate (lower d_rot, d_cp), most on near-symmetric views (the rim of a mug seen
from above fits at any turn about its axis), and the shared ranking differs from it there.
scripts/bench_grasp_metric.py compares the two rankings (README.md gives its figures). Open3D's
RANSAC is parallel and not repeatable from its seed, so neither ranking is bit-repeatable.

Isolation (`group_by_object`): a candidate shares the isolated cloud of an earlier candidate
when its contact lies on that cloud (within contact_tolerance), the cloud lies inside its own
sphere (radius sphere_radius around its contact) and the earlier candidate's sphere did not cut
the cloud (every point at least dbscan_eps inside it): then isolate_object would keep the same
object cluster for both, up to the 1 mm camera-noise plane and the thinning grid. Any other
candidate is isolated on its own (and is unscorable for the same reason as per candidate).
"""

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from pile_retrieval.systems import grasp_metric as gm
from pile_retrieval.systems.checks import at_least, require
from pile_retrieval.systems.grasp_frames import FLIP, normalised_from_camera, thesis_rotations
from pile_retrieval.systems.suitability import NORMALIZATIONS

_F4 = np.eye(4)
_F4[:3, :3] = FLIP


@dataclass
class RankParams:
    # Local ICP starts per demonstration (representatives of the candidates' identity and flipped
    # starts); the global RANSAC start comes on top.
    local_starts: int = 2
    # Seeded RANSAC runs per demonstration (seeds seed, seed + 1, ...); the best overlap after
    # ICP among them and the local hypotheses is the global hypothesis.
    ransac_runs: int = 2
    # A start takes a local hypothesis only within this RMS displacement of it, metres (None:
    # the coarse ICP's correspondence distance, MetricParams.registration.refine.coarse_distance).
    reach: float | None = None


def check_rank_params(p: RankParams) -> None:
    """Raises ConfigError naming the first field of `p` the ranking cannot use."""
    for f, low in (("local_starts", 0), ("ransac_runs", 1)):
        v = getattr(p, f)
        require(
            isinstance(v, int) and not isinstance(v, bool) and v >= low,
            f,
            v,
            f"an integer >= {low}",
        )
    if p.reach is not None:
        at_least(p, ("reach",), 0.0, strict=True)


# ---------------------------------------------------------------------------------------------
# Isolation shared by the candidates on one object.


@dataclass
class ObjectGroup:
    """Candidates sharing one isolated object cloud: `ref` (a candidate index) was isolated,
    `members` (ref first) use its cloud points_C (frame C)."""

    ref: int
    members: list
    points_C: np.ndarray
    tree: cKDTree
    complete: bool  # the ref's sphere did not cut the cloud


def group_by_object(cloud_C, contacts, params: gm.MetricParams = gm.MetricParams()):
    """(groups, reasons): ObjectGroups covering the scorable candidates (contacts (n, 3), frame C)
    and {candidate index: why it is unscorable}."""
    contacts = np.asarray(contacts, float).reshape(-1, 3)
    groups: list[ObjectGroup] = []
    reasons: dict[int, str] = {}
    for i, p in enumerate(contacts):
        for g in groups:
            if (
                g.complete
                and g.tree.query(p)[0] <= params.contact_tolerance
                and np.max(np.linalg.norm(g.points_C - p, axis=1)) <= params.sphere_radius
            ):
                g.members.append(i)
                break
        else:
            try:
                P = gm.isolate_object(cloud_C, p, params)
            except gm.Unscorable as e:
                reasons[i] = str(e)
                continue
            whole = (
                np.max(np.linalg.norm(P - p, axis=1)) <= params.sphere_radius - params.dbscan_eps
            )
            groups.append(ObjectGroup(i, [i], P, cKDTree(P), whole))
    return groups, reasons


# ---------------------------------------------------------------------------------------------
# Starts.


def relative_motions(R, p, ref: int) -> np.ndarray:
    """(n, 4, 4) rigid motions A_c from the reference candidate's normalised frame to each
    candidate's (R (n, 3, 3) thesis rotations in C, p (n, 3) contacts)."""
    Rt = np.transpose(R, (0, 2, 1))
    A = np.tile(np.eye(4), (len(R), 1, 1))
    A[:, :3, :3] = Rt @ R[ref]
    A[:, :3, 3] = np.einsum("nij,nj->ni", Rt, p[ref] - p)
    return A


def rms_displacement(A, B, points) -> np.ndarray:
    """(len(A), len(B)) RMS distance between A x and B x over the points x (rigid 4x4 maps),
    from the points' mean and second moment."""
    X = np.asarray(points, float)
    mu, M2 = X.mean(0), X.T @ X / len(X)
    dR = A[:, None, :3, :3] - B[None, :, :3, :3]
    dt = A[:, None, :3, 3] - B[None, :, :3, 3]
    sq = (
        np.einsum("abij,jk,abik->ab", dR, M2, dR)
        + 2.0 * np.einsum("abi,abij,j->ab", dt, dR, mu)
        + np.einsum("abi,abi->ab", dt, dt)
    )
    return np.sqrt(np.maximum(sq, 0.0))


def farthest_first(D, k: int) -> np.ndarray:
    """Indices of k representatives (k-center, farthest first from item 0) of a distance matrix."""
    reps = [0]
    near = D[:, 0].copy()
    while len(reps) < min(k, len(D)) and near.max() > 0:
        reps.append(int(np.argmax(near)))
        near = np.minimum(near, D[:, reps[-1]])
    return np.array(reps)


# ---------------------------------------------------------------------------------------------
# Shared registrations and their composition with the candidates' frames.


def composed_metrics(pm: gm.PairMetrics, R_A, q):
    """d_rot, d_rot_sym, d_cp (each (m,)) of T_c = S A_c^-1 for m candidates: pm the metrics of a
    registration S of the reference frame, R_A (m, 3, 3) the rotations of A_c, q (m, 3) the
    candidates' contacts in the reference frame (A_c^-1 of the origin)."""
    R = np.einsum("ij,mkj->mik", pm.R_total, R_A)  # R_total(S) R_A^T
    eye = np.eye(3)
    d_rot = np.linalg.norm(eye - R, axis=(1, 2))
    d_sym = np.minimum(d_rot, np.linalg.norm(eye - R @ FLIP, axis=(1, 2)))
    d_cp = np.linalg.norm(q @ pm.T[:3, :3].T + pm.T[:3, 3], axis=1)
    return d_rot, d_sym, d_cp


def _at_least_as_good(f, g):
    """Row-wise (fitness, -rmse) f >= g, lexicographic: register()'s max keeps the first on ties."""
    return (f[:, 0] > g[:, 0]) | ((f[:, 0] == g[:, 0]) & (f[:, 1] >= g[:, 1]))


def register_group(
    demo: gm.DemoSet, src: gm.PreparedCloud, A, q, params: gm.MetricParams, rank: RankParams
):
    """Raw per-(candidate, demonstration) arrays d_reg, d_rot, d_rot_sym, d_cp, each (m, n_demo),
    of the m candidates of one group: A (m, 4, 4) their motions from the group's reference frame
    (src's frame), q (m, 3) their contacts in it."""
    m = len(A)
    starts = np.concatenate([A, _F4 @ A])  # identity starts, then flipped
    reps = (
        farthest_first(rms_displacement(starts, starts, src.points), rank.local_starts)
        if rank.local_starts > 0
        else np.zeros(0, int)
    )
    reach = rank.reach if rank.reach is not None else params.registration.refine.coarse_distance
    margin = params.global_margin
    out = {k: np.zeros((m, len(demo.clouds))) for k in gm.METRIC_KEYS}
    for j, tgt in enumerate(demo.clouds):
        hyp = [gm.icp(src, tgt, starts[r], params) for r in reps]  # ((fitness, -rmse), T_icp)
        # each start's local result: the nearest local hypothesis, if the start lies within reach
        local = np.full(2 * m, -1)
        if hyp:
            d = rms_displacement(starts, np.array([h[1] for h in hyp]), src.points)
            near = np.argmin(d, axis=1)
            local = np.where(d[np.arange(2 * m), near] <= reach, near, -1)
        fits = np.array([h[0] for h in hyp] + [(-np.inf, -np.inf)], float)  # row -1: none
        lI, lF = local[:m], local[m:]
        choice = np.where(_at_least_as_good(fits[lI], fits[lF]), lI, lF)
        local_fit = fits[choice, 0]
        if np.any(local_fit + margin < 1.0):  # else RANSAC cannot win: skip it
            hyp += [
                gm.icp(src, tgt, gm.ransac(src, tgt, replace(params, seed=params.seed + r)), params)
                for r in range(rank.ransac_runs)
            ]
            fits = np.array([h[0] for h in hyp], float)
            best = int(np.lexsort((fits[:, 1], fits[:, 0]))[-1])  # the best overlap found: global
            earn = (local_fit + margin < 1.0) & (fits[best, 0] > local_fit + margin)
            choice = np.where(earn | (choice < 0), best, choice)
        for h in np.unique(choice):
            sel = choice == h
            pm = gm.refine(src, tgt, hyp[h][1], params)
            d_rot, d_sym, d_cp = composed_metrics(pm, A[sel, :3, :3], q[sel])
            out["d_reg"][sel, j] = pm.d_reg
            out["d_rot"][sel, j] = d_rot
            out["d_rot_sym"][sel, j] = d_sym
            out["d_cp"][sel, j] = d_cp
    return out


def register_group_from_pose(
    demo: gm.DemoSet, src: gm.PreparedCloud, X_HO, A, q, params: gm.MetricParams
):
    """register_group's arrays when the object's pose in the reference frame (X_HO) and in
    every demonstration (demo.X_HO) is known: one registration per demonstration from the
    alignment the poses imply (gm.register_from_poses), composed with each candidate's A_c."""
    assert demo.X_HO is not None
    m = len(A)
    out = {k: np.zeros((m, len(demo.clouds))) for k in gm.METRIC_KEYS}
    for j, tgt in enumerate(demo.clouds):
        pm = gm.register_from_poses(src, tgt, X_HO, demo.X_HO[j], params)
        d_rot, d_sym, d_cp = composed_metrics(pm, A[:, :3, :3], q)
        out["d_reg"][:, j] = pm.d_reg
        out["d_rot"][:, j] = d_rot
        out["d_rot_sym"][:, j] = d_sym
        out["d_cp"][:, j] = d_cp
    return out


def rank_candidates(
    demo: gm.DemoSet,
    cloud_C,
    candidates,
    params: gm.MetricParams = gm.MetricParams(),
    normalization="minmax",
    k=None,
    symmetry=False,
    rank: RankParams = RankParams(),
    X_CO=None,
) -> list:
    """GraspScore per candidate ((X_CG, p_C) pairs or CandidateGrasp, frame C, X_CG in the robot's
    G), in their order, from registrations shared by the candidates (module docstring): the same
    fields as score_candidate's, unscorable candidates with the reason isolate_object gives.
    X_CO: the object's estimated pose in C; with a demonstration set registered from object
    poses (demo.X_HO), registrations start from the alignment it implies
    (register_group_from_pose), else from the hypotheses of register_group."""
    if normalization not in NORMALIZATIONS:
        raise ValueError(
            f"unknown normalization '{normalization}' (allowed: {', '.join(NORMALIZATIONS)})"
        )
    pairs = [(c.X_CG, c.p_C) if hasattr(c, "X_CG") else c for c in candidates]
    scores: list[gm.GraspScore | None] = [None] * len(pairs)
    if not pairs:
        return scores
    X = np.array([np.asarray(x, float) for x, _ in pairs])
    p = np.array([np.asarray(c, float).reshape(3) for _, c in pairs])
    if X.shape[1:] != (4, 4):
        raise ValueError(f"candidate poses must be 4x4, got shape {X.shape[1:]}")
    cloud_C = np.asarray(cloud_C, float)
    groups, reasons = group_by_object(cloud_C, p, params)
    for i, why in reasons.items():
        scores[i] = gm.GraspScore(False, reason=why)
    R = thesis_rotations(X)
    for g in groups:
        idx = np.array(g.members)
        Rg, pg = R[idx], p[idx]
        src = gm.prepare_cloud((g.points_C - pg[0]) @ Rg[0], params)  # the ref's normalised frame
        A = relative_motions(Rg, pg, 0)
        q = (pg - pg[0]) @ Rg[0]
        if X_CO is not None and demo.X_HO is not None:
            X_HO = normalised_from_camera(X[idx[0]], pg[0]) @ np.asarray(X_CO, float)
            per = register_group_from_pose(demo, src, X_HO, A, q, params)
        else:
            per = register_group(demo, src, A, q, params, rank)
        for row, i in enumerate(idx):
            raw = {key: v[row].copy() for key, v in per.items()}
            m, r, c, _ = gm.demo_m_suit(raw, demo, normalization, k, symmetry)
            scores[i] = gm.GraspScore(True, m, r, c, "", raw)
    return scores
