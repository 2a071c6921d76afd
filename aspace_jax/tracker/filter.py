"""The particle filter of Algorithm 5.1 as a composable kernel.  `build(model, config,
params, *, proposal, log_likelihood, resample, gradient)` binds the module-level
functions `init`, `predict`, `weigh`, `step`, `run` and `run_batch` to the model, the
config, the parameters and the parts (`functools.partial`) and returns them as a
`Tracker` of pure functions: `init`, a stateless `step`, `run` (`lax.scan` of `step`
over frames) and `run_batch` (vmap of init + run over keys and, optionally, sequences;
split over several devices by `sharding` when there are several).

One step, from the particles at t−1 to those at t (the default parts):

1. resample parents by weight (multinomial or systematic, in log space);
2. match Φ = (φ̂_{t−d+1..t−1}, φ_parent) to a window i of Ψ̄, i ∝ s_i (eq. 5.4-5.5);
3. propagate φ′ = φ + (ψ̄_{i+1} − ψ̄_i) + noise_scale · η(Σ_{i+1}) (eq. 5.6);
4. posture filter (eq. 5.7): a rejected slot redoes 1-3 with a new parent, match and
   noise until one is accepted, the frame drawing at most max_rounds·N predictions
   (vectorised in `rejection`);
5. weight every prediction by eq. 5.10 (see `likelihood`);
6. estimate φ̂_t = Σ π_n φ_n (eq. 5.3).

The generic PF (§6.3.4) replaces 2-4 by φ′ = φ + (φ̂_{t−1} − φ̂_{t−2}) + η(Σ_generic).
Steps 2-4 are the proposal (`proposals`), step 5 the likelihood, step 1 the resampler:
each can be replaced at `build` (a function of the signature of `state.ProposalFunction`,
`state.LogLikelihood`, `state.Resampler`); the rejection redraws of step 4 are the
filter's and apply to any proposal that can reject.  Steps 1-4 of the differentiable
mode are `differentiable.predict`.
"""

from __future__ import annotations

from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax.core import aspace as aspace_mod
from aspace_jax.core import body
from aspace_jax.prior import frame_index
from aspace_jax.prior.action_model import ActionModel
from aspace_jax.tracker import likelihood, proposals, rejection, resampling, sharding
from aspace_jax.tracker.proposals import Proposal
from aspace_jax.tracker.state import (
    Context,
    LogLikelihood,
    Observation,
    ProposalFunction,
    Resampler,
    StepOutput,
    Tracker,
    TrackerConfig,
    TrackerParams,
    TrackerState,
)

# ----------------------------------------------------------------------------- build


