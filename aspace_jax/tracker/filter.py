"""The particle filter of Algorithm 5.1.  `build(model, config, params, *, proposal,
log_likelihood, resample, gradient)` returns a `Tracker` of pure functions: `init`, a
stateless `step`, `run` (`lax.scan` of `step` over frames) and `run_batch` (vmap of
init + run over keys and, optionally, sequences; split over several devices by
`sharding` when there are several).

One step, from the particles at t−1 to those at t (the default parts):

1. resample parents by weight (multinomial or systematic, in log space);
2. match Φ = (φ̂_{t−d+1..t−1}, φ_parent) to a window i of Ψ̄, i ∝ s_i (eq. 5.4-5.5);
3. propagate φ′ = φ + (ψ̄_{i+1} − ψ̄_i) + noise_scale · η(Σ_{i+1}) (eq. 5.6);
4. posture filter (eq. 5.7): a rejected slot redoes 1-3 with a new parent, match and
   noise until one is accepted, the frame drawing at most max_rounds·N predictions.
   Vectorised: the first round covers all N slots; then stages with static budgets D
   (`redraw_budgets`: ceil(round_fraction·N), halving, then a `lax.while_loop` at the
   last budget until no slot is pending) each draw D i.i.d. predictions, and the j-th
   accepted one fills the j-th pending slot.  Every redraw is an i.i.d. draw from the
   same proposal, so each rejected slot ends with a draw from the proposal restricted to
   the band, and the number of predictions drawn (counted up to the one that filled the
   last slot) has the distribution of the thesis's slot-by-slot redraw.  A slot still
   rejected when the frame's total is spent keeps its rejected prediction; the share of
   such slots is reported (`StepOutput.hit_bound`);
5. weight every prediction by eq. 5.10 (see `likelihood`);
6. estimate φ̂_t = Σ π_n φ_n (eq. 5.3).

Redrawn parents are always multinomial (the thesis's "a new particle is
stochastically selected"); systematic resampling applies to the first round.

The generic PF (§6.3.4) replaces 2-4 by φ′ = φ + (φ̂_{t−1} − φ̂_{t−2}) + η(Σ_generic).
Steps 2-4 are the proposal (`proposals`), step 5 the likelihood, step 1 the resampler:
each can be replaced at `build`; the rejection redraws of step 4 are the filter's and
apply to any proposal that can reject.
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax.core import aspace as aspace_mod
from aspace_jax.core import body
from aspace_jax.core import camera as camera_mod
from aspace_jax.core.metrics import RunSummary, joint_error_mm, summarise_runs
from aspace_jax.prior import frame_index
from aspace_jax.prior.action_model import ActionModel
from aspace_jax.tracker import likelihood, proposals, resampling, sharding
from aspace_jax.tracker.state import (
    Context,
    Observation,
    StepOutput,
    Tracker,
    TrackerConfig,
    TrackerParams,
    TrackerState,
)

# ----------------------------------------------------------------------------- pieces


def weighted_mean(particles, log_weights):
    """Estimate φ̂ = Σ π_n φ_n with π from log-sum-exp (eq. 5.3).  (N,b),(N,) -> (b,).

    All weights −inf/NaN -> the plain mean; particles with zero weight (even NaN ones)
    do not contribute."""
    w = resampling.normalise(log_weights)
    return jnp.sum(jnp.where(w[:, None] > 0, w[:, None] * particles, 0.0), axis=0)


def redraw_budgets(config: TrackerConfig):
    """Static draw budgets of the rejection stages after the first round.

    The first stage draws D₁ = ceil(round_fraction·N) predictions, each later one half
    as many, down to a floor of min(D₁, 32), for at most `round_stages` stages; the last
    budget is also that of the fallback `lax.while_loop` that runs until every slot is
    accepted or at the bound.  -> tuple of ints."""
    N = int(config.n_particles)
    D = max(1, min(N, math.ceil(float(config.round_fraction) * N)))
    floor_ = min(D, 32)
    out = [D]
    while len(out) < int(config.round_stages) and D > floor_:
        D = max(floor_, math.ceil(D / 2))
        out.append(D)
    return tuple(out)


def _fill(filled, idx, new, old):
    """Slot n takes new[idx[n]] where filled[n] (every leaf of a pytree)."""
    return jax.tree_util.tree_map(
        lambda a, b: jnp.where(filled.reshape(filled.shape + (1,) * (a.ndim - 1)), a[idx], b), new, old
    )


def _redraw_stage(carry, D: int, sample, res_cdf, max_total: int, track_parents: bool):
    """One rejection stage with a static budget of D predictions.

    carry: (slots, ok (N,), predictions drawn so far (), key) with slots = (φ′ (N,b),
    aux, parent (N,), redrawn (N,)).  The stage draws D i.i.d. predictions (new parent,
    then `sample`); the j-th accepted one goes to the j-th pending slot
    (lowest-numbered first).  It counts the predictions up to the one that filled the
    last pending slot (the rest were never needed), else all of them, and never draws
    past the frame's total of max_total.  Nothing changes when no slot is pending."""
    slots, ok, total, key = carry
    dtype = slots[0].dtype
    key, k_par, k_pred = jax.random.split(key, 3)
    pend = ~ok
    pos = jnp.cumsum(pend.astype(jnp.int32)) - 1  # rank of each pending slot
    n_pend = pos[-1] + 1
    budget = jnp.minimum(D, max_total - total)
    # redrawn parents are always multinomial (the thesis's "a new particle is
    # stochastically selected")
    new_parents = resampling.multinomial_from_cdf(res_cdf, jax.random.uniform(k_par, (D,), dtype=dtype))
    cand_phi, cand_ok, cand_aux = sample(k_pred, new_parents)
    j = jnp.arange(D, dtype=jnp.int32)
    acc = cand_ok & (j < budget)
    rank = jnp.cumsum(acc.astype(jnp.int32)) - 1  # rank of each accepted prediction
    n_acc = rank[-1] + 1
    which = jnp.zeros((D,), jnp.int32).at[jnp.where(acc, rank, D)].set(j, mode="drop")  # j-th accepted
    filled = pend & (pos < n_acc)
    idx = which[jnp.clip(pos, 0, D - 1)]
    if track_parents:
        slots = _fill(filled, idx, (cand_phi, cand_aux, new_parents, jnp.ones((D,), bool)), slots)
    else:
        slots = _fill(filled, idx, (cand_phi, cand_aux), slots[:2]) + slots[2:]
    used = jnp.where(n_acc >= n_pend, which[jnp.clip(n_pend - 1, 0, D - 1)] + 1, budget)
    return slots, ok | filled, total + jnp.where(n_pend > 0, used, 0), key


