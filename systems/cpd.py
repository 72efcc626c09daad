"""Rigid Coherent Point Drift with scale (Myronenko & Song, 2010), vectorised in float32 numpy.

Hand-written for speed: pycpd is pure numpy in float64 with elementwise distance tensors; this
version forms the M x N Gaussian affinities with one float32 matrix product per iteration
(scripts/bench_cpd.py times both).
It follows the EM of the paper (E-step: posteriors P with a uniform outlier weight w; M-step:
weighted Procrustes for R, s, t and the closed-form sigma^2) and pycpd's stopping rule
(change of the objective below `tolerance`), so results are comparable with pycpd
(scripts/bench_cpd.py checks both on the same clouds).

Convention: the source Y (M, 3) moves onto the target X (N, 3): T(y) = s R y + t.
"""

from dataclasses import dataclass

import numpy as np


@dataclass
class CpdResult:
    s: float
    R: np.ndarray  # (3, 3)
    t: np.ndarray  # (3,)
    sigma2: float
    iterations: int

    def apply(self, Y):
        return self.s * np.asarray(Y) @ self.R.T + self.t

    def matrix(self) -> np.ndarray:
        """4x4 similarity transform [sR t; 0 1]."""
        T = np.eye(4)
        T[:3, :3] = self.s * self.R
        T[:3, 3] = self.t
        return T


def cpd_rigid(
    X, Y, w=0.0, max_iterations=100, tolerance=1e-3, with_scale=True, sigma2=None
) -> CpdResult:
    """Registers source Y onto target X (rigid, optionally with isotropic scale)."""
    X = np.ascontiguousarray(X, dtype=np.float32)
    Y = np.ascontiguousarray(Y, dtype=np.float32)
    N, D = X.shape
    M = Y.shape[0]
    if N == 0 or M == 0:
        raise ValueError("cpd_rigid: empty point set")
    R = np.eye(D, dtype=np.float32)
    s = np.float32(1.0)
    t = np.zeros(D, np.float32)
    xx = np.einsum("nd,nd->n", X, X)
    if sigma2 is None:
        yy = np.einsum("md,md->m", Y, Y)
        sigma2 = float((M * xx.sum() + N * yy.sum() - 2.0 * X.sum(0) @ Y.sum(0)) / (D * M * N))
    sigma2 = max(float(sigma2), 1e-10)
    q = np.inf
    it = 0
    G = np.empty((M, N), np.float32)  # reused: no 4 MB allocation (and page faults) per iteration
    for it in range(1, max_iterations + 1):  # noqa: B007 (the count is returned)
        colsum, iden = _e_step(X, Y, R, s, t, xx, sigma2, w, G)
        step = _m_step(X, Y, G, colsum, iden, with_scale)
        if step is None:
            break  # the posteriors give no pose at this sigma: keep the last pose
        R, s, t, stats = step
        q_prev = q
        q, sigma2 = _objective_and_sigma2(stats, sigma2, D, tolerance)
        if abs(q - q_prev) < tolerance:
            break
    return CpdResult(float(s), R.astype(np.float64), t.astype(np.float64), float(sigma2), it)


def _e_step(X, Y, R, s, t, xx, sigma2, w, G) -> tuple:
    """E-step into G (M, N): the Gaussian affinities exp(-|x_n - T y_m|^2 / (2 sigma^2)).
    Returns (column sums of G, 1 / den), den_n = column sum + outlier term.

    The exponent comes out of ONE (M, 5) x (5, N) product of augmented coordinates; G = exp(.)
    in place. The posteriors P = G / den are never formed: 1 / den is folded into the
    products of the M-step, so each iteration makes ~5 passes over the M x N matrix."""
    N, D = X.shape
    M = Y.shape[0]
    TY = (s * (Y @ R.T) + t).astype(np.float32)
    inv = np.float32(1.0 / sigma2)
    left = np.hstack(
        [
            TY * inv,
            (-0.5 * inv) * np.einsum("md,md->m", TY, TY)[:, None],
            np.ones((M, 1), np.float32),
        ]
    )
    right = np.hstack([X, np.ones((N, 1), np.float32), (-0.5 * inv) * xx[:, None]])
    np.matmul(left, right.T, out=G)
    np.maximum(G, np.float32(-80.0), out=G)  # exp stays a normal float32 (subnormals are slow)
    np.exp(G, out=G)
    c = (2.0 * np.pi * sigma2) ** (D / 2.0) * w / (1.0 - w) * M / N if w > 0 else 0.0
    colsum = G.sum(0)
    den = colsum + np.float32(c)
    den[den == 0] = np.finfo(np.float32).eps
    return colsum, (1.0 / den).astype(np.float32)


def _m_step(X, Y, G, colsum, iden, with_scale) -> tuple | None:
    """M-step: weighted Procrustes for (R, s, t) and the sums the objective and sigma^2 take,
    (trAR, yPy, xPx, Np); None when the posteriors explain no point or give no finite A."""
    D = X.shape[1]
    Pt1 = colsum * iden  # (N,)
    P1 = G @ iden  # (M,)
    Np = float(P1.sum())
    if not np.isfinite(Np) or Np < 1e-3:
        return None
    mu_x = (Pt1 @ X) / Np
    mu_y = (P1 @ Y) / Np
    Xh = X - mu_x
    Yh = Y - mu_y
    GtY = G.T @ Yh  # (N, D)
    A = (Xh * iden[:, None]).T @ GtY  # = Xh^T P^T Yh
    if not np.all(np.isfinite(A)):
        return None
    U, _, Vt = np.linalg.svd(A.astype(np.float64))
    C = np.eye(D)
    C[-1, -1] = np.linalg.det(U @ Vt)
    R64 = U @ C @ Vt
    trAR = float(np.trace(A.T.astype(np.float64) @ R64))
    yPy = float(P1 @ np.einsum("md,md->m", Yh, Yh))
    xPx = float(Pt1 @ np.einsum("nd,nd->n", Xh, Xh))
    s64 = trAR / yPy if with_scale else 1.0
    R = R64.astype(np.float32)
    s = np.float32(s64)
    t = (mu_x - s * (R @ mu_y)).astype(np.float32)
    return R, s, t, (s64, trAR, yPy, xPx, Np)


def _objective_and_sigma2(stats: tuple, sigma2: float, D: int, tolerance: float) -> tuple:
    """(objective q at the old sigma^2, the closed-form new sigma^2) from the M-step's sums."""
    s64, trAR, yPy, xPx, Np = stats
    q = (xPx - 2.0 * s64 * trAR + s64 * s64 * yPy) / (2.0 * sigma2) + Np * D / 2.0 * np.log(sigma2)
    sigma2 = (xPx - s64 * trAR) / (Np * D)
    if sigma2 <= 0:
        sigma2 = tolerance / 10.0
    return q, max(sigma2, 1e-8)
