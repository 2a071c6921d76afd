"""Probabilistic matching of a motion history to the mean performance (thesis §5.3.1,
eq. 5.4-5.5).

log s_i = −D_M(Ψ̄_i, Φ) + α · log(((v_Ψ̄i · v_Φ) + 1) / 2)                  (eq. 5.4)

Decisions where the thesis leaves room:

- Ψ̄_i = (ψ̄_{i−d+1}, …, ψ̄_i).  Cyclic models wrap the indices modulo F; non-cyclic ones
  clamp them at 0 (so the first d−1 windows repeat ψ̄_0 at their start).
- D_M is the sum over the d postures of the (unsquared) Mahalanobis distances with the
  aSpace eigenvalues, as the thesis writes "the sum of the Mahalanobis distances"
  (`aspace.mahalanobis`).
- v_Ψ̄i is the model's learnt direction v_i (eq. 4.27, d steps ending at i); v_Φ is
  eq. 4.27 applied to the history itself: the normalised mean of its d−1 unit steps
  (the only steps inside Φ).  A history without motion has v_Φ = 0, so its term is
  α·log(1/2).
- (cos+1)/2 is clipped below at the dtype's smallest normal number, so opposite
  directions give a large negative but finite term.

The tracker matches N particles against all F windows each frame.  The history part
(the d−1 past estimates) is the same for every particle: `window_terms` computes it
once per frame, and `log_similarity_split` adds each particle's own terms.
`log_similarity` is defined through the split form, so both agree exactly.

A model of several actions (`combined.combine`) is matched over the union of its
actions' windows, each window inside its own action.  A window played at a rate r
(`window_postures`) holds Ψ̄ at i − (d−1−k)·r, interpolated between frames: it still
ends at ψ̄_i, so only the history part of eq. 5.4 changes with the rate.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from aspace_jax.core import aspace as aspace_mod
from aspace_jax.prior.action_model import ActionModel, normalise, unit_steps
from aspace_jax.prior.frame_index import at_position, fractional_frames, offset_frames

DEFAULT_ALPHA = 30.0


def window_indices(model: ActionModel, d: int):
    """Indices of the windows Ψ̄_i: row i is (i−d+1, …, i), wrapped if cyclic else
    clamped at 0 (inside each action of a model of several).  -> (F,d) int."""
    F = model.mean.shape[-2]
    if model.segments is None:
        raw = jnp.arange(F)[:, None] - (d - 1) + jnp.arange(d)[None, :]
        return jnp.where(model.cyclic, raw % F, jnp.maximum(raw, 0))
    return offset_frames(model, jnp.arange(F)[:, None], jnp.arange(d)[None, :] - (d - 1))


def window_postures(model: ActionModel, d: int, rate: float = 1.0):
    """The windows Ψ̄_i played at ``rate``: row i holds Ψ̄ at positions i − (d−1−k)·rate,
    k = 0..d−1 (interpolated linearly between frames, wrapped or clamped inside i's
    action), so the window ends at ψ̄_i whatever the rate.  -> (F,d,b)."""
    F = model.mean.shape[-2]
    if float(rate) == 1.0:
        return model.mean[window_indices(model, d)]
    off = (jnp.arange(d) - (d - 1)).astype(model.mean.dtype) * float(rate)
    i0, i1, w = fractional_frames(model, jnp.broadcast_to(jnp.arange(F)[:, None], (F, d)), off[None, :])
    return at_position(model.mean, i0, i1, w)


def window_terms(model: ActionModel, past, rate: float = 1.0):
    """Shared part of D_M for one frame: Σ_{k<d−1} D_M(ψ̄_{i−d+1+k}, φ̂_k) for every i
    (the window played at ``rate``: `window_postures`).

    past: (d−1,b) the last d−1 estimates, oldest first.  -> (F,).  (eq. 5.4)"""
    past = jnp.asarray(past)
    d = past.shape[-2] + 1
    # the Mahalanobis distances of aspace.mahalanobis, summed over the b axis laid out
    # first: XLA's CPU backend vectorises along the long (F,d−1) axes, not a trailing b
    inv_sd = jax.lax.rsqrt(model.space.eigvals)
    if float(rate) == 1.0:
        idx = window_indices(model, d)[:, : d - 1]  # (F,d−1)
        win = (model.mean * inv_sd).T[:, idx]  # (b,F,d−1)
    else:
        win = jnp.moveaxis(window_postures(model, d, rate)[:, : d - 1] * inv_sd, -1, 0)
    diff = win - (past * inv_sd).T[:, None, :]
    d2 = jnp.sum(diff * diff, axis=0)
    return jnp.sum(jnp.sqrt(jnp.maximum(d2, 0.0) + 1e-30), axis=-1)


def log_cos_term(cos, alpha):
    """α · log(((cos)+1)/2) of eq. 5.4, finite at cos = −1 (clipped at the dtype's
    smallest normal number).  The one place this term is written."""
    tiny = jnp.finfo(jnp.result_type(cos)).tiny
    return alpha * jnp.log(jnp.maximum((cos + 1.0) / 2.0, tiny))


def v_phi(past, particles):
    """v_Φ of eq. 5.4 for each particle: the normalised mean of the d−1 unit steps of
    Φ = (past, φ_n); only the last step depends on the particle.  past (d−1,b),
    particles (N,b) -> (N,b).  A history without motion gives 0."""
    past_steps = jnp.sum(unit_steps(past), axis=-2)  # (b,), zero when d ≤ 2
    if past.shape[-2] == 0:
        return normalise(jnp.zeros_like(particles))
    last = unit_steps(jnp.stack([jnp.broadcast_to(past[-1], particles.shape), particles], axis=-2))[:, 0]
    return normalise((past_steps[None, :] + last) / past.shape[-2])


def log_similarity_split(model: ActionModel, shared, past, particles, alpha=DEFAULT_ALPHA):
    """log s_i for N particles completing the same history (eq. 5.4).

    shared: (F,) from `window_terms(model, past)`; past: (d−1,b) oldest first;
    particles: (N,b) the candidate current postures φ_n.  -> (N,F).  The primitive
    form; the tracker's match table (`tracker.dynamics.match_weights`) is the same
    quantity in a fast layout."""
    past = jnp.asarray(past)
    particles = jnp.asarray(particles)
    # the particle's own distance to ψ̄_i, the last posture of every window
    own = aspace_mod.mahalanobis(model.space, model.mean[None, :, :], particles[:, None, :])  # (N,F)
    cos = v_phi(past, particles) @ model.direction.T  # (N,F)
    return -(shared[None, :] + own) + log_cos_term(cos, alpha)


def log_similarity(model: ActionModel, history, alpha=DEFAULT_ALPHA):
    """log s_i of a history Φ = (φ_1..φ_d) against every window Ψ̄_i (eq. 5.4).

    history: (d,b) oldest first.  -> (F,).  Vmappable over histories."""
    history = jnp.asarray(history)
    past = history[:-1]
    return log_similarity_split(model, window_terms(model, past), past, history[-1:], alpha)[0]


def sample_match(key, log_s):
    """Draw a window index i ∝ s_i in log space (eq. 5.5).  log_s (…,F) -> (…,) int."""
    return jax.random.categorical(key, log_s, axis=-1)


def match_probabilities(log_s):
    """p(Ψ̄_i | Φ) = s_i / Σ s (eq. 5.5), computed with log-sum-exp.  (…,F) -> (…,F)."""
    return jax.nn.softmax(log_s, axis=-1)
