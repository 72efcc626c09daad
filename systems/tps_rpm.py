"""TPS-RPM (Chui and Rangarajan 2003) with the occlusion modification of Algorithm 3 (paper
000, Section IV-C) in the table plane: the thin-plate-spline kernel, the softassign with an
outlier row and column in Sinkhorn scaling form, one correspondence step, the deterministic
annealing, and the occluding surface (OccluderField) the d1 > d2 rule looks up.

Parameters come from registration.RegistrationConfig (its docstring and the registration
module's give their meaning); lengths in metres, temperatures in square metres.
"""

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from threadpoolctl import threadpool_limits

from pile_retrieval.systems.registration_error import RegistrationError

if TYPE_CHECKING:
    from pile_retrieval.systems.registration_config import RegistrationConfig


def tps_kernel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """2D thin-plate-spline kernel U(r) = r^2 log r between rows of a (N, 2) and b (K, 2)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    r2 = a @ (-2.0 * b.T)
    r2 += np.einsum("ij,ij->i", a, a)[:, None]
    r2 += np.einsum("ij,ij->i", b, b)[None, :]
    np.maximum(r2, 1e-300, out=r2)  # U(0) = 0: r2 log r2 -> 0
    u = np.log(r2)
    u *= r2
    u *= 0.5
    return u


# ---------------------------------------------------------------------------------------------
# Nearest occluding point lookup (for the d1 > d2 rule)


class OccluderField:
    """The occluding surface seen from above, for the d1 > d2 rule: for any xy, the nearest
    point c of the occluders' top surface and the xy part of its normal n_hat. Precomputed on a
    grid with scipy's Euclidean distance transform, so the TPS-RPM inner loop does a table
    lookup instead of a KD-tree query.

    The occluders are treated as a surface (their points rasterised and closed over one cell),
    not as loose samples: under an occluder the nearest surface point lies straight above, so
    c has the query's own xy and d2 = 0; beside it, c is the nearest point of its outline.
    Treating them as samples would make c jump by up to half the sample spacing at every
    iteration, and the held points would random-walk."""

    def __init__(
        self,
        points: np.ndarray,
        normals: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        resolution: float,
    ):
        import cv2
        from scipy.ndimage import distance_transform_edt

        self.res = float(resolution)
        self.lo = np.asarray(lo, float)
        shape = np.maximum(np.ceil((np.asarray(hi) - self.lo) / self.res).astype(int), 1) + 1
        self.shape = (int(shape[0]), int(shape[1]))  # (nx, ny)
        self.empty = len(points) == 0
        if self.empty:
            return
        ij = np.floor((points[:, :2] - self.lo) / self.res).astype(np.int64)
        ok = np.all((ij >= 0) & (ij < shape), axis=1)
        if not ok.any():
            self.empty = True
            return
        rep = np.full(self.shape, -1, np.int64)
        rep[ij[ok, 0], ij[ok, 1]] = np.nonzero(ok)[0]
        occ = cv2.morphologyEx(
            (rep >= 0).astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)
        ).astype(bool)
        # Nearest occupied cell of every cell (itself when occupied), and the nearest sampled
        # point (for its normal).
        _, (ni, nj) = distance_transform_edt(~occ, return_indices=True)
        _, (ri, rj) = distance_transform_edt(rep < 0, return_indices=True)
        nearest_rep = rep[ri, rj][ni, nj].ravel()
        centre = self.lo + (np.stack([ni.ravel(), nj.ravel()], 1) + 0.5) * self.res
        self.inside = np.ascontiguousarray(occ.ravel())
        self.c = np.ascontiguousarray(centre)
        self.n = np.ascontiguousarray(normals[nearest_rep, :2])
        self.ny = self.shape[1]
        self.hi_ij = np.array(self.shape) - 1

    def nearest(self, xy: np.ndarray):
        """(c_xy, n_xy, squared xy distance d2^2) of the nearest occluding surface point to
        each xy (n_xy is zero where xy lies under an occluder)."""
        ij = np.floor((xy - self.lo) * (1.0 / self.res)).astype(np.int64)
        np.clip(ij, 0, self.hi_ij, out=ij)
        flat = ij[:, 0] * self.ny + ij[:, 1]
        inside = self.inside[flat]
        c = self.c[flat]
        n = self.n[flat]
        c[inside] = xy[inside]
        n[inside] = 0.0
        dd = xy - c
        return c, n, np.einsum("ij,ij->i", dd, dd)


def occluder_normals(points: np.ndarray, radius: float = 0.015) -> np.ndarray:
    """Open3D normals of the occluding points, oriented towards +z (the camera is above)."""
    import open3d as o3d

    if len(points) < 3:
        return np.tile([0.0, 0.0, 1.0], (len(points), 1))
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=20))
    pc.orient_normals_to_align_with_direction(np.array([0.0, 0.0, 1.0]))
    n = np.asarray(pc.normals)
    bad = ~np.all(np.isfinite(n), axis=1)
    n[bad] = [0.0, 0.0, 1.0]
    return n


# ---------------------------------------------------------------------------------------------
# TPS-RPM with the paper's occlusion modification


@dataclass
class TpsResult:
    # (N, 2) f(V): the warped movable points.
    fV: np.ndarray
    # (3, 2) affine part d (row 0 translation, rows 1-2 the linear map) of f(v) = [1 v] d + U w.
    d: np.ndarray
    # (N, 2) warp coefficients w.
    w: np.ndarray
    # (N, 2) the movable points V the spline is defined on.
    V: np.ndarray
    # Number of transformation updates (NUMITERATIONS) and of Sinkhorn sweeps in total.
    iterations: int = 0
    sinkhorn_sweeps: int = 0
    # Rows zeroed by the d1 > d2 rule in the last iteration.
    n_occluded: int = 0

    def transform(self, u: np.ndarray) -> np.ndarray:
        """f(u) for any (P, 2) points u."""
        return np.column_stack([np.ones(len(u)), u]) @ self.d + tps_kernel(u, self.V) @ self.w


def _outlier_kernels(fV, X, x_c, cfg):
    """Softassign kernels of the outlier column (each f(v_a) against the outlier cluster at the
    fixed points' centroid x_c) and of the outlier row (each x_i against the cluster at the
    movable points' centroid), at the outlier temperature. (+1e-300: a row or column without
    any mass still gets a finite Sinkhorn scale.)"""
    inv_t0 = 1.0 / cfg.outlier_temperature
    dc = fV - x_c
    k_col = inv_t0 * np.exp(-0.5 * inv_t0 * np.einsum("ij,ij->i", dc, dc)) + 1e-300
    dr = X - fV.mean(axis=0)
    k_row = inv_t0 * np.exp(-0.5 * inv_t0 * np.einsum("ij,ij->i", dr, dr)) + 1e-300
    return k_col, k_row


def _sinkhorn(buf, b, k_col, k_row, cfg):
    """Sinkhorn scaling: rows 1..N over K+1 columns, columns 1..K over N+1 rows (the outlier
    row and column are not normalised: their scales stay 1), warm-started from the column
    scales b. Returns (b, sweeps)."""
    sweeps = 0
    for _ in range(cfg.sinkhorn_max_iterations):
        a = 1.0 / (buf @ b + k_col)
        b_new = 1.0 / (a @ buf + k_row)
        sweeps += 1
        conv = np.max(np.abs(b_new - b) / b_new) < cfg.sinkhorn_tol
        b = b_new
        if conv:
            break
    return b, sweeps


def _targets(buf, b, k_col, X, fV, cfg):
    """The new fixed point set Y: each row's soft mean of the fixed points (outlier_target)."""
    den = buf @ b
    if cfg.outlier_target == "hold":
        # y_a = sum_i m_ai x_i + m_a,K+1 f(v_a): the outlier share keeps the point in place.
        a = 1.0 / (den + k_col)
        return a[:, None] * (buf @ (b[:, None] * X)) + (a * k_col)[:, None] * fV
    Y = (buf @ (b[:, None] * X)) / np.maximum(den, 1e-300)[:, None]
    lost = den < 1e-200
    if lost.any():
        Y[lost] = fV[lost]
    return Y


