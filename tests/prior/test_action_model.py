"""Action model Γ (eq. 4.25-4.30, `action_model.learn`) against the NumPy twin."""

import jax
import numpy as np
import pytest

from aspace_jax.prior import action_model as am
from tests.prior.helpers import make_space, performances
from tests.reference import model_ref as ref


@pytest.mark.parametrize("cyclic", [True, False])
def test_learn_matches_reference(cyclic):
    X = performances()
    space = make_space(X.shape[-1])
    d = 5
    m = am.learn(X, space, d=d, cyclic=cyclic, junction=0)
    floor = 1e-12 * float(np.mean(space.eigvals))
    np.testing.assert_allclose(m.mean, ref.mean_perf(X), atol=1e-10, rtol=0)
    np.testing.assert_allclose(m.sigma, ref.sigma(X), atol=1e-10, rtol=0)
    np.testing.assert_allclose(m.direction, ref.direction(ref.mean_perf(X), d, cyclic), atol=1e-10, rtol=0)
    np.testing.assert_allclose(m.noise_cov, ref.noise_cov(X, cyclic, floor=floor), atol=1e-10, rtol=0)
    np.testing.assert_allclose(m.generic_cov, ref.generic_cov(list(X), floor=floor), atol=1e-10, rtol=0)
    np.testing.assert_allclose(
        np.asarray(m.noise_chol) @ np.swapaxes(np.asarray(m.noise_chol), -1, -2), m.noise_cov, atol=1e-10
    )
    assert bool(m.cyclic) == cyclic and int(m.d) == d
    np.testing.assert_allclose(np.linalg.norm(m.direction, axis=-1), 1.0, atol=1e-12)


def test_generic_from_raw_sequences():
    X = performances()
    space = make_space(X.shape[-1])
    rng = np.random.default_rng(3)
    raw = [rng.normal(size=(n, X.shape[-1])) for n in (12, 20, 3)]
    m = am.learn(X, space, d=5, generic_from=raw)
    floor = 1e-12 * float(np.mean(space.eigvals))
    np.testing.assert_allclose(m.generic_cov, ref.generic_cov(raw, floor=floor), atol=1e-10, rtol=0)


def test_rank_deficient_is_positive_definite():
    # P = 2 and P = 1 performances in b = 6: the sample covariances have rank ≤ 1 and 0
    for P in (1, 2):
        X = performances(P=P, F=30, b=6)
        m = am.learn(X, make_space(6), d=10)
        assert np.all(np.linalg.eigvalsh(np.asarray(m.noise_cov)) > 0)
        assert np.all(np.linalg.eigvalsh(np.asarray(m.generic_cov)) > 0)
        assert np.all(np.isfinite(m.noise_chol))


def test_junction_smoothing():
    X = performances(P=5, F=60, b=3)
    X[:, -3:] += 0.5  # a step at the junction
    m0 = am.learn(X, make_space(3), d=5, junction=0)
    m = am.learn(X, make_space(3), d=5, junction=4)
    changed = np.any(np.abs(np.asarray(m.mean) - np.asarray(m0.mean)) > 0, axis=-1)
    assert set(np.flatnonzero(changed)) <= set(range(4)) | set(range(56, 60))
    # the wrap step ψ̄_0 − ψ̄_{F−1} is no longer a jump
    jump0 = np.linalg.norm(np.asarray(m0.mean)[0] - np.asarray(m0.mean)[-1])
    jump = np.linalg.norm(np.asarray(m.mean)[0] - np.asarray(m.mean)[-1])
    assert jump < 0.5 * jump0
    # sigma is the std around the plain mean, unaffected by smoothing
    np.testing.assert_allclose(m.sigma, m0.sigma)
    # a smooth periodic sequence barely changes
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    mean = np.stack([np.sin(t), np.cos(2 * t)], -1)
    np.testing.assert_allclose(am.smooth_junction(mean, 5), mean, atol=1e-3)


@pytest.mark.parametrize("k", [1, 2, 4, 15])
def test_smooth_junction_matches_scipy(k):
    X = performances(P=5, F=60, b=3)
    X[:, -3:] += 0.5
    mean = ref.mean_perf(X)
    np.testing.assert_allclose(am.smooth_junction(mean, k), ref.smooth_junction(mean, k), rtol=1e-12, atol=1e-12)
    m = am.learn(X, make_space(3), d=5, junction=k)
    smoothed = ref.smooth_junction(mean, k)
    np.testing.assert_allclose(m.mean, smoothed, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(m.direction, ref.direction(smoothed, 5, True), atol=1e-10, rtol=0)


def test_smooth_junction_float64_without_x64():
    # learn is float64 NumPy throughout; the spline must not drop to JAX's float32 default
    mean = ref.mean_perf(performances(P=3, F=40, b=2))
    with jax.enable_x64(False):
        out = am.smooth_junction(mean, 5)
    assert out.dtype == np.float64
    np.testing.assert_allclose(out, ref.smooth_junction(mean, 5), rtol=1e-12, atol=1e-12)


def test_learn_errors():
    space = make_space(4)
    with pytest.raises(ValueError, match="b=3"):
        am.learn(performances(b=3), space)
    with pytest.raises(ValueError, match="performances"):
        am.learn(np.zeros((5, 4)), space)