def _log_q(log_pi, N: int, gradient):
    """Soft-resampling proposal log q = log(λ·π + (1−λ)/N); log π when not soft."""
    if gradient is not None and gradient.resampling_grad == "soft" and float(gradient.soft_mix) < 1.0:
        lam = float(gradient.soft_mix)
        return jnp.logaddexp(math.log(lam) + log_pi, math.log(1.0 - lam) - math.log(N))
    return log_pi


# ----------------------------------------------------------------------------- build


def _model_d(model: ActionModel):
    """The model's d as an int, or None inside a trace (checked before tracing)."""
    try:
        return int(model.d)
    except (TypeError, jax.errors.ConcretizationTypeError):
        return None


def build(
    model: ActionModel,
    config: TrackerConfig,
    params: TrackerParams | None = None,
    *,
    proposal=None,
    log_likelihood=None,
    resample=None,
    gradient=None,
) -> Tracker:
    """Build a tracker: pure `init` / `step` / `run` / `run_batch` closed over the model,
    the config, the parameters and the parts (Algorithm 5.1).

    model: the ActionModel (b aSpace dims, F frames);  config: TrackerConfig (static);
    params: TrackerParams (default: thesis values; they stay traced when `build` is
    called inside the jitted function).  The parts, each optional:

    - proposal: a `proposals.Proposal` or a function ``(key, state, parents (M,),
      context) -> (predictions (M,b), accepted (M,) bool, aux)``; default: the
      config's variant (`proposals.for_variant`).  Rejected slots are redrawn (new
      parent, new proposal draw) until accepted or the frame's max_rounds·N budget is
      spent (eq. 5.7).
    - log_likelihood: ``(joints (N,15,3), observation, context, params) -> (N,)``
      unnormalised log weights; default eq. 5.10 (`likelihood.eq_5_10`, which also has
      a fast path on aSpace coordinates).  A `likelihood.StateLikelihood` gets the
      particles and their per-particle proposal state instead, ``(φ (N,b), aux,
      observation, context, params)``: for state the proposal carries beyond φ (the
      root and heading of `world`).
    - resample: ``(key, log_weights (N,), n) -> indices (n,)``; default the config's
      scheme (`resampling.multinomial` / `systematic`).  Parents redrawn after a
      rejection are always multinomial.
    - gradient: None for the fast filter (not differentiable: the match table uses a
      custom batching rule and the redraws a while-loop), or a
      `differentiable.GradConfig`: the same step with its discrete choices kept out of
      the gradient and corrected by zero-valued score factors (DiffPF) or soft
      resampling, and the posture filter either hard (static redraw stages only, no
      fallback loop; k gets no gradient) or a sigmoid (no rejection).  `jax.grad`
      through `run` works in this mode.  The gradient settings reach the default
      proposal only: a proposal of your own must be built for them
      (``proposals.pft(model, params, gradient=...)``).

    ``run_batch(keys, initial_postures, observations, contexts, batch_sequences=False,
    devices=None)`` splits the runs over ``devices`` (`sharding.devices`: default the
    process-wide choice, else all devices; resolved when traced) when there are several;
    each device computes its block of runs as one device alone would (`sharding`).

    The functions close over ``params``: to differentiate with respect to them (or to
    change them without recompiling), call `build` inside the function you differentiate
    or jit; a tracker built outside sees them as constants, and their gradient is zero.

    Raises ValueError when the config does not fit the model (d, b_filt).
    """
    if not isinstance(config, TrackerConfig):
        raise ValueError(f"config: expected a TrackerConfig, got {type(config).__name__}")
    params = TrackerParams.defaults() if params is None else params
    d, b = int(config.d), int(model.mean.shape[-1])
    md = _model_d(model)
    if md is not None and md != d:
        raise ValueError(f"config.d: the model's directions were learnt with d={md}, got d={d}")
    if int(config.b_filt) > b and proposal is None:
        raise ValueError(f"config.b_filt: {config.b_filt} exceeds the model's b={b}")
    if gradient is not None:
        gradient = gradient.validate()
    b_filt = min(int(config.b_filt), b)
    rates = tuple(config.rates)
    if proposal is None and config.variant != "generic" and rates != (1.0,):
        try:
            shortest = int(np.min(np.asarray(model.segments.length))) if model.segments is not None else model.F
        except (TypeError, jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
            shortest = None  # inside a trace: `protocol` and the CLI check before tracing
        if shortest is not None and (d - 1) * max(rates) >= shortest:
            raise ValueError(
                f"config.rates: a window of d={d} postures at rate {max(rates)} spans "
                f"{(d - 1) * max(rates):g} frames, more than the shortest action's {shortest}"
            )
    prop = (
        proposals.for_variant(config.variant, model, params, b_filt, gradient, rates)
        if proposal is None
        else proposals.as_proposal(proposal)
    )
    n_actions = model.n_actions
    rate_values = jnp.asarray(rates)
    loglik = (
        likelihood.eq_5_10(model.space, bool(config.unlabeled), config.reduction)
        if log_likelihood is None
        else log_likelihood
    )
    resample_fn = resampling.RESAMPLERS[config.resampling] if resample is None else resample
    N = int(config.n_particles)
    sg = jax.lax.stop_gradient

    def weigh(phi, aux, obs, ctx):
        fast = getattr(loglik, "on_particles", None)
        if isinstance(loglik, likelihood.StateLikelihood):
            ll = loglik.fn(phi, aux, obs, ctx, params)
        elif fast is not None:
            ll = fast(phi, obs, ctx, params)
        else:
            ll = loglik(likelihood.particle_joints(model.space, phi, ctx), obs, ctx, params)
        if jnp.shape(ll) != (N,):
            raise ValueError(
                f"log_likelihood: must return one log weight per particle, shape ({N},), got {jnp.shape(ll)}"
            )
        return ll

    def init(key, initial_postures) -> TrackerState:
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
            particles=jnp.broadcast_to(current, (N, b)),
            log_weights=jnp.zeros((N,), dtype),
            history=past.astype(dtype),
            estimate=current,
            key=key,
        )
        return _complete(state)

    def _complete(state):
        """Fill a state's cache and aux when they are None (a state made by hand)."""
        if state.cache is None:
            state = state._replace(cache=prop.cache(state))
        if state.aux is None:
            state = state._replace(aux=prop.initial_aux(state))
        return state

    def predict(key, state, ctx):
        """Steps 1-4 for all N slots.  -> (φ′ (N,b), aux, log resampling factor (N,),
        predictions (), hit_bound ())."""
        dtype = state.particles.dtype
        k_res, k_first, k_loop = jax.random.split(key, 3)
        lw = state.log_weights if gradient is None else sg(state.log_weights)
        log_pi = None if gradient is None else resampling.log_normalise(state.log_weights)
        soft = gradient is not None and gradient.resampling_grad == "soft"
        parents = resample_fn(k_res, sg(_log_q(log_pi, N, gradient)) if soft else lw, N)
        frame = prop.prepare(state, ctx)

        def sample(k, par):
            phi_, ok_, aux_ = prop.sample(k, state, par, ctx, frame)
            M = par.shape[0]
            phi_ = jnp.asarray(phi_)
            if phi_.shape != (M, b) or phi_.dtype != dtype:
                raise ValueError(
                    f"proposal: predictions must be ({M}, {b}) {dtype} (one per parent, the "
                    f"state's dtype), got {phi_.shape} {phi_.dtype}"
                )
            if jnp.shape(ok_) != (M,):
                raise ValueError(f"proposal: accepted must have shape ({M},), got {jnp.shape(ok_)}")
            if not isinstance(aux_, dict):
                raise ValueError(f"proposal: aux must be a dict of per-prediction arrays, got {type(aux_).__name__}")
            return phi_, jnp.asarray(ok_, bool), aux_

        phi, ok, aux = sample(k_first, parents)
        total = jnp.asarray(N, jnp.int32)
        slots = (phi, aux, parents, jnp.zeros((N,), bool))
        if prop.can_reject and int(config.max_rounds) > 1:
            max_total = min(int(config.max_rounds) * N, 2**31 - 1)  # an int32 count
            res_cdf = resampling.cumulative(lw)  # once per frame, reused by every stage
            budgets = redraw_budgets(config)

            def pending_any(c):
                _, ok_, total_, _ = c
                return jnp.any(~ok_) & (total_ < max_total)

            def stage(D):
                return lambda c: _redraw_stage(c, D, sample, res_cdf, max_total, gradient is not None)

            carry = (slots, ok, total, k_loop)
            if gradient is None:
                for D in budgets:
                    # run the stage only if some slot is pending: a while_loop of at most
                    # one iteration, which (unlike lax.cond) is also skipped inside vmap
                    # when no run needs it
                    carry = jax.lax.while_loop(
                        lambda c: c[0] & pending_any(c[1]),
                        lambda c, D=D: (jnp.asarray(False), stage(D)(c[1])),
                        (jnp.asarray(True), carry),
                    )[1]
                carry = jax.lax.while_loop(pending_any, stage(budgets[-1]), carry)
            else:
                # reverse-mode differentiation needs a static number of stages: the
                # stages run unconditionally (a stage with nothing pending changes
                # nothing) and there is no fallback loop
                for D in budgets:
                    carry = stage(D)(carry)
            slots, ok, total, _ = carry
        phi, aux, parents, redrawn = slots
        n_ok = jnp.sum(ok)
        predictions = total.astype(dtype) / jnp.maximum(n_ok, 1).astype(dtype)
        hit_bound = jnp.mean((~ok).astype(dtype))
        if gradient is None:
            log_f = jnp.zeros((N,), dtype)
        else:
            # the DiffPF factor π_a / sg(π_a) (value 1), or π_a / q_a for soft resampling;
            # redrawn slots drew their parent from π
            log_den = sg(log_pi[parents])
            if soft:
                log_den = jnp.where(redrawn, log_den, _log_q(log_pi, N, gradient)[parents])
            log_f = log_pi[parents] - log_den
        return phi, aux, log_f, predictions, hit_bound

    def step(state: TrackerState, observation: Observation, context: Context):
        state = _complete(state)
        key, k_pred = jax.random.split(state.key)
        phi, aux, log_f, predictions, hit_bound = predict(k_pred, state, context)
        ll = weigh(phi, aux, observation, context)
        ll = jnp.where(jnp.isnan(ll), -jnp.inf, ll).astype(phi.dtype)
        logw = ll
        if gradient is not None:
            logw = logw + log_f
        aux = dict(aux)
        if "log_weight" in aux:
            logw = logw + aux.pop("log_weight").astype(phi.dtype)
        estimate = weighted_mean(phi, logw)
        pi = resampling.normalise(logw)
        if n_actions > 1 and "window" in aux:
            action_post = jax.ops.segment_sum(
                pi, frame_index.frame_action(model, aux["window"]), num_segments=n_actions
            )
        else:
            action_post = jnp.full((n_actions,), 1.0 / n_actions, phi.dtype)
        if "rate" in aux and len(rates) > 1:
            rate = jnp.sum(pi * rate_values.astype(phi.dtype)[aux["rate"]])
        else:
            rate = jnp.asarray(rates[0] if proposal is None and config.variant != "generic" else 1.0, phi.dtype)
        joints = body.forward(aspace_mod.reconstruct(model.space, estimate), context.lengths, context.root)
        new = TrackerState(
            particles=phi,
            log_weights=logw,
            history=jnp.concatenate([state.history[1:], state.estimate[None]], axis=0),
            estimate=estimate,
            key=key,
            aux=aux,
        )
        new = new._replace(cache=prop.cache(new))
        out = StepOutput(
            estimate=estimate,
            joints=joints,
            predictions=predictions,
            hit_bound=hit_bound,
            ess=resampling.ess(logw),
            log_lik=resampling.log_mean_weight(logw),
            observed=(
                jnp.any(likelihood.valid_mask(observation))
                if isinstance(observation, Observation)
                else jnp.asarray(True)
            ),
            action_posterior=action_post,
            rate=rate,
        )
        return new, out

    def run(state: TrackerState, observations: Observation, contexts: Context):
        return jax.lax.scan(lambda s, xs: step(s, *xs), _complete(state), (observations, contexts))

    def run_batch(
        keys,
        initial_postures,
        observations: Observation,
        contexts: Context,
        batch_sequences: bool = False,
        devices=None,
    ):
        seq_axis = 0 if batch_sequences else None
        fn = jax.vmap(lambda k, ip, ob, cx: run(init(k, ip), ob, cx), in_axes=(0, seq_axis, seq_axis, seq_axis))
        args = (keys, initial_postures, observations, contexts)
        # resolved when traced: under jit, a new device choice needs a new trace
        mesh = sharding.batch_mesh(devices)
        if mesh is None:
            return fn(*args)
        return sharding.shard_batch(fn, mesh, args, (True,) + (bool(batch_sequences),) * 3)

    return Tracker(init=init, step=step, run=run, run_batch=run_batch)


