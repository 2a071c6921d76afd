"""Prediction: probabilistic match (eq. 5.4-5.5) and the learnt dynamics (eq. 5.6), plus
the generic constant-velocity model of §6.3.4.

Every random kernel takes its draws explicitly (uniforms, standard normals) so it can
be compared exactly with a NumPy reference; the filter draws them from its key.

Why the match table is computed once per frame (`match_weights`): the window matched
for a selected particle depends only on that particle and on the shared history (eq. 5.4), not on
the round of the rejection loop.  So the N×F similarities of the *current* particles
(every possible parent) are computed once per frame, turned into per-row cumulative
sums of blocks, and each prediction — first try or redraw after a rejection — only
draws a parent, a uniform and a search in that parent's row.  That is the
same distribution as re-matching each selected particle from scratch, at a fraction
of the cost.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp

from aspace_jax.prior import matching
from aspace_jax.prior.action_model import ActionModel
from aspace_jax.prior.frame_index import at_position, fractional_frames, free_dims, successor

_BLOCK = 16  # block width of the two-level row cumsum


def padded_windows(F: int) -> int:
    """Width of the padded match table (`match_weights`) for F windows."""
    return -(-int(F) // _BLOCK) * _BLOCK


def match_weights(model: ActionModel, history, particles, alpha, shared=None, fast: bool = True):
    """The per-frame match table in the form the filter samples from: per-row scaled
    weights w (N, padded_windows(F)) (zero in the padded columns) and the cumulative
    sums of their blocks of 16 columns, (N, padded_windows(F)/16).

    Each row is scaled by its maximum (log-sum-exp, no overflow or underflow); a row
    with no finite log s (NaN input) is NaN, and `sample_weights` treats it as uniform over the F
    windows.  No data-dependent
    branch, so the cost is the same inside vmap (where a lax.cond runs both branches).
    The full row cumsum is not formed: `sample_weights` finds the block from the block
    sums and sums the 16 weights of that block only (one contiguous row segment).

    The N×F part (`_weights_core`) has its own batching rule: under vmap over runs
    (`run_batch`) the R·N particles go through one flat (R·N,b)×(b,F) matmul instead of
    a batched one, which XLA's CPU backend runs about twice as fast.

    shared: (F,) `matching.window_terms(model, history)` if already computed.  The filter
    passes it in from the scan carry: computed in the same kernel, XLA fuses the
    window sums into the N×F loop and recomputes them for every particle.

    fast: use the custom batching rule (`jax.custom_batching.custom_vmap`, which has no
    differentiation rule); False computes the same table with plain vmappable and
    differentiable operations (the differentiable mode, on stop-gradient inputs).
    """
    F = model.mean.shape[-2]
    FP = padded_windows(F)
    dtype = particles.dtype
    if shared is None:
        shared = matching.window_terms(model, history)
    shared = jnp.pad(shared.astype(dtype), (0, FP - F), constant_values=jnp.inf)
    inv_sd = jax.lax.rsqrt(model.space.eigvals).astype(dtype)
    mu = jnp.pad(model.mean.astype(dtype) * inv_sd, ((0, FP - F), (0, 0)))  # (FP,b)
    dirs = jnp.pad(model.direction.astype(dtype), ((0, FP - F), (0, 0)))
    alpha = jnp.asarray(alpha, dtype)
    v = matching.v_phi(history, particles)
    if not fast:
        w, bc = _weights_rows(shared[None], v[None], (particles * inv_sd)[None], mu, dirs, alpha, F)
        return w[0], bc[0]
    return _weights_core(shared, v, particles * inv_sd, mu, dirs, alpha, F)


def _weights_rows(shared, v, p, mu, dirs, alpha, F: int):
    """The N×F work of `match_weights` for R runs at once, as flat matmuls.
    shared (R,FP); v, p (R,N,b); alpha () or (R,) -> w (R,N,FP), block cumsums (R,N,FP/16).

    The per-particle part (own distance and direction term) is formed on the flat
    (R·N,FP) table and the per-run shared part is subtracted after reshaping: XLA's CPU
    backend fuses that arrangement about twice as well as one (R,N,FP) expression."""
    R, N, b = p.shape
    FP = mu.shape[0]
    dtype = p.dtype
    pf = p.reshape(R * N, b)
    d2 = jnp.sum(pf * pf, axis=-1, keepdims=True) - 2.0 * (pf @ mu.T) + jnp.sum(mu * mu, axis=-1)[None, :]
    own = jnp.sqrt(jnp.maximum(d2, 0.0) + 1e-30)  # as aspace.mahalanobis
    cos = v.reshape(R * N, b) @ dirs.T
    a = jnp.repeat(alpha, N)[:, None] if jnp.ndim(alpha) else alpha
    part = -own + matching.log_cos_term(cos, a)
    log_s = part.reshape(R, N, FP) - shared[:, None, :]
    # a row with NaN (NaN particle or history) or no finite score gets a NaN max and so
    # NaN weights; `sample_weights` draws uniformly from such rows, which spares a
    # masking pass over the whole table
    m = jnp.max(log_s, axis=-1, keepdims=True)
    w = jnp.exp(log_s - m)
    # block cumsums straight from w by one (FP,B) 0/1 matmul (column b sums blocks ≤ b):
    # XLA's CPU reductions over a trailing axis of 16 are slow
    B = FP // _BLOCK
    upto = (jnp.arange(FP)[:, None] // _BLOCK <= jnp.arange(B)[None, :]).astype(dtype)
    return w, (w.reshape(R * N, FP) @ upto).reshape(R, N, B)


def _weights_core(shared, v, p, mu, dirs, alpha, F: int):
    return _weights_core_cv_F(F)(shared, v, p, mu, dirs, alpha)


@functools.lru_cache(maxsize=None)
def _weights_core_cv_F(F: int):
    @jax.custom_batching.custom_vmap
    def core(shared, v, p, mu, dirs, alpha):
        w, bc = _weights_rows(shared[None], v[None], p[None], mu, dirs, alpha, F)
        return w[0], bc[0]

    @core.def_vmap
    def rule(axis_size, in_batched, shared, v, p, mu, dirs, alpha):
        sb, vb, pb, mb, db, ab = in_batched
        R = axis_size
        if mb or db:  # a batch of models: plain vmap of the unbatched computation

            def one(s_, v_, p_, m_, d_, a_):
                w, bc = _weights_rows(s_[None], v_[None], p_[None], m_, d_, a_, F)
                return w[0], bc[0]

            out = jax.vmap(one, in_axes=tuple(0 if b_ else None for b_ in in_batched))(shared, v, p, mu, dirs, alpha)
            return out, (True, True)
        bcast = lambda a, b_, shape: a if b_ else jnp.broadcast_to(a, (R,) + shape)
        w, bc = _weights_rows(
            bcast(shared, sb, shared.shape), bcast(v, vb, v.shape), bcast(p, pb, p.shape), mu, dirs, alpha, F
        )
        return (w, bc), (True, True)

    return core


def sample_weights(w, bcum, rows, u, n_valid: int):
    """Inverse-CDF draw (eq. 5.5) in chosen rows of the table of `match_weights`: the
    smallest i with cdf[r,i] > u·cdf[r,F−1], cdf the row cumsum of w (np.searchsorted
    side='right').  w (N,FP), bcum (N,FP/16), rows (M,) int, u (M,) in [0,1).  -> (M,) int32 < n_valid.
    A row whose total is not a positive number (NaN input) gives i = floor(u·n_valid),
    a uniform draw over the real windows."""
    N, FP = w.shape
    B = bcum.shape[-1]
    rows = rows.astype(jnp.int32)
    bc = bcum[rows]  # (M,B)
    target = u * bc[:, -1]
    k = jnp.minimum(jnp.sum((bc <= target[:, None]).astype(jnp.int32), axis=-1), B - 1)
    off = jnp.where(k > 0, jnp.take_along_axis(bc, jnp.maximum(k - 1, 0)[:, None], axis=-1)[:, 0], 0.0)
    seg = w.reshape(N * B, _BLOCK)[rows * B + k]  # (M,16) the block's weights
    # a (16,16) triangular matmul: XLA's CPU cumsum (a reduce-window) is several times slower
    cs = seg @ jnp.triu(jnp.ones((_BLOCK, _BLOCK), seg.dtype)) + off[:, None]
    j = jnp.minimum(jnp.sum((cs <= target[:, None]).astype(jnp.int32), axis=-1), _BLOCK - 1)
    ok = bc[:, -1] > 0  # False for NaN
    uniform = jnp.floor(u * n_valid).astype(jnp.int32)
    return jnp.minimum(jnp.where(ok, k * _BLOCK + j, uniform), n_valid - 1).astype(jnp.int32)


def propagate(model: ActionModel, phi, i, z, noise_scale):
    """Learnt dynamics (eq. 5.6): φ′ = φ + (ψ̄_{i+1} − ψ̄_i) + noise_scale · L_{i+1} z.

    phi: (M,b) selected particles; i: (M,) matched windows; z: (M,b) standard normals
    (L_{i+1} the Cholesky factor of Σ_{i+1}, so L z ~ η(Σ_{i+1})).  In a model of
    several actions the directions that i+1's action does not move in are ψ̄_{i+1}'s
    (`action_model.Segments`, dims).
    -> (φ′ (M,b), i+1 (M,) the successor index used by the posture filter).
    """
    nxt = successor(model, i)
    step = model.mean[nxt] - model.mean[i]
    noise = jnp.einsum("mij,mj->mi", model.noise_chol[nxt], z)
    return _follow_mean(model, phi + step + noise_scale * noise, nxt, model.mean[nxt]), nxt


def _follow_mean(model: ActionModel, phi, i, target):
    """φ with the directions that frame i's action does not move in (`free_dims`) set
    to ``target`` (Ψ̄ there).  The Cholesky factor is lower triangular, so the free
    leading directions keep exactly the noise of their own marginal Σ.  (M,b) -> (M,b)."""
    free = free_dims(model, i)
    return phi if free is None else jnp.where(free, phi, target.astype(phi.dtype))


def propagate_rate(model: ActionModel, phi, i, rate, z, noise_scale):
    """Learnt dynamics played at a rate (eq. 5.6 with the step i → i+r):
    φ′ = φ + (ψ̄(i+r) − ψ̄_i) + noise_scale · √r · L(i+r) z.

    phi: (M,b); i: (M,) matched windows; rate: (M,) playback rates r; z: (M,b) standard
    normals.  ψ̄(i+r) and L(i+r) are interpolated linearly between frames inside i's
    action (`frame_index.fractional_frames`); one step at rate r spans r steps of the
    mean performance, whose errors are treated as independent (Σ·r, as
    `frame_rate.resample_rate`); an action's fixed directions are ψ̄(i+r)'s, as in
    `propagate`.  -> (φ′ (M,b), (i0, i1, w) the position reached)."""
    i0, i1, w = fractional_frames(model, i, rate)
    target = at_position(model.mean, i0, i1, w)
    chol = at_position(model.noise_chol, i0, i1, w)
    noise = jnp.einsum("mij,mj->mi", chol, z) * jnp.sqrt(rate)[:, None].astype(phi.dtype)
    return _follow_mean(model, phi + (target - model.mean[i]) + noise_scale * noise, i0, target), (i0, i1, w)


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
    """Standard normals for η (kept here so the filter and its tests draw alike).

    Drawn flat and reshaped: the same values as ``jax.random.normal(key, shape)`` (the
    counter-based threefry fills the flattened shape in order), but under vmap a 1-D
    draw runs about twice as fast on the CPU as a 2-D one."""
    return jax.random.normal(key, (math.prod(shape),), dtype=dtype).reshape(shape)