def build(
    model: ActionModel,
    config: TrackerConfig,
    params: TrackerParams | None = None,
    *,
    proposal: Proposal | ProposalFunction | None = None,
    log_likelihood: LogLikelihood | likelihood.StateLikelihood | None = None,
    resample: Resampler | None = None,
    gradient=None,
) -> Tracker:
    """Build a tracker: `init` / `step` / `run` / `run_batch` bound to the model, the
    config, the parameters and the parts (Algorithm 5.1).

    model: the ActionModel (b aSpace dims, F frames);  config: TrackerConfig (static);
    params: TrackerParams (default: thesis values; they stay traced when `build` is
    called inside the jitted function).  The parts, each optional:

    - proposal: a `proposals.Proposal` or a `state.ProposalFunction`; default: the
      config's variant (`proposals.for_variant`).  Rejected slots are redrawn (new parent,
      new proposal draw) until accepted or the frame's max_rounds·N budget is spent.
    - log_likelihood: a `state.LogLikelihood`; default eq. 5.10 (`likelihood.eq_5_10`,
      which also has a fast path on aSpace coordinates).  A `likelihood.StateLikelihood`
      gets the particles and their proposal state instead (`state.StateLogLikelihood`).
    - resample: a `state.Resampler`; default the config's scheme
      (`resampling.RESAMPLERS`).  Parents redrawn after a rejection are always multinomial.
    - gradient: None for the fast filter (not differentiable: the match table uses a
      custom batching rule and the redraws a while-loop), or a
      `differentiable.GradConfig`, whose steps 1-4 (`differentiable.predict`) replace
      `predict`: discrete choices kept out of the gradient and corrected by zero-valued
      score factors (DiffPF) or soft resampling; `jax.grad` through `run` works.  The
      gradient settings reach the default proposal only: a proposal of your own must be
      built for them (``proposals.pft(model, params, gradient=...)``).

    `run_batch` splits the runs over ``devices`` (`sharding.devices`: default the
    process-wide choice, else all devices; resolved when traced) when there are several;
    each device computes its block of runs as one device alone would (`sharding`).

    The functions close over ``params``: to differentiate with respect to them (or to
    change them without recompiling), call `build` inside the function you differentiate
    or jit; a tracker built outside sees them as constants, and their gradient is zero.

    Raises ValueError when the config does not fit the model (d, b_filt, rates).
    """
    if not isinstance(config, TrackerConfig):
        raise ValueError(f"config: expected a TrackerConfig, got {type(config).__name__}")
    params = TrackerParams.defaults() if params is None else params
    gradient = check_config(model, config, proposal is not None, gradient)
    b, N, rates = int(model.mean.shape[-1]), int(config.n_particles), tuple(config.rates)
    if proposal is None:
        prop = proposals.for_variant(config.variant, model, params, min(int(config.b_filt), b), gradient, rates)
    else:
        prop = proposals.as_proposal(proposal)
    if log_likelihood is None:
        log_likelihood = likelihood.eq_5_10(model.space, bool(config.unlabeled), config.reduction)
    resample = resampling.RESAMPLERS[config.resampling] if resample is None else resample
    # the rate reported when the particles keep none: the config's for the learnt
    # proposals, 1 for the generic PF and for a proposal of one's own
    rate = rates[0] if proposal is None and config.variant != "generic" else 1.0
    init_ = partial(init, proposal=prop, n_particles=N, d=int(config.d), b=b)
    predict_ = partial(
        predict if gradient is None else gradient.predict, proposal=prop, resample=resample, config=config, b=b
    )
    weigh_ = partial(weigh, log_likelihood=log_likelihood, space=model.space, params=params, n_particles=N)
    step_ = partial(step, predict=predict_, weigh=weigh_, proposal=prop, model=model, rates=rates, rate=rate)
    run_ = partial(run, step=step_, proposal=prop)
    return Tracker(init=init_, step=step_, run=run_, run_batch=partial(run_batch, init=init_, run=run_))


def _model_d(model: ActionModel):
    """The model's d as an int, or None inside a trace (checked before tracing)."""
    try:
        return int(model.d)
    except (TypeError, jax.errors.ConcretizationTypeError):
        return None