@partial(jax.jit, static_argnames=("config", "batch_sequences", "mesh"))
def _batch_jit(keys, model, params, initial_postures, observations, contexts, config, batch_sequences, mesh):
    trk = build(model, config, params)
    # mesh None: one device, the plain vmap (a one-device list, since None would mean the
    # process-wide choice)
    outs = trk.run_batch(
        keys,
        initial_postures,
        observations,
        contexts,
        batch_sequences,
        devices=jax.local_devices()[:1] if mesh is None else mesh,
    )[1]
    if mesh is not None:
        # every device (so every process) gets all runs: the outputs are small next to the
        # work, and one process can then read and write them all
        outs = sharding.replicate(outs, mesh)
    return outs


def _batch_outputs(
    keys, model, params, initial_postures, observations, contexts, config, batch_sequences=False, devices=None
):
    """The default tracker's `run_batch` outputs (StepOutput, leaves (R,T,…)), compiled
    once per config, shapes and device choice (model and params are traced arguments,
    so new values never recompile).

    devices: as `sharding.devices` (default: the process-wide choice, else all devices).
    With more than one, the R runs (and with batch_sequences the sequences) are split
    over them (`sharding.shard_batch`) and the outputs gathered: single-device arrays
    on every process, equal to the one-device outputs (in float32 up to XLA's
    batch-size-dependent rounding, see `sharding`)."""
    mesh = sharding.batch_mesh(devices)
    outs = _batch_jit(
        keys, model, params, initial_postures, observations, contexts, config, bool(batch_sequences), mesh
    )
    return outs if mesh is None else sharding.to_local(outs)


