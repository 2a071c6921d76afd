"""Plain NumPy twins of aspace_jax.core.body and aspace_jax.core.aspace (loops, no vectorisation)."""

import numpy as np

LIMBS = [(1, 2), (0, 3), (5, 8), (3, 4), (1, 11), (2, 13), (11, 12), (13, 14), (5, 6), (8, 9), (6, 7), (9, 10)]


def directions(X):
    T = X.shape[0]
    out = np.zeros((T, 36))
    for t in range(T):
        for l, (s, e) in enumerate(LIMBS):
            v = X[t, e] - X[t, s]
            out[t, 3 * l : 3 * l + 3] = v / np.sqrt(v @ v)
    return out


def forward(psi, lengths, root):
    T = psi.shape[0]
    J = np.zeros((T, 15, 3))
    for t in range(T):
        u = [psi[t, 3 * l : 3 * l + 3] * lengths[l] for l in range(12)]
        J[t, 0] = root[t]
        J[t, 1] = root[t] - u[0] / 2
        J[t, 2] = root[t] + u[0] / 2
        J[t, 3] = root[t] + u[1]
        J[t, 5] = J[t, 3] - u[2] / 2
        J[t, 8] = J[t, 3] + u[2] / 2
        J[t, 4] = J[t, 3] + u[3]
        for l, (s, e) in enumerate(LIMBS):
            if l >= 4:
                J[t, e] = J[t, s] + u[l]
    return J


def pca(X, b):
    mean = X.mean(axis=0)
    C = np.zeros((X.shape[1], X.shape[1]))
    for x in X:
        C += np.outer(x - mean, x - mean)
    C /= len(X)
    w, V = np.linalg.eig(C)
    w, V = np.real(w), np.real(V)
    o = np.argsort(-w)
    return mean, V[:, o[:b]], w[o[:b]], w[o]
