"""Probabilistic matching (eq. 5.4-5.5) against the NumPy twin."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax.prior import action_model as am
from aspace_jax.prior import matching
from tests.prior.helpers import make_space, performances
from tests.reference import model_ref as ref

# one compile per shape instead of op-by-op dispatch keeps the suite fast
log_similarity = jax.jit(matching.log_similarity)


@pytest.fixture(scope="module", params=[True, False], ids=["cyclic", "noncyclic"])
def model(request):
    X = performances(P=6, F=48, b=5, seed=4)
    return am.learn(X, make_space(5, seed=2), d=10, cyclic=request.param)


def test_log_similarity_matches_reference(model):
    rng = np.random.default_rng(0)
    for scale in (0.1, 1.0, 3.0):
        h = np.asarray(model.mean)[rng.integers(0, 48)] + scale * rng.normal(size=(10, 5))
        got = log_similarity(model, h, 30.0)
        want = ref.log_similarity(
            np.asarray(model.mean),
            np.asarray(model.direction),
            np.asarray(model.space.eigvals),
            h,
            bool(model.cyclic),
            30.0,
        )
        np.testing.assert_allclose(got, want, atol=1e-10, rtol=1e-12)


def test_finite_far_away_and_opposite(model):
    far = 1e6 * np.ones((10, 5)) + np.arange(10)[:, None]
    ls = log_similarity(model, far)
    assert ls.shape == (48,) and np.all(np.isfinite(ls))
    # a history moving exactly against a window's direction: cos = −1 is clipped, still finite
    v = np.asarray(model.direction)[20]
    back = np.asarray(model.mean)[20] - np.arange(10)[::-1, None] * 0.0 - np.arange(10)[:, None] * 0.01 * v
    ls = log_similarity(model, back)
    assert np.all(np.isfinite(ls))
    # a standing-still history (no steps) is finite too
    still = np.repeat(np.asarray(model.mean)[:1], 10, axis=0)
    assert np.all(np.isfinite(log_similarity(model, still)))
    # and so is its gradient
    g = jax.jit(jax.grad(lambda h: matching.log_similarity(model, h).sum()))(jnp.asarray(still))
    assert np.all(np.isfinite(g))


def test_argmax_recovers_phase(model):
    mean = np.asarray(model.mean)
    F, d = mean.shape[0], 10
    idx = np.asarray(matching.window_indices(model, d))
    start = 0 if bool(model.cyclic) else d - 1  # clamped windows repeat ψ̄_0 (ambiguous)
    hist = jnp.asarray(mean[idx[start:]])  # (n,d,b): windows cut from Ψ̄ itself
    ls = jax.jit(jax.vmap(log_similarity, in_axes=(None, 0)))(model, hist)
    np.testing.assert_array_equal(np.argmax(ls, axis=-1), np.arange(start, F))


def test_split_equals_full(model):
    rng = np.random.default_rng(1)
    past = np.asarray(model.mean)[5:14] + 0.05 * rng.normal(size=(9, 5))
    particles = np.asarray(model.mean)[14] + 0.3 * rng.normal(size=(64, 5))
    shared = jax.jit(matching.window_terms)(model, past)
    split = jax.jit(matching.log_similarity_split)(model, shared, past, particles, 30.0)
    full = jax.jit(jax.vmap(lambda p: matching.log_similarity(model, jnp.concatenate([past, p[None]]), 30.0)))(
        particles
    )
    assert split.shape == (64, 48)
    # the same arithmetic; batching may reassociate sums by an ulp
    np.testing.assert_allclose(np.asarray(split), np.asarray(full), rtol=1e-13, atol=1e-13)
    # and so does op-by-op execution
    eager = matching.log_similarity_split(model, shared, past, particles, 30.0)
    np.testing.assert_allclose(eager, split, atol=1e-12, rtol=1e-12)


def test_sample_match_frequencies():
    rng = np.random.default_rng(2)
    log_s = jnp.asarray(rng.normal(scale=1.5, size=12) - 50.0)  # far from 0: log space matters
    n = 40000
    draws = matching.sample_match(jax.random.PRNGKey(0), jnp.broadcast_to(log_s, (n, 12)))
    assert draws.shape == (n,)
    freq = np.bincount(np.asarray(draws), minlength=12) / n
    p = np.asarray(matching.match_probabilities(log_s))
    se = np.sqrt(p * (1 - p) / n)
    assert np.all(np.abs(freq - p) < 4 * se)