#: the compiled batches so far (tests count compilations with it)
_batch_outputs._cache_size = _batch_jit._cache_size


# ----------------------------------------------------------------------------- helpers


def make_contexts(camera: camera_mod.Camera, roots, lengths):
    """Contexts for T frames: a fixed camera and limb lengths, per-frame roots (T,3)."""
    roots = jnp.asarray(roots)
    T = roots.shape[0]
    cam = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(jnp.asarray(a), (T,) + jnp.shape(a)), camera)
    lengths = jnp.asarray(lengths)
    return Context(camera=cam, root=roots, lengths=jnp.broadcast_to(lengths, (T,) + lengths.shape[-1:]))


def observe(
    camera: camera_mod.Camera, joints, joint_ids=None, unlabeled: bool = False, noise_px: float = 0.0, key=None
):
    """Observations by projecting 3D joints (T,15,3) with a camera (§6.3.4).

    joint_ids: the observed joints (default all 15).  Labeled: (T,15,2) points with a
    mask selecting joint_ids.  Unlabeled: only the observed joints' points, (T,J,2),
    all valid, order unknown to the tracker.  noise_px: std of Gaussian pixel noise
    added to the points (needs key).
    """
    joints = jnp.asarray(joints)
    ids = tuple(range(body.N_JOINTS)) if joint_ids is None else tuple(int(j) for j in joint_ids)
    pts = camera_mod.project(camera, joints)  # (T,15,2)
    if noise_px:
        if key is None:
            raise ValueError("observe: noise_px needs a key")
        pts = pts + noise_px * jax.random.normal(key, pts.shape, pts.dtype)
    T = joints.shape[0]
    if unlabeled:
        sel = pts[:, jnp.asarray(ids)]
        return Observation(points2d=sel, mask=jnp.ones(sel.shape[:2], bool))
    mask = np.zeros((body.N_JOINTS,), bool)
    mask[list(ids)] = True
    return Observation(points2d=pts, mask=jnp.broadcast_to(jnp.asarray(mask), (T, body.N_JOINTS)))


