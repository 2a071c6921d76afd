"""Small synthetic inputs of the prior's tests: an aSpace with a random orthonormal basis
and sinusoidal performances with noise, (P, F, b)."""

import jax.numpy as jnp
import numpy as np

from aspace_jax.core.aspace import ASpace


def make_space(b, seed=0):
    """An ASpace of b directions: a random orthonormal basis, sorted eigenvalues."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(36, 36)))
    w = np.sort(rng.uniform(0.1, 2.0, size=36))[::-1]
    return ASpace(
        mean=jnp.asarray(rng.normal(size=36)),
        basis=jnp.asarray(Q[:, :b]),
        eigvals=jnp.asarray(w[:b]),
        explained=jnp.asarray(w[:b].sum() / w.sum()),
        all_eigvals=jnp.asarray(w),
    )


def performances(P=7, F=40, b=4, seed=1):
    """P noisy copies of a smooth cyclic curve of F frames in b dimensions, (P, F, b)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, F, endpoint=False)
    base = np.stack([np.cos((j + 1) * t + j) for j in range(b)], axis=-1)
    return base[None] + 0.1 * rng.normal(size=(P, F, b))
