"""Subject calibration: a person's static posture offset, learnt online from the 2D
evidence, so that the action model fits a body it was not trained on.

Why.  The aSpace of an action is fitted to the training subjects' postures.  A new
person's postures differ from them by an offset that is nearly constant over time —
trunk lean, shoulder line, head carriage, arm carriage — and that offset lies largely
*outside* the aSpace: projecting the person's postures and reconstructing them loses it
(the reconstruction floor of a person never trained on is well above that of a
training subject).  No particle in the aSpace can represent it.

The model.  A posture is ψ = renormalise(ψ̄ + δ + U φ): the aSpace motion φ (what the
tracker filters, unchanged) plus the subject offset δ ∈ R³⁶, kept orthogonal to the
aSpace (U δ = 0, so it never competes with φ and the projection of postures is
unchanged).  δ enters only the reconstruction of §5.4: the likelihood (eq. 5.10) and
the 3D output.

Learning it.  Online, by gradient: the sequence is tracked in chunks of ``chunk``
frames; after each chunk, δ takes ``steps`` Adam steps (optax) up

    Σ_{t seen} (J_t/15) log p(I_t | φ̂_t, δ)  −  ½ ‖δ‖² / prior_std²

with the filter's estimates φ̂_t held fixed (a coordinate ascent between filtering and
calibration), J_t the number of points observed in frame t (eq. 5.10 is a mean over
them; the evidence about δ grows with their number).  The data term grows with the frames seen, so
δ moves from the prior (0:
the training bodies' mean) to what the evidence says.  Everything is one jitted
function, vmappable over runs.
"""

from __future__ import annotations

import functools
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from aspace_jax.core import body, descent
from aspace_jax.core.aspace import complement
from aspace_jax.prior.action_model import ActionModel
from aspace_jax.tracker import build, likelihood, sequence
from aspace_jax.tracker.state import Observation, StepOutput, TrackerConfig, TrackerParams


class AdaptConfig(NamedTuple):
    """Static settings of the online calibration (hashable).

    chunk: frames tracked between two calibration updates; steps: Adam steps per update
    (0 turns calibration off); lr: Adam step size (direction-cosine units); prior_std:
    the prior's standard deviation of each coordinate of δ (direction cosines; 0.1 is a
    limb tilted by about 6°); symmetric: keep δ left-right symmetric (`symmetric`)."""

    chunk: int = 20
    steps: int = 10
    lr: float = 0.02
    prior_std: float = 0.1
    symmetric: bool = False


@functools.cache
def _mirror_matrix():
    return body.mirror_matrix()


def symmetric(delta):
    """The left-right symmetric part (δ + Mδ)/2 of an offset (`body.mirror_matrix`).  A
    person's static carriage is symmetric to first order, while an asymmetric offset of
    one swinging limb is indistinguishable from an error in its gait phase, which the
    filter, not the calibration, must explain.  (…,36) -> (…,36)."""
    return 0.5 * (delta + delta @ jnp.asarray(_mirror_matrix(), delta.dtype).T)


def with_offset(model: ActionModel, delta) -> ActionModel:
    """The model whose reconstruction adds the subject offset: ψ̄ ← ψ̄ + (I − UUᵀ)δ.
    delta (36,) -> ActionModel (aSpace coordinates unchanged)."""
    space = model.space
    return model._replace(space=space._replace(mean=space.mean + complement(space, delta)))


def _constrain(space, delta, adapt):
    d = symmetric(delta) if adapt.symmetric else delta
    return complement(space, d)


def offset_objective(delta, model: ActionModel, estimates, seen, observations: Observation, contexts, gamma, prior_std):
    """Minus the calibration objective (module docstring).  estimates (T,b), seen (T,)
    bool, observations/contexts with a leading T axis.  -> ()."""
    m = with_offset(model, delta)

    def frame(est, obs, ctx):
        return likelihood.log_likelihood(m.space, est[None], obs, ctx, gamma, reduction="sum")[0]

    # each frame's evidence about δ grows with the number of points it observes: the
    # sum over them, relative to the full 15-joint set (so prior_std keeps its meaning)
    ll = jax.vmap(frame)(estimates, observations, contexts) / body.N_JOINTS
    data = jnp.sum(jnp.where(seen, ll, 0.0))
    return -data + 0.5 * jnp.sum(delta * delta) / prior_std**2


def fit_offset(delta, model, estimates, seen, observations, contexts, gamma, adapt: AdaptConfig):
    """``adapt.steps`` Adam steps on `offset_objective` from ``delta``.  -> (36,)."""
    f = lambda d: offset_objective(
        d, model, jax.lax.stop_gradient(estimates), seen, observations, contexts, gamma, float(adapt.prior_std)
    )
    project = lambda d: _constrain(model.space, d, adapt)
    return descent.descend(f, delta, optax.adam(float(adapt.lr)), int(adapt.steps), project)[0]


