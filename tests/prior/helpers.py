"""Small synthetic inputs of the prior's tests: an aSpace with a random orthonormal basis
and sinusoidal performances with noise, (P, F, b)."""

import numpy as np

from tests import helpers


def make_space(b, seed=0):
    """An ASpace of b directions: a random orthonormal basis, eigenvalues in [0.1, 2)."""
    return helpers.make_space(b, seed, low=0.1)


def performances(P=7, F=40, b=4, seed=1):
    """P noisy copies of a smooth cyclic curve of F frames in b dimensions, (P, F, b)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, F, endpoint=False)
    base = np.stack([np.cos((j + 1) * t + j) for j in range(b)], axis=-1)
    return base[None] + 0.1 * rng.normal(size=(P, F, b))
