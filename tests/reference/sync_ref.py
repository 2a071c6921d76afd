"""Plain-loop NumPy twin of ``aspace_jax.prior.sync`` (thesis eq. 4.10-4.23).

Deliberately naive: the full (F, 2 min(D, F-1) + 1) trellis, one cell at a time, and
scipy's ``CubicSpline`` (a different solver and parametrisation) for the spline. Same
tie-break as the library: candidates compared in the order k = 0, k = -1, k = +1 with a
strict ``<``.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline


def natural_spline(y: np.ndarray, n_frames: int) -> np.ndarray:
    """Natural cubic spline through y (T, b) at knots 0..T-1, sampled at F uniform points."""
    y = np.asarray(y, dtype=float)
    T = y.shape[0]
    if T == 1:  # CubicSpline needs two knots; one sample is held
        return np.repeat(y, n_frames, axis=0)
    s = np.linspace(0.0, T - 1.0, n_frames) if n_frames > 1 else np.zeros(1)
    return CubicSpline(np.arange(T, dtype=float), y, bc_type="natural")(s)


def dsi(x_n: np.ndarray, x_m: np.ndarray, max_disparity: int | None, mu: float):
    """(disparity (F,) int, cost float) of the optimal DSI path (eq. 4.16-4.21)."""
    x_n = np.asarray(x_n, dtype=float)
    x_m = np.asarray(x_m, dtype=float)
    F = x_n.shape[0]
    D = F - 1 if max_disparity is None else min(max_disparity, F - 1)
    W = 2 * D + 1
    inf = np.inf

    def E(p, d):
        q = p + d
        if q < 0 or q >= F:
            return inf
        return float(np.sum((x_n[p] - x_m[q]) ** 2))

    S = np.full((F, W), inf)
    K = np.zeros((F, W), dtype=int)
    S[0, D] = E(0, 0)
    for p in range(1, F):
        for j in range(W):
            best, bk = S[p - 1, j], 0
            for k in (-1, 1):
                if 0 <= j + k < W:
                    c = S[p - 1, j + k] + mu
                    if c < best:
                        best, bk = c, k
            S[p, j] = E(p, j - D) + best
            K[p, j] = bk
    d = np.zeros(F, dtype=int)
    for p in range(F - 1, 0, -1):
        d[p - 1] = d[p] + K[p, d[p] + D]
    return d, float(S[F - 1, D])


def path_cost(x_n, x_m, disparity, mu: float) -> float:
    """Eq. 4.16 evaluated on a given path."""
    x_n, x_m = np.asarray(x_n, float), np.asarray(x_m, float)
    p = np.arange(len(disparity))
    e = np.sum((x_n[p] - x_m[p + disparity]) ** 2)
    return float(e + mu * np.sum(np.abs(np.diff(disparity))))


def pairwise(X: np.ndarray, max_disparity: int | None, mu: float) -> np.ndarray:
    """D_{n,m} for all ordered pairs, zero diagonal."""
    P = len(X)
    C = np.zeros((P, P))
    for n in range(P):
        for m in range(P):
            if n != m:
                C[n, m] = dsi(X[n], X[m], max_disparity, mu)[1]
    return C