class AdaptiveOutput(NamedTuple):
    """`track_adaptive`'s per-frame outputs (leading T axis) and the final offset.

    outputs: StepOutput of the filter, joints reconstructed with the offset in force at
    that frame; offset: (T,36) δ in force at each frame; final_offset: (36,)."""

    outputs: StepOutput
    offset: jnp.ndarray
    final_offset: jnp.ndarray


def track_adaptive(
    key,
    model: ActionModel,
    initial_postures,
    observations: Observation,
    contexts,
    config: TrackerConfig,
    params: TrackerParams,
    adapt: AdaptConfig,
    initial_offset=None,
) -> AdaptiveOutput:
    """Track a sequence with online subject calibration (module docstring).

    initial_postures (d,b); observations / contexts with a leading T axis (T need not be
    a multiple of adapt.chunk: the last chunk is padded with unobserved frames, whose
    outputs are dropped).  Pure; jit with config and adapt static.  -> AdaptiveOutput.
    """

    T = observations.mask.shape[0]
    K = max(1, int(adapt.chunk))
    C = -(-T // K)
    pad = C * K - T

    def padded(x):
        if pad == 0:
            return x
        tail = jnp.repeat(x[-1:], pad, axis=0)
        return jnp.concatenate([x, tail], axis=0)

    obs = Observation(
        points2d=padded(observations.points2d),
        mask=jnp.concatenate(
            [jnp.asarray(observations.mask, bool), jnp.zeros((pad,) + observations.mask.shape[1:], bool)], axis=0
        ),
    )
    ctxs = jax.tree_util.tree_map(padded, contexts)
    dtype = model.mean.dtype
    b = model.mean.shape[-1]
    delta0 = jnp.zeros((body.N_PARAMS,), dtype) if initial_offset is None else jnp.asarray(initial_offset, dtype)
    state = build(with_offset(model, delta0), config, params).init(key, initial_postures)
    chunked = lambda x: x.reshape((C, K) + x.shape[1:])
    xs = (jax.tree_util.tree_map(chunked, obs), jax.tree_util.tree_map(chunked, ctxs), jnp.arange(C))
    observed = jnp.any(obs.mask, axis=-1)  # (C·K,) padded frames are unobserved

    def chunk_fn(carry, x):
        st, delta, est_buf = carry
        o, c, ci = x
        trk = build(with_offset(model, delta), config, params)
        st, outs = trk.run(st, o, c)
        est_buf = jax.lax.dynamic_update_slice(est_buf, outs.estimate, (ci * K, 0))
        seen = (jnp.arange(C * K) < (ci + 1) * K) & observed
        new_delta = delta
        if int(adapt.steps) > 0:
            new_delta = fit_offset(delta, model, est_buf, seen, obs, ctxs, params.gamma, adapt)
        return (st, new_delta, est_buf), (outs, jnp.broadcast_to(delta, (K,) + delta.shape))

    est0 = jnp.zeros((C * K, b), dtype)
    (_, final, _), (outs, offs) = jax.lax.scan(chunk_fn, (state, delta0, est0), xs)
    flat = lambda a: a.reshape((C * K,) + a.shape[2:])[:T]
    return AdaptiveOutput(outputs=jax.tree_util.tree_map(flat, outs), offset=flat(offs), final_offset=final)


def track_sequence_adaptive(
    key,
    model: ActionModel,
    joints_gt,
    camera="lateral",
    joint_ids=None,
    config: TrackerConfig | None = None,
    params: TrackerParams | None = None,
    runs: int = 30,
    adapt: AdaptConfig = AdaptConfig(),
):
    """`tracker.track_sequence` (the thesis's protocol: ground-truth root, limb lengths
    and first d postures) with online subject calibration.  The same key gives the same
    observations and runs as `track_sequence`; with adapt.steps = 0 the same results.
    -> (TrackResult, final offsets (R,36))."""

    config = config or TrackerConfig.defaults()
    params = params or TrackerParams.defaults()
    p = sequence.protocol(key, model, joints_gt, camera, joint_ids, config, params, runs)
    out = _adaptive_batch(p.keys, model, p.initial_postures, p.observations, p.contexts, config, params, adapt)
    return sequence.track_result(p, out.outputs), np.asarray(out.final_offset)


@partial(jax.jit, static_argnames=("config", "adapt"))
def _adaptive_batch(keys, model, initial_postures, observations, contexts, config, params, adapt):
    return jax.vmap(
        lambda k: track_adaptive(k, model, initial_postures, observations, contexts, config, params, adapt)
    )(keys)
