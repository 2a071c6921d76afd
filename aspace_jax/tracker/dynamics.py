"""Prediction: probabilistic match (eq. 5.4-5.5) and the learnt dynamics (eq. 5.6), plus
the generic constant-velocity model of §6.3.4.

Every random kernel takes its draws explicitly (uniforms, standard normals) so it can
be compared exactly with a NumPy reference; the filter draws them from its key.

Why the matching CDF is computed once per frame: the window matched for a selected
particle depends only on that particle and on the shared history (eq. 5.4), not on
the round of the rejection loop.  So the N×F similarities of the *current* particles
(every possible parent) are computed once per frame, turned into per-row cumulative
sums, and each prediction — first try or redraw after a rejection — only draws a
parent, a uniform and a binary search in that parent's row (O(log F)).  That is the
same distribution as re-matching each selected particle from scratch, at a fraction
of the cost.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from aspace_jax import matching
from aspace_jax.action_model import ActionModel, normalise, successor, unit_steps


def match_log_s(model: ActionModel, history, particles, alpha, shared=None):
    """log s_i of eq. 5.4 for N particles completing the same history.  -> (N,F).

    The same quantity as `matching.log_similarity_split` (tests check they agree),
    arranged for speed: the particle's own Mahalanobis distance to ψ̄_i is expanded as
    ‖φ̃‖² − 2 φ̃·ψ̃_i + ‖ψ̃_i‖² (φ̃ = φ/√λ), one (N,b)×(b,F) matmul instead of an
    (N,F,b) broadcast; the direction term is a second matmul.  The shared history
    part comes from `matching.window_terms` (once per frame).
    """
    if shared is None:
        shared = matching.window_terms(model, history)  # (F,)
    dtype = particles.dtype
    inv_sd = jax.lax.rsqrt(model.space.eigvals).astype(dtype)
    p = particles * inv_sd
    mu = model.mean.astype(dtype) * inv_sd  # (F,b)
    d2 = jnp.sum(p * p, axis=-1, keepdims=True) - 2.0 * (p @ mu.T) + jnp.sum(mu * mu, axis=-1)[None, :]
    own = jnp.sqrt(jnp.maximum(d2, 0.0) + 1e-30)  # as aspace.mahalanobis
    # v_Φ: normalised mean of the d−1 unit steps of Φ, the last one per particle
    past_steps = jnp.sum(unit_steps(history), axis=-2)  # (b,)
    last = unit_steps(jnp.stack([jnp.broadcast_to(history[-1], particles.shape), particles], axis=-2))[:, 0]
    v_phi = normalise((past_steps[None, :] + last) / history.shape[-2])
    cos = v_phi @ model.direction.astype(dtype).T  # (N,F)
    tiny = jnp.finfo(dtype).tiny
    return -(shared.astype(dtype)[None, :] + own) + alpha * jnp.log(jnp.maximum((cos + 1.0) / 2.0, tiny))


def _cumsum_rows(w):
    """Row-wise cumulative sum by a triangular matmul (faster than lax.cumsum on CPU
    for F of a few hundred).  (N,F) -> (N,F)."""
    F = w.shape[-1]
    return w @ jnp.triu(jnp.ones((F, F), w.dtype))


def match_cdf(model: ActionModel, history, particles, alpha):
    """Per-particle cumulative match weights (eq. 5.4-5.5).

    history: (d−1,b) past estimates, oldest first; particles: (N,b) the candidates φ_n.
    -> (N,F) row-wise cumulative sums of s_i·c_n (last column > 0) for some positive
    per-row constant c_n, which does not change the distribution of eq. 5.5.

    s_i ≤ 1 (eq. 5.4 is a product of two factors in [0,1]), so exp(log s) cannot
    overflow and is used directly (one pass, no row maximum).  If any row underflows
    (total below 1e-30, a particle far from every window), the whole table is
    recomputed with each row scaled by its maximum (log-sum-exp), and a row with no
    finite log s (NaN input) becomes uniform over the F windows.
    """
    log_s = match_log_s(model, history, particles, alpha)
    log_s = jnp.where(jnp.isnan(log_s), -jnp.inf, log_s)
    cdf = _cumsum_rows(jnp.exp(log_s))

    def rescaled(_):
        m = jnp.max(log_s, axis=-1, keepdims=True)
        ok = jnp.isfinite(m)
        w = jnp.where(ok, jnp.exp(log_s - jnp.where(ok, m, 0.0)), 1.0)
        return _cumsum_rows(w)

    return jax.lax.cond(jnp.any(cdf[:, -1] < 1e-30), rescaled, lambda _: cdf, None)


def sample_rows(cdf, rows, u):
    """Inverse-CDF draw in chosen rows of a cumulative table (eq. 5.5).

    cdf: (N,F) row-wise non-decreasing, last column > 0; rows: (M,) int row of each
    draw; u: (M,) uniforms in [0,1).  -> (M,) int32 i with P(i) ∝ cdf[r,i] − cdf[r,i−1],
    i.e. the smallest i with cdf[r,i] > u·cdf[r,F−1] (np.searchsorted side='right').

    A branch-free binary search with ceil(log2 F) gathers per draw, so no (M,F) row
    copy is made.
    """
    N, F = cdf.shape
    flat = cdf.reshape(-1)
    base = rows.astype(jnp.int32) * F
    target = u * flat[base + (F - 1)]
    lo = jnp.zeros_like(base)
    hi = jnp.full_like(base, F - 1)
    for _ in range(max(1, math.ceil(math.log2(F)))):
        mid = (lo + hi) // 2
        right = flat[base + mid] <= target  # answer lies above mid
        lo = jnp.where(right, mid + 1, lo)
        hi = jnp.where(right, hi, mid)
    return jnp.minimum(lo, F - 1)


def propagate(model: ActionModel, phi, i, z, noise_scale):
    """Learnt dynamics (eq. 5.6): φ′ = φ + (ψ̄_{i+1} − ψ̄_i) + noise_scale · L_{i+1} z.

    phi: (M,b) selected particles; i: (M,) matched windows; z: (M,b) standard normals
    (L_{i+1} the Cholesky factor of Σ_{i+1}, so L z ~ η(Σ_{i+1})).
    -> (φ′ (M,b), i+1 (M,) the successor index used by the posture filter).
    """
    nxt = successor(model, i)
    step = model.mean[nxt] - model.mean[i]
    noise = jnp.einsum("mij,mj->mi", model.noise_chol[nxt], z)
    return phi + step + noise_scale * noise, nxt


def generic_chol(model: ActionModel):
    """Cholesky factor of the generic PF's fixed noise covariance (§6.3.4).  -> (b,b)."""
    return jnp.linalg.cholesky(model.generic_cov)


def propagate_generic(phi, velocity, chol, z, noise_scale):
    """Generic PF (§6.3.4): constant velocity per parameter + fixed Gaussian noise.

    phi: (M,b); velocity: (b,) φ̂_{t−1} − φ̂_{t−2}, the velocity of the last two
    estimates (the thesis does not say where the velocity comes from; the estimates are
    what eq. 4.29's constant-velocity errors were learnt on, and they keep the velocity
    free of the particles' own diffusion); chol: (b,b) Cholesky of `generic_cov`;
    z: (M,b) standard normals.  -> (M,b).
    """
    return phi + velocity + noise_scale * (z @ chol.T)


def draw_normals(key, shape, dtype):
    """Standard normals for η (kept here so the filter and its tests draw alike)."""
    return jax.random.normal(key, shape, dtype=dtype)