def _softassign(fV, X, Xm2T, xsq, x_c, T, cfg, occluders, b, buf, V0=None):
    """Lines 10-11 of Algorithm 3: the softassign (Sinkhorn scaling form, M = diag(a) K diag(b)
    is never formed; `buf` ends holding K) and the new fixed point set Y. Returns
    (Y, b, mod, number of modified rows, Sinkhorn sweeps); mod marks the d1 > d2 rows."""
    inv_T = 1.0 / T
    n_occ = 0
    mod = c = n = None
    # Squared distances |f(v_a) - x_i|^2 (N, K) into the reused buffer.
    np.matmul(fV, Xm2T, out=buf)
    fsq = np.einsum("ij,ij->i", fV, fV)
    buf += fsq[:, None]
    buf += xsq
    if occluders is not None:
        d1sq = buf.min(axis=1)
        c, n, d2sq = occluders.nearest(fV)
        mod = d1sq > d2sq
        n_occ = int(mod.sum())
    # Softassign kernel (1/T) exp(-|x - f(v)|^2 / 2T) and the outlier column / row.
    buf *= -0.5 * inv_T
    np.exp(buf, out=buf)
    buf *= inv_T
    k_col, k_row = _outlier_kernels(fV, X, x_c, cfg)
    if n_occ:
        buf[mod] = 0.0  # the d1 > d2 rule: m_ai = 0 for all i
    b, sweeps = _sinkhorn(buf, b, k_col, k_row, cfg)
    Y = _targets(buf, b, k_col, X, fV, cfg)
    if n_occ:
        if cfg.occluded_target == "occluder" or V0 is None:
            assert c is not None and n is not None
            Y[mod] = c[mod] - cfg.lambda3 * n[mod]  # the paper's y_a = c - lambda3 * n_hat
        else:
            # "icp": y_a = v_a, the point's own ICP-initialised position (see
            # RegistrationConfig.occluded_target): the rule's rows keep the rigid estimate.
            Y[mod] = V0[mod]
    return Y, b, mod, n_occ, sweeps


