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
    ones_N = np.ones((N, 1), np.float32)
    G = np.empty((M, N), np.float32)  # reused: no 4 MB allocation (and page faults) per iteration
    for it in range(1, max_iterations + 1):  # noqa: B007 (the result reports the last it)
        # E-step. The exponent -|x_n - T y_m|^2 / (2 sigma^2) comes out of ONE (M, 5) x (5, N)
        # product of augmented coordinates; G = exp(.) in place. The posteriors
        # P = G / den (den_n = column sums + outlier term) are never formed: 1 / den is folded
        # into the products below, so each iteration makes ~5 passes over the M x N matrix.
        TY = (s * (Y @ R.T) + t).astype(np.float32)
        inv = np.float32(1.0 / sigma2)
        left = np.hstack(
            [
                TY * inv,
                (-0.5 * inv) * np.einsum("md,md->m", TY, TY)[:, None],
                np.ones((M, 1), np.float32),
            ]
        )
        right = np.hstack([X, ones_N, (-0.5 * inv) * xx[:, None]])
        np.matmul(left, right.T, out=G)
        np.maximum(G, np.float32(-80.0), out=G)  # exp stays a normal float32 (subnormals are slow)
        np.exp(G, out=G)
        c = (2.0 * np.pi * sigma2) ** (D / 2.0) * w / (1.0 - w) * M / N if w > 0 else 0.0
        colsum = G.sum(0)
        den = colsum + np.float32(c)
        den[den == 0] = np.finfo(np.float32).eps
        iden = (1.0 / den).astype(np.float32)
        # M-step.
        Pt1 = colsum * iden  # (N,)
        P1 = G @ iden  # (M,)
        Np = float(P1.sum())
        if not np.isfinite(Np) or Np < 1e-3:
            break  # no source point explains any target point at this sigma: keep the last pose
        mu_x = (Pt1 @ X) / Np
        mu_y = (P1 @ Y) / Np
        Xh = X - mu_x
        Yh = Y - mu_y
        GtY = G.T @ Yh  # (N, D)
        A = (Xh * iden[:, None]).T @ GtY  # = Xh^T P^T Yh
        if not np.all(np.isfinite(A)):
            break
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
        q_prev = q
        q = (xPx - 2.0 * s64 * trAR + s64 * s64 * yPy) / (2.0 * sigma2) + Np * D / 2.0 * np.log(
            sigma2
        )
        sigma2 = (xPx - s64 * trAR) / (Np * D)
        if sigma2 <= 0:
            sigma2 = tolerance / 10.0
        sigma2 = max(sigma2, 1e-8)
        if abs(q - q_prev) < tolerance:
            break
    return CpdResult(float(s), R.astype(np.float64), t.astype(np.float64), float(sigma2), it)