class TrackResult(NamedTuple):
    """Output of `track_sequence` (NumPy arrays).

    frames: (T′,) indices into the ground truth of the tracked frames (d..T−1);
    estimates: (R,T′,b); joints: (R,T′,15,3) m; errors: (R,T′) mm (eq. 6.1);
    outputs: the full StepOutput (R,T′,…); summary: Table 6.3 row (RunSummary);
    camera: the Camera used.
    """

    frames: np.ndarray
    estimates: np.ndarray
    joints: np.ndarray
    errors: np.ndarray
    outputs: StepOutput
    summary: RunSummary
    camera: camera_mod.Camera


class Protocol(NamedTuple):
    """The inputs of the thesis's tracking experiment on one ground-truth sequence
    (§6.3.4), as `protocol` derives them.

    gt: (T,15,3) the ground truth (the model's dtype; a missing joint NaN); camera: the Camera;
    initial_postures: (d,b) its first d postures in the aSpace; observations /
    contexts: frames d..T−1 (leading T−d axis); keys: (R,) one key per run."""

    gt: jnp.ndarray
    camera: camera_mod.Camera
    initial_postures: jnp.ndarray
    observations: Observation
    contexts: Context
    keys: jnp.ndarray


def person_lengths(joints_gt, model_lengths=None) -> np.ndarray:
    """The tracked person's limb lengths from a ground truth that may miss joints.

    joints_gt (T,15,3) m, a missing joint NaN; model_lengths: (12,) the model's mean
    training proportions (`ActionModel.lengths`).  Each limb is the mean of its length
    over the frames where both its joints are present.  A limb missing in every frame
    (neck→head when no marker gives the head) is the model's length scaled to the
    person: model_lengths[l] · Σ_known person / Σ_known model, over the limbs the ground
    truth does give (the person is taken to have the training bodies' proportions, at
    their own size).  Only what the tracker draws depends on such a limb (its joints
    are never observed nor scored).  -> (12,) float64.  ValueError when a limb is
    missing and the model has no lengths, or when no limb is present at all."""
    g = np.asarray(joints_gt, np.float64)
    n = np.linalg.norm(g[:, body.LIMB_END] - g[:, body.LIMB_START], axis=-1)  # (T,12)
    ok = np.isfinite(n)
    have = ok.any(axis=0)
    if not have.any():
        raise ValueError("joints_gt: no limb has both its joints in any frame (no limb length to track with)")
    lengths = np.where(have, np.where(ok, n, 0.0).sum(axis=0) / np.maximum(ok.sum(axis=0), 1), np.nan)
    if have.all():
        return lengths
    lost = [body.LIMB_NAMES[i] for i in np.flatnonzero(~have)]
    if model_lengths is None:
        raise ValueError(
            f"joints_gt: limb(s) {', '.join(lost)} missing in every frame and the model has no "
            "limb lengths to take them from (trained before they were stored); retrain it"
        )
    ref = np.asarray(model_lengths, np.float64)
    scale = lengths[have].sum() / ref[have].sum()
    return np.where(have, lengths, scale * ref)