def correspondence(
    fV: np.ndarray,
    X: np.ndarray,
    T: float,
    cfg: "RegistrationConfig",
    occluders: OccluderField | None = None,
    iterations: int = 1,
    V0: np.ndarray | None = None,
):
    """One correspondence step at temperature T, materialised for inspection: returns
    (M (N+1, K+1) with the outlier row and column last, Y (N, 2), mod (N,) bool or None).
    Runs `iterations` warm-started softassigns (as the annealing would at a fixed T). V0: the
    movable points' ICP-initialised positions (occluded_target "icp"; default fV)."""
    fV = np.ascontiguousarray(fV, float)
    V0 = fV if V0 is None else np.ascontiguousarray(V0, float)
    X = np.ascontiguousarray(X, float)
    buf = np.empty((len(fV), len(X)))
    b = np.ones(len(X))
    for _ in range(max(int(iterations), 1)):
        Y, b, mod, _, _ = _softassign(
            fV,
            X,
            np.ascontiguousarray(-2.0 * X.T),
            np.einsum("ij,ij->i", X, X),
            X.mean(axis=0),
            T,
            cfg,
            occluders,
            b,
            buf,
            V0,
        )
    k_col, k_row = _outlier_kernels(fV, X, X.mean(axis=0), cfg)
    a = 1.0 / (buf @ b + k_col)
    M = np.zeros((len(fV) + 1, len(X) + 1))
    M[:-1, :-1] = a[:, None] * buf * b[None, :]
    M[:-1, -1] = a * k_col
    M[-1, :-1] = k_row * b
    return M, Y, mod


