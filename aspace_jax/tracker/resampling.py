"""Resampling by weight (Algorithm 5.1 step 1), in log space.

Every resampler is a `state.Resampler` (key, log_weights (N,), n -> indices (n,)) with a
twin that takes its uniform draws explicitly so it can be compared exactly with a NumPy
reference.  Weights are normalised by subtracting the maximum log weight (log-sum-exp);
when no weight is finite (all −inf or NaN) the weights are taken as uniform.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def normalise(log_weights):
    """Normalised weights π (eq. 5.3) from unnormalised log weights.  (N,) -> (N,).

    NaN counts as −inf; if no entry is finite the result is uniform (1/N), never NaN.
    """
    lw = jnp.where(jnp.isnan(log_weights), -jnp.inf, log_weights)
    m = jnp.max(lw)
    ok = jnp.isfinite(m)
    w = jnp.exp(lw - jnp.where(ok, m, 0.0))
    w = jnp.where(ok, w, 1.0)
    return w / jnp.sum(w)


def log_normalise(log_weights):
    """log π from unnormalised log weights (log-sum-exp; uniform if none is finite; NaN
    counts as −inf).  (N,) -> (N,).  The log-space twin of `normalise`, for gradients."""
    lw = jnp.where(jnp.isnan(log_weights), -jnp.inf, log_weights)
    ok = jnp.isfinite(jnp.max(lw))
    lw = jnp.where(ok, lw, 0.0)
    return lw - jax.nn.logsumexp(lw)


def log_mean_weight(log_weights):
    """log((1/N) Σ exp(log w)) — the log-likelihood increment.  (N,) -> ().

    NaN counts as −inf; −inf when no weight is finite (never NaN).
    """
    lw = jnp.where(jnp.isnan(log_weights), -jnp.inf, log_weights)
    return jax.nn.logsumexp(lw) - jnp.log(lw.shape[0])


def ess(log_weights):
    """Effective sample size 1/Σπ².  (N,) -> ()."""
    w = normalise(log_weights)
    return 1.0 / jnp.sum(w * w)


def _cdf(log_weights):
    """Unnormalised cumulative weights (N,), last entry > 0."""
    return jnp.cumsum(normalise(log_weights))


def multinomial_from_uniforms(log_weights, u):
    """Multinomial resampling by inverse CDF.  log_weights (N,), u (M,) in [0,1) ->
    indices (M,) with P(i) = π_i (thesis, Algorithm 5.1 step 1)."""
    return multinomial_from_cdf(_cdf(log_weights), u)


def multinomial_from_cdf(cdf, u):
    """As `multinomial_from_uniforms` with the cumulative weights (N,) precomputed (the
    rejection rounds reuse one table per frame)."""
    idx = jnp.searchsorted(cdf, u * cdf[-1], side="right")
    return jnp.clip(idx, 0, cdf.shape[0] - 1).astype(jnp.int32)


def cumulative(log_weights):
    """Cumulative normalised weights (N,) for `multinomial_from_cdf`."""
    return _cdf(log_weights)


def systematic_from_uniform(log_weights, u0, n: int):
    """Systematic resampling: one uniform u0 in [0,1), points (i + u0)/n.  -> (n,)."""
    cdf = _cdf(log_weights)
    pts = (jnp.arange(n, dtype=cdf.dtype) + u0) / n
    idx = jnp.searchsorted(cdf, pts * cdf[-1], side="right")
    return jnp.clip(idx, 0, log_weights.shape[0] - 1).astype(jnp.int32)


def multinomial(key, log_weights, n: int):
    """Multinomial resampling.  (key, (N,), n) -> (n,) indices."""
    return multinomial_from_uniforms(log_weights, jax.random.uniform(key, (n,), dtype=_dtype(log_weights)))


def systematic(key, log_weights, n: int):
    """Systematic resampling.  (key, (N,), n) -> (n,) indices."""
    return systematic_from_uniform(log_weights, jax.random.uniform(key, (), dtype=_dtype(log_weights)), n)


RESAMPLERS = {"multinomial": multinomial, "systematic": systematic}


def resample(key, log_weights, n: int, scheme: str = "multinomial"):
    """Resample n indices by weight with the named scheme ('multinomial'|'systematic')."""
    try:
        fn = RESAMPLERS[scheme]
    except KeyError:
        raise ValueError(f"resampling: expected one of {tuple(RESAMPLERS)}, got {scheme!r}") from None
    return fn(key, log_weights, n)


def _dtype(x):
    return x.dtype if jnp.issubdtype(x.dtype, jnp.floating) else jnp.result_type(float)