def partial_project(space, psi):
    """Postures into the aSpace when some direction cosines are missing (NaN): for
    each posture, the least-squares coordinates x of its present components,
    argmin ‖U_k x − (ψ_k − ψ̄_k)‖ over the rows k it has (eq. 4.8 restricted to them;
    with every component present it is eq. 4.8, as U is orthonormal).
    space: ASpace; psi (M,36) -> (M,b) float64."""
    psi = np.asarray(psi, np.float64)
    mean, basis = np.asarray(space.mean, np.float64), np.asarray(space.basis, np.float64)
    out = np.empty((psi.shape[0], basis.shape[1]))
    for i, row in enumerate(psi):
        k = np.isfinite(row)
        out[i] = np.linalg.lstsq(basis[k], row[k] - mean[k], rcond=None)[0]
    return out


def protocol(
    key,
    model: ActionModel,
    joints_gt,
    camera="lateral",
    joint_ids=None,
    config: TrackerConfig | None = None,
    params: TrackerParams | None = None,
    runs: int = 30,
    noise_px: float = 0.0,
) -> Protocol:
    """Check a ground-truth sequence and derive what the thesis's experiment tracks
    (arguments as `track_sequence`): 2D observations are the projected ground truth (+
    optional pixel noise), root and limb lengths come from the ground truth, the first d
    postures (projected into the aSpace) initialise the tracker.  -> Protocol.

    Missing joints (NaN in joints_gt: a marker set without head markers) are never
    observed (their mask is False), the limb lengths are `person_lengths`, the first
    postures `partial_project`ions of the limbs present, and the error counts only the
    joints present (`evaluate.joint_error_mm`).  The pelvis gives the root and the
    camera, so it must be present in every frame.  Complete ground truth takes exactly
    the thesis's path."""
    config = config or TrackerConfig.defaults()
    params = params or TrackerParams.defaults()
    gt = jnp.asarray(joints_gt)
    d = int(config.d)
    if gt.ndim != 3 or gt.shape[1:] != (body.N_JOINTS, 3):
        raise ValueError(f"joints_gt: expected shape (T, {body.N_JOINTS}, 3), got {tuple(gt.shape)}")
    if gt.shape[0] <= d:
        raise ValueError(f"joints_gt: need more than d={d} frames to track, got {gt.shape[0]}")
    g = np.asarray(gt)
    complete = bool(np.all(np.isfinite(g)))
    if not complete:
        if np.isinf(g).any():
            raise ValueError("joints_gt: contains inf (a missing joint is NaN; inf is no position)")
        present = np.isfinite(g).all(axis=-1)  # (T,15)
        # a joint is missing as a whole: a NaN in one coordinate only is damage, not absence
        partial = np.isnan(g).any(axis=-1) & ~np.isnan(g).all(axis=-1)
        if partial.any():
            t, j = np.argwhere(partial)[0]
            raise ValueError(
                f"joints_gt: joint {body.JOINTS[j]} of frame {t} has a NaN coordinate beside finite "
                "ones (a missing joint is NaN in all three)"
            )
        if not present[:, body.PELVIS].all():
            frames = np.flatnonzero(~present[:, body.PELVIS])
            raise ValueError(
                f"joints_gt: the pelvis is missing in {len(frames)} frame(s) (first {frames[0]}); "
                "the protocol takes the root and the camera from it"
            )
    build(model, config, params)  # checks the config against the model
    for name in ("alpha", "gamma", "k", "noise_scale"):
        v = np.asarray(getattr(params, name))
        if not np.all(v > 0):
            raise ValueError(f"params.{name}: expected a positive value, got {v}")
    dtype = model.mean.dtype
    gt = gt.astype(dtype)
    roots = gt[:, body.PELVIS]
    if isinstance(camera, str):
        camera = camera_mod.viewpoint(camera, np.asarray(roots))
    camera = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), camera)
    k_obs, k_runs = jax.random.split(key)
    observations = observe(camera, gt[d:], joint_ids, bool(config.unlabeled), noise_px, k_obs)
    if complete:
        initial = aspace_mod.project(model.space, body.directions(gt[:d]))
        lengths = body.limb_lengths(gt)
    else:
        # a missing joint is never observed: its mask is False (its projection is NaN
        # too, which `likelihood.valid_mask` would drop as well; the mask says it)
        seen = jnp.asarray(present[d:])
        if bool(config.unlabeled):
            ids = tuple(range(body.N_JOINTS)) if joint_ids is None else tuple(int(j) for j in joint_ids)
            seen = seen[:, jnp.asarray(ids)]
        observations = observations._replace(mask=observations.mask & seen)
        initial = jnp.asarray(partial_project(model.space, np.asarray(body.directions(gt[:d]))), dtype)
        lengths = jnp.asarray(person_lengths(g, model.lengths), dtype)
    return Protocol(
        gt=gt,
        camera=camera,
        initial_postures=initial,
        observations=observations,
        contexts=make_contexts(camera, roots[d:], lengths),
        keys=jax.random.split(k_runs, int(runs)),
    )