def tps_rpm(
    V: np.ndarray, X: np.ndarray, cfg: "RegistrationConfig", occluders: OccluderField | None = None
) -> TpsResult:
    """TPS-RPM from movable V (N, 2) to fixed X (K, 2), starting from the identity (V is
    expected to be ICP-aligned already). With `occluders`, Algorithm 3's modification: a row
    whose warped point f(v_a) is nearer an occluding point than any fixed point (d1 > d2) gets
    m_ai = 0 for all i and the target y_a = c - lambda3 * n_hat.

    Deterministic annealing T = t0 ... t_final (x anneal_rate), iterations_per_temperature
    updates each. Softassign in Sinkhorn scaling form: M = diag(a) K diag(b) with an outlier row
    and column (Chui and Rangarajan's outlier clusters at the centroids, fixed temperature t0),
    so that M itself is never formed; y_a = sum_i m_ai x_i / sum_i m_ai. TPS update in the QR
    form: with [1 V] = [Q1 Q2] [R; 0], w = Q2 gamma and gamma = (Q2' Phi Q2 + lambda1 T I)^-1
    Q2' Y, evaluated through one eigendecomposition of Q2' Phi Q2 done before the loop;
    d from (R'R + lambda2 T E) d = R' Q1' (Y - Phi w) + lambda2 T E d_I, with E regularising the
    linear part only (translation stays free)."""
    # TPS-RPM does hundreds of tiny matrix products, for which the BLAS threads' start-up
    # costs more than the arithmetic: one thread.
    with threadpool_limits(limits=1, user_api="blas"):
        return _tps_rpm(V, X, cfg, occluders)


def _tps_rpm(V, X, cfg, occluders):
    V = np.ascontiguousarray(V, dtype=float)
    X = np.ascontiguousarray(X, dtype=float)
    N, K = len(V), len(X)
    if N < 4 or K < 1:
        raise RegistrationError(f"TPS-RPM needs >= 4 movable and >= 1 fixed points, got {N}, {K}")
    Vh = np.column_stack([np.ones(N), V])
    Phi = tps_kernel(V, V)
    Q, R = np.linalg.qr(Vh, mode="complete")
    Q1, Q2, R = Q[:, :3], Q[:, 3:], R[:3]
    if abs(np.linalg.det(R)) < 1e-12:
        raise RegistrationError("TPS-RPM movable points are collinear")
    S, U = np.linalg.eigh(Q2.T @ Phi @ Q2)
    P = Q2 @ U
    Pt = np.ascontiguousarray(P.T)
    PhiP = Phi @ P
    RtR = R.T @ R
    RtQ1t = R.T @ Q1.T
    E = np.diag([0.0, 1.0, 1.0])
    dI = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    d = dI.copy()
    coef = np.zeros((N - 3, 2))
    fV = V.copy()

    Xm2T = np.ascontiguousarray(-2.0 * X.T)
    xsq = np.einsum("ij,ij->i", X, X)
    x_c = X.mean(axis=0)
    buf = np.empty((N, K))
    b = np.ones(K)
    n_temp = int(math.ceil(math.log(cfg.t_final / cfg.t0) / math.log(cfg.anneal_rate))) + 1
    n_temp = min(max(n_temp, 1), cfg.max_temperatures)
    T = cfg.t0
    iters = sweeps = n_occ = 0
    for _ in range(n_temp):
        lam1 = cfg.lambda1 * T
        lam2 = cfg.lambda2 * T
        # Inverse of the bending block for this temperature: diag(1 / (S + lambda1 T)).
        inv_s = 1.0 / (S + lam1)
        A = RtR + lam2 * E
        rhs_reg = lam2 * dI
        for _ in range(cfg.iterations_per_temperature):
            Y, b, mod, n_occ, sw = _softassign(fV, X, Xm2T, xsq, x_c, T, cfg, occluders, b, buf, V)
            sweeps += sw
            # Transformation update (d, w).
            coef = (Pt @ Y) * inv_s[:, None]
            Phiw = PhiP @ coef
            d = np.linalg.solve(A, RtQ1t @ (Y - Phiw) + rhs_reg)
            fV = Vh @ d + Phiw
            iters += 1
        T *= cfg.anneal_rate
    return TpsResult(
        fV=fV, d=d, w=P @ coef, V=V, iterations=iters, sinkhorn_sweeps=sweeps, n_occluded=n_occ
    )
