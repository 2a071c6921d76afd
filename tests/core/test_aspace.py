import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax.core import aspace, body
from aspace_jax.core.aspace import reconstruction_table
from aspace_jax.datasets import synthetic
from tests.reference import body_ref


@pytest.fixture(scope="module")
def postures():
    ms = synthetic.walker(seed=2, n_subjects=3, n_cycles=2)
    return np.concatenate([np.asarray(body.directions(m.joints)) for m in ms])


def test_fit_matches_reference(postures):
    sp = aspace.fit(postures, b=6)
    mean, V, w, wall = body_ref.pca(postures, 6)
    np.testing.assert_allclose(sp.mean, mean, atol=1e-12)
    np.testing.assert_allclose(sp.eigvals, w, rtol=1e-8)
    # eigenvectors equal up to sign
    for j in range(6):
        assert abs(abs(float(np.dot(sp.basis[:, j], V[:, j]))) - 1) < 1e-8
    np.testing.assert_allclose(sp.explained, w.sum() / wall.sum(), rtol=1e-10)


def test_var_selects_smallest_b(postures):
    sp = aspace.fit(postures, var=0.9)
    curve = np.asarray(aspace.explained_curve(sp))
    assert curve[sp.b - 1] >= 0.9 > (curve[sp.b - 2] if sp.b > 1 else 0)


def test_project_reconstruct_roundtrip(postures):
    full = aspace.fit(postures, b=36)
    x = aspace.project(full, postures)
    np.testing.assert_allclose(aspace.reconstruct(full, x), postures, atol=1e-9)
    sp = aspace.truncate(full, 3)
    rec = np.asarray(aspace.reconstruct(sp, aspace.project(sp, postures))).reshape(-1, 12, 3)
    np.testing.assert_allclose(np.linalg.norm(rec, axis=-1), 1.0, atol=1e-12)


def test_mahalanobis(postures):
    sp = aspace.fit(postures, b=4)
    x, y = np.asarray(aspace.project(sp, postures[:5])), np.asarray(aspace.project(sp, postures[5:10]))
    ref = np.array([np.sqrt(sum((a[j] - c[j]) ** 2 / float(sp.eigvals[j]) for j in range(4))) for a, c in zip(x, y)])
    np.testing.assert_allclose(aspace.mahalanobis(sp, x, y), ref, rtol=1e-10)
    np.testing.assert_allclose(aspace.mahalanobis(sp, x, y, squared=True), ref**2, rtol=1e-10)
    g = jax.grad(lambda a: aspace.mahalanobis(sp, a, a))(jnp.asarray(x[0]))
    assert np.all(np.isfinite(g))


def test_bad_input():
    with pytest.raises(ValueError, match=r"postures: expected shape"):
        aspace.fit(np.zeros((10, 35)))
    with pytest.raises(ValueError, match="NaN"):
        aspace.fit(np.full((10, 36), np.nan))
    with pytest.raises(ValueError, match="b:"):
        aspace.fit(np.random.default_rng(0).normal(size=(50, 36)), b=40)


def test_save_load(tmp_path, postures):
    sp = aspace.fit(postures, b=5)
    p = tmp_path / "a.npz"
    aspace.save(sp, p)
    back = aspace.load(p)
    for f in aspace.ASpace._fields:
        np.testing.assert_array_equal(getattr(back, f), getattr(sp, f))
    np.savez(tmp_path / "bad.npz", kind=np.array("model"))
    with pytest.raises(ValueError, match=r"bad\.npz: field 'kind'"):
        aspace.load(tmp_path / "bad.npz")


def test_reconstruction_table_monotone():
    ms = synthetic.walker(seed=3, n_subjects=2, n_cycles=2)
    tab = reconstruction_table([m.joints for m in ms], bs=range(1, 8))
    assert np.all(np.diff(tab["explained"]) >= 0)
    assert tab["error_mm"][-1] < tab["error_mm"][0]
    assert tab["error_mm"][-1] < 20.0