def track_result(p: Protocol, outputs: StepOutput) -> TrackResult:
    """The TrackResult of the runs' outputs (R,T−d,…) on a `protocol`'s sequence."""
    d = p.gt.shape[0] - p.observations.mask.shape[0]
    errors = np.asarray(joint_error_mm(outputs.joints, p.gt[d:][None]))
    outs = jax.tree_util.tree_map(np.asarray, outputs)
    return TrackResult(
        frames=np.arange(d, p.gt.shape[0]),
        estimates=outs.estimate,
        joints=outs.joints,
        errors=errors,
        outputs=outs,
        summary=summarise_runs(errors, outs.joints),
        camera=p.camera,
    )


def track_sequence(
    key,
    model: ActionModel,
    joints_gt,
    camera="lateral",
    joint_ids=None,
    config: TrackerConfig | None = None,
    params: TrackerParams | None = None,
    runs: int = 30,
    noise_px: float = 0.0,
    devices=None,
) -> TrackResult:
    """The thesis's tracking experiment on one ground-truth sequence (§6.3.4).

    joints_gt: (T,15,3) in the performance frame (a joint no marker gives NaN, see
    `protocol`); camera: a Camera or 'lateral' /
    'frontal' (centred on the sequence's pelvis trajectory); joint_ids: the observed
    joints (default all; `body.JOINT_SETS['3']` for head, L wrist, L heel).
    The inputs are `protocol`'s; frames d..T−1 are tracked.  All `runs` runs go
    through one vmapped `run_batch` call, split over ``devices`` (`sharding.devices`;
    default the process-wide choice, else all devices) when there are several.
    """
    config = config or TrackerConfig.defaults()
    params = params or TrackerParams.defaults()
    p = protocol(key, model, joints_gt, camera, joint_ids, config, params, runs, noise_px)
    T = p.observations.mask.shape[0]
    obs, ctxs = pad_frames(p.observations, p.contexts)
    outs = _batch_outputs(p.keys, model, params, p.initial_postures, obs, ctxs, config, devices=devices)
    return track_result(p, jax.tree_util.tree_map(lambda a: a[:, :T], outs))


#: sequences are tracked padded to a multiple of this many frames (`pad_frames`)
PAD_FRAMES = 32


def pad_frames(observations: Observation, contexts: Context, multiple: int = PAD_FRAMES):
    """Observations and contexts (leading T axis) padded at the end to a multiple of
    ``multiple`` frames: unobserved frames (mask False) with the last frame's context.
    The filter is causal and draws its randomness frame by frame, so the outputs of the
    real frames are those of the unpadded sequence, while sequences of nearby lengths
    share one compiled program (an experiment tracks dozens of lengths).
    -> (observations, contexts) of T' ≥ T frames."""
    T = observations.mask.shape[0]
    extra = -T % int(multiple)
    if extra == 0:
        return observations, contexts
    tail = lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], extra, axis=0)], axis=0)
    obs = Observation(
        points2d=tail(observations.points2d),
        mask=jnp.concatenate(
            [jnp.asarray(observations.mask, bool), jnp.zeros((extra,) + observations.mask.shape[1:], bool)], axis=0
        ),
    )
    return obs, jax.tree_util.tree_map(tail, contexts)
