"""Plain NumPy twins of aspace_jax.prior.action_model and aspace_jax.prior.matching (loops, no
vectorisation).  Junction smoothing uses scipy's CubicSpline as an independent spline."""

import math

import numpy as np
from scipy.interpolate import CubicSpline


def _unit(v):
    n = math.sqrt(float(v @ v))
    return v / n if n > 0 else np.zeros_like(v)


def mean_perf(X):
    P, F, b = X.shape
    m = np.zeros((F, b))
    for t in range(F):
        for p in range(P):
            m[t] += X[p, t]
        m[t] /= P
    return m


def smooth_junction(mean, k):
    """Frames F-k..F+k-1 (mod F) of a cyclic mean replaced by the natural spline through
    frames F-2k..F-k-1 and F+k..F+2k-1 of its periodic extension."""
    mean = np.array(mean, float)
    F = mean.shape[0]
    if k == 0:
        return mean
    anchors = [F - 2 * k + i for i in range(k)] + [F + k + i for i in range(k)]
    spline = CubicSpline(np.array(anchors, float), mean[[a % F for a in anchors]], bc_type="natural")
    for t in range(F - k, F + k):
        mean[t % F] = spline(float(t))
    return mean


def sigma(X):
    P, F, b = X.shape
    m = mean_perf(X)
    s = np.zeros((F, b))
    for t in range(F):
        for j in range(b):
            acc = 0.0
            for p in range(P):
                acc += (X[p, t, j] - m[t, j]) ** 2
            s[t, j] = math.sqrt(acc / P)
    return s


def direction(mean, d, cyclic):
    F, b = mean.shape
    out = np.zeros((F, b))
    for t in range(F):
        acc = np.zeros(b)
        if cyclic:
            for j in range(t - d + 1, t + 1):
                acc += _unit(mean[j % F] - mean[(j - 1) % F])
            acc /= d
        else:
            js = [j for j in range(t - d + 1, t + 1) if j >= 1] or [1]
            for j in js:
                acc += _unit(mean[j] - mean[j - 1])
            acc /= len(js)
        out[t] = _unit(acc)
    return out


def _reg(S, shrinkage, ridge, eps_scale, floor):
    b = S.shape[0]
    out = (1 - shrinkage) * S.copy()
    for j in range(b):
        out[j, j] += shrinkage * S[j, j] + ridge * eps_scale + floor
    return out


def noise_cov(X, cyclic, shrinkage=0.1, ridge=1e-3, floor=0.0):
    """Σ_t of eq. 4.28-4.29 for the step arriving at t, with the mean velocity included
    explicitly (it must cancel)."""
    P, F, b = X.shape
    m = mean_perf(X)
    S = np.zeros((F, b, b))
    for t in range(F):
        errs = []
        for p in range(P):
            if t >= 1:
                pred = X[p, t - 1] + (m[t] - m[t - 1])
                errs.append(X[p, t] - pred)
            elif cyclic:
                best, bd = None, np.inf
                for q in range(P):
                    dd = float(np.sum((X[q, 0] - X[p, F - 1]) ** 2))
                    if dd < bd:
                        best, bd = q, dd
                pred = X[p, F - 1] + (m[0] - m[F - 1])
                errs.append(X[best, 0] - pred)
            else:
                pred = X[p, 0] + (m[1] - m[0])
                errs.append(X[p, 1] - pred)
        E = np.array(errs)
        mu = E.mean(axis=0)
        for p in range(P):
            S[t] += np.outer(E[p] - mu, E[p] - mu)
        S[t] /= P
    scale = np.mean([S[t, j, j] for t in range(F) for j in range(b)])
    return np.array([_reg(S[t], shrinkage, ridge, scale, floor) for t in range(F)])


def generic_cov(seqs, shrinkage=0.1, ridge=1e-3, floor=0.0):
    errs = []
    for x in seqs:
        for t in range(1, len(x) - 1):
            errs.append(x[t + 1] - (2 * x[t] - x[t - 1]))
    E = np.array(errs)
    mu = E.mean(axis=0)
    b = E.shape[1]
    S = np.zeros((b, b))
    for e in E:
        S += np.outer(e - mu, e - mu)
    S /= len(E)
    scale = np.mean(np.diag(S))
    return _reg(S, shrinkage, ridge, scale, floor)


def log_similarity(mean, direction_, eigvals, history, cyclic, alpha):
    F, b = mean.shape
    d = history.shape[0]
    steps = np.zeros(b)
    for k in range(1, d):
        steps += _unit(history[k] - history[k - 1])
    v_phi = _unit(steps / max(d - 1, 1))
    out = np.zeros(F)
    for i in range(F):
        D = 0.0
        for k in range(d):
            j = i - d + 1 + k
            j = j % F if cyclic else max(j, 0)
            D += math.sqrt(sum((mean[j, c] - history[k, c]) ** 2 / eigvals[c] for c in range(b)))
        cos = float(direction_[i] @ v_phi)
        out[i] = -D + alpha * math.log(max((cos + 1) / 2, np.finfo(float).tiny))
    return out
