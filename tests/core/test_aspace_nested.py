"""`aspace.fit_nested`: an aSpace of groups, each later group in the residual of the
earlier ones."""

import numpy as np
import pytest

from aspace_jax.core import aspace


def test_fit_nested_keeps_the_first_groups_own_coordinates():
    rng = np.random.default_rng(17)
    g0 = rng.normal(size=(300, 36)) * np.linspace(2.0, 0.1, 36)
    g1 = rng.normal(size=(200, 36)) * np.linspace(0.1, 1.5, 36) + 0.5 * rng.normal(size=36)
    g2 = rng.normal(size=(150, 36)) * rng.uniform(0.1, 1.0, size=36) - 0.3
    b = (4, 3, 2)
    sp = aspace.fit_nested([g0, g1, g2], b)
    own = aspace.fit(g0, b=4)
    assert sp.b == 9
    Bm = np.asarray(sp.basis)
    np.testing.assert_allclose(Bm.T @ Bm, np.eye(9), atol=1e-10)
    np.testing.assert_allclose(Bm[:, :4].T @ Bm[:, 4:], 0.0, atol=1e-10)
    np.testing.assert_allclose(Bm[:, 4:7].T @ Bm[:, 7:], 0.0, atol=1e-10)
    np.testing.assert_allclose(sp.mean, own.mean, atol=1e-12)
    np.testing.assert_allclose(np.asarray(aspace.project(sp, g0))[:, :4], aspace.project(own, g0), atol=1e-10)
    np.testing.assert_allclose(sp.eigvals[:4], own.eigvals, rtol=1e-10)
    # each later group: the top eigen-directions of its uncentred residual second moment
    mu = g0.mean(axis=0)
    for g, lo, hi in ((g1, 4, 7), (g2, 7, 9)):
        U = Bm[:, :lo]
        r = (g - mu) - (g - mu) @ U @ U.T
        Mm = r.T @ r / len(g)
        w = np.sort(np.linalg.eigvalsh(Mm))[::-1][: hi - lo]
        np.testing.assert_allclose(sp.eigvals[lo:hi], w, rtol=1e-8)
        V = Bm[:, lo:hi]
        np.testing.assert_allclose(V.T @ Mm @ V, np.diag(w), atol=1e-8)
    with pytest.raises(ValueError, match="one count per group"):
        aspace.fit_nested([g0, g1], (4,))
