"""Frame indices of the mean performance Ψ̄ inside each frame's own action (thesis §4.4,
§5.3): the successor t+1 and predecessor t−1 of eq. 4.27-4.29 and 5.6, a move by whole
or fractional frames (a playback rate's step), and which action a frame belongs to and
which aSpace directions it moves in.

A model of one action wraps t+1 at F when cyclic and stops at F−1 otherwise; a model of
several (`combined.combine`) does the same inside the frames of each action
(`action_model.Segments`), never running into the next action's.
"""

from __future__ import annotations

import jax.numpy as jnp

from aspace_jax.prior.action_model import ActionModel


def frame_segments(model: ActionModel, i):
    """(start, length, cyclic) of the action each frame index i belongs to.  i (…,) int
    -> three arrays shaped like i (one action: 0, F and the model's ``cyclic``)."""
    F = model.mean.shape[-2]
    i = jnp.asarray(i)
    if model.segments is None:
        return jnp.zeros_like(i), jnp.full_like(i, F), jnp.broadcast_to(model.cyclic, i.shape)
    a = model.segments.action[i]
    return model.segments.start[a], model.segments.length[a], model.segments.cyclic[a]


def offset_frames(model: ActionModel, i, k):
    """Frame i moved by k (int) frames inside its own action: wrapped if that action is
    cyclic, else clamped at its first and last frames.  i, k broadcastable -> int."""
    i = jnp.asarray(i)
    s, L, c = frame_segments(model, i)
    loc = i - s + k
    return s + jnp.where(c, loc % L, jnp.clip(loc, 0, L - 1))


def successor(model: ActionModel, i):
    """Index of the posture after i in Ψ̄: (i+1) mod F if cyclic, else min(i+1, F−1)
    (inside i's own action for a model of several)."""
    F = model.mean.shape[-2]
    i = jnp.asarray(i)
    if model.segments is None:
        return jnp.where(model.cyclic, (i + 1) % F, jnp.minimum(i + 1, F - 1))
    return offset_frames(model, i, 1)


def predecessor(model: ActionModel, i):
    """Index of the posture before i in Ψ̄: (i−1) mod F if cyclic, else max(i−1, 0)
    (inside i's own action for a model of several)."""
    F = model.mean.shape[-2]
    i = jnp.asarray(i)
    if model.segments is None:
        return jnp.where(model.cyclic, (i - 1) % F, jnp.maximum(i - 1, 0))
    return offset_frames(model, i, -1)


def fractional_frames(model: ActionModel, i, offset):
    """Frame i moved by a real ``offset`` (a playback rate's step) inside its action:
    the two frames around the new position and the weight of the second.
    i (…,) int, offset broadcastable float -> (i0, i1, w): a field at the position is
    (1−w)·x[i0] + w·x[i1] (`at_position`).  Cyclic actions wrap, others clamp."""
    i = jnp.asarray(i)
    s, L, c = frame_segments(model, i)
    pos = (i - s).astype(jnp.result_type(offset, float)) + offset
    Lf = L.astype(pos.dtype)
    pos = jnp.where(c, jnp.mod(pos, Lf), jnp.clip(pos, 0.0, Lf - 1.0))
    lo = jnp.floor(pos)
    w = pos - lo
    lo = lo.astype(i.dtype)
    # a position a rounding error below 0 comes back from the mod as exactly L
    lo = jnp.where(c, lo % L, lo)
    hi = jnp.where(c, (lo + 1) % L, jnp.minimum(lo + 1, L - 1))
    return s + jnp.minimum(lo, L - 1), s + hi, w


def at_position(x, i0, i1, w):
    """(1−w)·x[i0] + w·x[i1] over a field's frame axis (the first).  i0, i1, w (…,)
    -> (…,) + x.shape[1:]."""
    w = w.reshape(w.shape + (1,) * (x.ndim - 1)).astype(x.dtype)
    return (1 - w) * x[i0] + w * x[i1]


def frame_action(model: ActionModel, i):
    """The action index of frame(s) i (0 for a model of one action).  -> int32 like i."""
    i = jnp.asarray(i)
    if model.segments is None:
        return jnp.zeros_like(i, dtype=jnp.int32)
    return model.segments.action[i].astype(jnp.int32)


def free_dims(model: ActionModel, i):
    """Which aSpace directions the action of frame(s) i moves in: the first
    ``segments.dims[a]`` (`Segments`); the others follow Ψ̄.  i (…,) int -> (…,b) bool,
    or None when every direction is free (one action, or no dims recorded)."""
    if model.segments is None or model.segments.dims is None:
        return None
    i = jnp.asarray(i)
    n = model.segments.dims[model.segments.action[i]]
    return jnp.arange(model.mean.shape[-1]) < n[..., None]