def _shortest_action(model: ActionModel):
    """The frames of the model's shortest action, or None inside a trace."""
    try:
        return int(np.min(np.asarray(model.segments.length))) if model.segments is not None else model.F
    except (TypeError, jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        return None  # inside a trace: `protocol` and the CLI check before tracing


def check_config(model: ActionModel, config: TrackerConfig, own_proposal: bool, gradient=None):
    """Check that a config fits the model (`build`): the model's d, b_filt against its
    b (for the default proposal), the longest window of the playback rates against its
    shortest action.  -> the gradient settings, validated (None stays None).
    Raises ValueError naming the config field."""
    d, b = int(config.d), int(model.mean.shape[-1])
    md = _model_d(model)
    if md is not None and md != d:
        raise ValueError(f"config.d: the model's directions were learnt with d={md}, got d={d}")
    if int(config.b_filt) > b and not own_proposal:
        raise ValueError(f"config.b_filt: {config.b_filt} exceeds the model's b={b}")
    if gradient is not None:
        gradient = gradient.validate()
    rates = tuple(config.rates)
    if not own_proposal and config.variant != "generic" and rates != (1.0,):
        shortest = _shortest_action(model)
        if shortest is not None and (d - 1) * max(rates) >= shortest:
            raise ValueError(
                f"config.rates: a window of d={d} postures at rate {max(rates)} spans "
                f"{(d - 1) * max(rates):g} frames, more than the shortest action's {shortest}"
            )
    return gradient


# ----------------------------------------------------------------------------- the kernel


def weighted_mean(particles, log_weights):
    """Estimate φ̂ = Σ π_n φ_n with π from log-sum-exp (eq. 5.3).  (N,b),(N,) -> (b,).

    All weights −inf/NaN -> the plain mean; particles with zero weight (even NaN ones)
    do not contribute."""
    w = resampling.normalise(log_weights)
    return jnp.sum(jnp.where(w[:, None] > 0, w[:, None] * particles, 0.0), axis=0)


def init(key, initial_postures, *, proposal: Proposal, n_particles: int, d: int, b: int) -> TrackerState:
    """The state before the first tracked frame: N copies of the last initial posture.

    initial_postures: (d,b) oldest first, or a pair ((d−1,b), (b,)).  -> TrackerState
    with the proposal's cache and initial aux.  ValueError for postures that do not fit
    d or b."""
    if isinstance(initial_postures, (tuple, list)):
        past, current = (jnp.asarray(a) for a in initial_postures)
    else:
        x = jnp.asarray(initial_postures)
        past, current = x[:-1], x[-1]
    if past.ndim != 2 or past.shape[0] != d - 1:
        raise ValueError(f"initial_postures: expected {d} postures (config.d), got {past.shape[0] + 1}")
    if current.shape != (b,):
        raise ValueError(f"initial_postures: expected postures of b={b}, got {current.shape}")
    dtype = current.dtype if jnp.issubdtype(current.dtype, jnp.floating) else jnp.result_type(float)
    current = current.astype(dtype)
    state = TrackerState(
        particles=jnp.broadcast_to(current, (n_particles, b)),
        log_weights=jnp.zeros((n_particles,), dtype),
        history=past.astype(dtype),
        estimate=current,
        key=key,
    )
    return complete(state, proposal)


def complete(state: TrackerState, proposal: Proposal) -> TrackerState:
    """Fill a state's cache and aux when they are None (a state made by hand)."""
    if state.cache is None:
        state = state._replace(cache=proposal.cache(state))
    if state.aux is None:
        state = state._replace(aux=proposal.initial_aux(state))
    return state


class Prediction(NamedTuple):
    """Steps 1-4 of one frame for all N slots (`predict`).

    particles: (N,b) φ′;  aux: the proposal's per-slot dict;  log_factor: (N,) the
    gradient mode's resampling factor added to the log weights (None in the fast filter);
    draws_per_accept: () predictions drawn per accepted particle;  hit_bound: () share of slots
    still rejected (`StepOutput`)."""

    particles: Any
    aux: dict
    log_factor: Any
    draws_per_accept: Any
    hit_bound: Any


def checked_sample(key, parents, *, proposal: Proposal, state: TrackerState, context, tables, b: int):
    """One prediction per parent from the proposal's ``sample`` (`state.ProposalSample`),
    its outputs checked.  parents (M,) -> (φ′ (M,b), accepted (M,) bool, aux dict).
    ValueError naming the proposal when a shape, dtype or type is off."""
    dtype = state.particles.dtype
    phi, ok, aux = proposal.sample(key, state, parents, context, tables)
    M = parents.shape[0]
    phi = jnp.asarray(phi)
    if phi.shape != (M, b) or phi.dtype != dtype:
        raise ValueError(
            f"proposal: predictions must be ({M}, {b}) {dtype} (one per parent, the "
            f"state's dtype), got {phi.shape} {phi.dtype}"
        )
    if jnp.shape(ok) != (M,):
        raise ValueError(f"proposal: accepted must have shape ({M},), got {jnp.shape(ok)}")
    if not isinstance(aux, dict):
        raise ValueError(f"proposal: aux must be a dict of per-prediction arrays, got {type(aux).__name__}")
    return phi, jnp.asarray(ok, bool), aux


def first_round(key, parents, state: TrackerState, context, *, proposal: Proposal, b: int):
    """The first round of a frame's predictions, one per slot from its resampled parent
    (N,): the proposal's per-frame tables (``prepare``), then one draw each.
    -> (sample (key, parents (M,)) -> draws, the `rejection` slots, accepted (N,),
    predictions drawn ())."""
    tables = proposal.prepare(state, context)
    sample = partial(checked_sample, proposal=proposal, state=state, context=context, tables=tables, b=b)
    phi, ok, aux = sample(key, parents)
    N = parents.shape[0]
    return sample, (phi, aux, parents, jnp.zeros((N,), bool)), ok, jnp.asarray(N, jnp.int32)


def fall_back(slots, ok, proposal: Proposal, config: TrackerConfig):
    """The slots still rejected after the redraws (ok (N,) False) take the nearest posture
    the proposal admits (its ``admissible``, with the aux it gives) under
    `TrackerConfig.fallback` 'nearest'; unchanged under 'keep' or for a proposal without
    one.  -> slots."""
    if config.fallback != "nearest" or proposal.admissible is None:
        return slots
    near = proposal.admissible(slots[0], slots[1])
    kept = jax.tree_util.tree_map(
        lambda new, old: jnp.where(ok.reshape(ok.shape + (1,) * (old.ndim - 1)), old, new), near, tuple(slots[:2])
    )
    return kept + tuple(slots[2:])


def predict(key, state: TrackerState, context, *, proposal: Proposal, resample, config: TrackerConfig, b: int):
    """Steps 1-4 of the fast filter for all N slots: resample parents, draw from the
    proposal, redraw the rejected slots (`rejection.redraw_until_accepted`).
    -> Prediction (log_factor None)."""
    dtype = state.particles.dtype
    N = int(config.n_particles)
    k_res, k_first, k_loop = jax.random.split(key, 3)
    lw = state.log_weights
    parents = resample(k_res, lw, N)
    sample, slots, ok, total = first_round(k_first, parents, state, context, proposal=proposal, b=b)
    if proposal.can_reject and int(config.max_rounds) > 1:
        res_cdf = resampling.cumulative(lw)  # once per frame, reused by every stage
        slots, ok, total = rejection.redraw_until_accepted(slots, ok, total, k_loop, sample, res_cdf, config)
        slots = fall_back(slots, ok, proposal, config)
    draws, hit_bound = rejection.acceptance(ok, total, dtype)
    return Prediction(slots[0], slots[1], None, draws, hit_bound)


def weigh(particles, aux, observation, context, *, log_likelihood, space, params: TrackerParams, n_particles: int):
    """Step 5: the predictions' unnormalised log weights from the log-likelihood part (its
    fast path on aSpace coordinates when it has one).  particles (N,b) -> (N,).
    ValueError when the part does not return one weight per particle."""
    fast = getattr(log_likelihood, "on_particles", None)
    if isinstance(log_likelihood, likelihood.StateLikelihood):
        ll = log_likelihood.fn(particles, aux, observation, context, params)
    elif fast is not None:
        ll = fast(particles, observation, context, params)
    else:
        ll = log_likelihood(likelihood.particle_joints(space, particles, context), observation, context, params)
    if jnp.shape(ll) != (n_particles,):
        raise ValueError(
            f"log_likelihood: must return one log weight per particle, shape ({n_particles},), got {jnp.shape(ll)}"
        )
    return ll


def action_posterior(pi, aux, model: ActionModel, dtype):
    """The weight share of each of the model's actions, by the action of each particle's
    window; uniform (of ``dtype``) when the proposal keeps no window.  pi (N,) -> (A,)."""
    n_actions = model.n_actions
    if n_actions > 1 and "window" in aux:
        return jax.ops.segment_sum(pi, frame_index.frame_action(model, aux["window"]), num_segments=n_actions)
    return jnp.full((n_actions,), 1.0 / n_actions, dtype)


def mean_rate(pi, aux, rates: tuple, rate: float, dtype):
    """The weighted mean playback rate of the particles (aux["rate"] indexes ``rates``),
    or ``rate`` (of ``dtype``) when they keep none or there is one.  pi (N,) -> ()."""
    if "rate" in aux and len(rates) > 1:
        return jnp.sum(pi * jnp.asarray(rates).astype(dtype)[aux["rate"]])
    return jnp.asarray(rate, dtype)


def step(
    state: TrackerState,
    observation: Observation,
    context: Context,
    *,
    predict,
    weigh,
    proposal: Proposal,
    model: ActionModel,
    rates: tuple,
    rate: float,
):
    """One frame of Algorithm 5.1: ``predict`` (steps 1-4), ``weigh`` (step 5), the
    estimate (step 6, eq. 5.3) and the frame's diagnostics.  -> (TrackerState, StepOutput)."""
    state = complete(state, proposal)
    key, k_pred = jax.random.split(state.key)
    pred = predict(k_pred, state, context)
    phi = pred.particles
    ll = weigh(phi, pred.aux, observation, context)
    logw = jnp.where(jnp.isnan(ll), -jnp.inf, ll).astype(phi.dtype)
    if pred.log_factor is not None:
        logw = logw + pred.log_factor
    aux = dict(pred.aux)
    if "log_weight" in aux:
        logw = logw + aux.pop("log_weight").astype(phi.dtype)
    estimate = weighted_mean(phi, logw)
    pi = resampling.normalise(logw)
    action_post = action_posterior(pi, aux, model, phi.dtype)
    rate_ = mean_rate(pi, aux, rates, rate, phi.dtype)
    joints = body.forward(aspace_mod.reconstruct(model.space, estimate), context.lengths, context.root)
    new = TrackerState(
        particles=phi,
        log_weights=logw,
        history=jnp.concatenate([state.history[1:], state.estimate[None]], axis=0),
        estimate=estimate,
        key=key,
        aux=aux,
    )
    new = new._replace(cache=proposal.cache(new))
    observed = (
        jnp.any(likelihood.valid_mask(observation)) if isinstance(observation, Observation) else jnp.asarray(True)
    )
    out = StepOutput(
        estimate=estimate,
        joints=joints,
        draws_per_accept=pred.draws_per_accept,
        hit_bound=pred.hit_bound,
        ess=resampling.ess(logw),
        log_lik=resampling.log_mean_weight(logw),
        observed=observed,
        action_posterior=action_post,
        rate=rate_,
    )
    return new, out


def run(state: TrackerState, observations: Observation, contexts: Context, *, step, proposal: Proposal):
    """``step`` scanned over frames (`lax.scan`; leading T axis).  -> (TrackerState, StepOutput (T,…))."""
    return jax.lax.scan(lambda s, xs: step(s, *xs), complete(state, proposal), (observations, contexts))


def run_batch(
    keys,
    initial_postures,
    observations: Observation,
    contexts: Context,
    batch_sequences: bool = False,
    devices=None,
    *,
    init,
    run,
):
    """vmap of ``init`` + ``run`` over keys (R,); with batch_sequences the other arguments
    carry a leading R axis too.  Split over ``devices`` when there are several (`sharding`).
    -> (TrackerState, StepOutput), leaves (R,…)."""
    seq_axis = 0 if batch_sequences else None
    fn = jax.vmap(lambda k, ip, ob, cx: run(init(k, ip), ob, cx), in_axes=(0, seq_axis, seq_axis, seq_axis))
    args = (keys, initial_postures, observations, contexts)
    # resolved when traced: under jit, a new device choice needs a new trace
    mesh = sharding.batch_mesh(devices)
    if mesh is None:
        return fn(*args)
    return sharding.shard_batch(fn, mesh, args, (True,) + (bool(batch_sequences),) * 3)
