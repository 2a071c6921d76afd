"""The posture filter: reject predictions outside the action's learnt variation
(thesis §5.3.3, eq. 5.7)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from aspace_jax.prior.action_model import ActionModel
from aspace_jax.prior.frame_index import at_position, free_dims


def accept(model: ActionModel, phi, nxt, k, b_filt: int):
    """Accept iff |φ′_j − ψ̄_{i+1,j}| < k · σ_{i+1,j} for every j < b_filt (eq. 5.7).

    phi: (M,b) predictions; nxt: (M,) the successor i+1 of each matched window;
    k: () width in standard deviations; b_filt: static number of leading aSpace
    dimensions checked (0 accepts everything, the NPFT).  -> (M,) bool.

    The inequality is strict as in the thesis, so a dimension with σ = 0 rejects every
    prediction (k tiny behaves the same); NaN predictions are rejected.  The directions
    an action does not move in (`frame_index.free_dims`: they follow ψ̄) are not
    checked.
    """
    b_filt = int(b_filt)
    if b_filt == 0:
        return jnp.ones(phi.shape[:-1], dtype=bool)
    dev = jnp.abs(phi[..., :b_filt] - model.mean[nxt, :b_filt])
    return _all_inside(model, dev < k * model.sigma[nxt, :b_filt], nxt, b_filt)


def _all_inside(model: ActionModel, inside, i, b_filt: int):
    """Every checked direction inside its bound, those that frame i's action does not
    move in excepted.  inside (M,b_filt) bool -> (M,) bool."""
    free = free_dims(model, i)
    if free is not None:
        inside = inside | ~free[..., :b_filt]
    return jnp.all(inside, axis=-1)


def soft_accept_log(model: ActionModel, phi, nxt, k, b_filt: int, temperature: float):
    """Smooth stand-in for eq. 5.7 (differentiable training only): Σ_{j<b_filt} log
    sigmoid((k − |φ′_j − ψ̄_{i+1,j}|/σ_{i+1,j}) / τ).  phi (M,b), nxt (M,) -> (M,) log
    factor.  τ in standard deviations; τ → 0 recovers the indicator of eq. 5.7 as an
    importance weight instead of a redraw."""
    b_filt = int(b_filt)
    if b_filt == 0:
        return jnp.zeros(phi.shape[:-1], phi.dtype)
    sigma = jnp.maximum(model.sigma[nxt, :b_filt], jnp.finfo(phi.dtype).tiny)
    # a smooth |x| keeps the gradient finite where a prediction sits on the mean
    dev = jnp.sqrt((phi[..., :b_filt] - model.mean[nxt, :b_filt]) ** 2 + 1e-12) / sigma
    return jnp.sum(jax.nn.log_sigmoid((k - dev) / temperature), axis=-1)


def accept_at(model: ActionModel, phi, position, k, b_filt: int):
    """eq. 5.7 at a position between frames (a playback rate's step,
    `dynamics.propagate_rate`): ψ̄ and σ interpolated there.  position: (i0, i1, w)
    each (M,).  -> (M,) bool; NaN predictions are rejected."""
    b_filt = int(b_filt)
    if b_filt == 0:
        return jnp.ones(phi.shape[:-1], dtype=bool)
    i0, i1, w = position
    mean = at_position(model.mean[:, :b_filt], i0, i1, w)
    sigma = at_position(model.sigma[:, :b_filt], i0, i1, w)
    return _all_inside(model, jnp.abs(phi[..., :b_filt] - mean) < k * sigma, i0, b_filt)


def nearest_inside(model: ActionModel, phi, nxt, k, b_filt: int):
    """The posture nearest to each prediction that eq. 5.7 bounds: the checked
    coordinates moved into the band ψ̄_{i+1,j} ± k·σ_{i+1,j} (a few ulps inside, the
    inequality being strict), the others as they are.  The fallback of a slot the redraws
    could not fill (`rejection.redraw_until_accepted`): a posture the prior admits, so a
    frame that rejects nearly everything does not hand on predictions the next frame's
    filter rejects again.  phi (M,b); nxt (M,) frames.  -> (M,b).  A direction with σ = 0
    clamps to ψ̄ (which the strict inequality still rejects); NaN stays NaN."""
    b_filt = int(b_filt)
    if b_filt == 0:
        return phi
    mean = model.mean[nxt, :b_filt]
    width = k * model.sigma[nxt, :b_filt]
    # a margin of a few ulps of the numbers involved, so that ψ̄ ± half, once rounded,
    # still passes eq. 5.7's strict test
    half = jnp.maximum(width - 8 * jnp.finfo(phi.dtype).eps * (jnp.abs(mean) + width), 0)
    moved = jnp.clip(phi[..., :b_filt], mean - half, mean + half)
    free = free_dims(model, nxt)
    if free is not None:  # directions the frame's action does not move in are not checked
        moved = jnp.where(free[..., :b_filt], moved, phi[..., :b_filt])
    return phi.at[..., :b_filt].set(moved)
