"""Proposals: how particles move from frame t−1 to frame t (Algorithm 5.1 steps 2-4).

A proposal is a `Proposal`, six parts the filter uses:

- ``cache(state) -> pytree``: what the proposal precomputes from the history for the
  next frame (carried in `TrackerState.cache`);
- ``prepare(state, context) -> tables``: tables shared by every draw of one frame (the
  PFT's N×F match table), computed once per frame and reused by every rejection stage;
- ``sample``, a `state.ProposalSample`: one prediction per parent index (M,).  Its
  ``aux`` is a dict of per-prediction arrays (leading axis M) that the filter keeps per
  slot through the rejection redraws; its entry ``"log_weight"`` (M,), when present, is
  added to the prediction's log weight (an importance correction, or a zero-valued
  factor that carries a gradient, see `differentiable`); the other entries are
  per-particle state kept in `TrackerState.aux` for the next frame;
- ``can_reject``: a static bool; False skips the rejection stages altogether;
- ``init_aux(state) -> dict``: that per-particle state before the first frame (the
  keys, shapes and dtypes that ``sample`` returns for N particles, without
  "log_weight");
- ``admissible(predictions (M,b), aux) -> (predictions, aux)`` or None: the nearest
  posture the proposal would accept (and its aux to match), for the slots still
  rejected when a frame's redraws are spent (`TrackerConfig.fallback` "nearest"); None
  keeps the rejected prediction.

A plain function, a `state.ProposalFunction`, is a proposal too (`from_function`: no
cache, no per-frame tables; aux may hold only "log_weight").  One that never rejects should say so, ``from_function(fn,
can_reject=False)``: the filter then skips the redraw stages.

The thesis's variants (§6.3.4) are built here from the same pieces: `pft` (match +
learnt dynamics + posture filter), `npft` (the same without the filter) and `generic`
(constant velocity + fixed noise, no matching).
"""

from __future__ import annotations

from functools import partial
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax.prior import frame_index, matching
from aspace_jax.prior.action_model import ActionModel
from aspace_jax.tracker import dynamics, posture_filter
from aspace_jax.tracker.state import ProposalFunction, ProposalSample, TrackerParams


class Proposal(NamedTuple):
    """The parts of a proposal (see the module docstring for each signature)."""

    cache: Callable
    prepare: Callable
    sample: ProposalSample
    can_reject: bool = True
    init_aux: Callable = None
    admissible: Callable = None

    def initial_aux(self, state) -> dict:
        """`init_aux(state)`, or {} when the proposal keeps no per-particle state."""
        return {} if self.init_aux is None else self.init_aux(state)


def _nothing(*_):
    return ()


def from_function(fn: ProposalFunction, can_reject: bool = True) -> Proposal:
    """A `Proposal` from a plain `state.ProposalFunction` ``fn(key, state, parents,
    context) -> (predictions (M,b), accepted (M,), aux)``; nothing is cached or prepared
    per frame."""
    return Proposal(cache=_nothing, prepare=_nothing, sample=partial(sample_function, fn=fn), can_reject=can_reject)


def sample_function(key, state, parents, context, tables, *, fn: ProposalFunction):
    """The draw of a `from_function` proposal: ``fn``'s, its aux checked ({} or
    {"log_weight": (M,)}; None counts as {})."""
    phi, ok, aux = fn(key, state, parents, context)
    aux = {} if aux is None else aux
    if not isinstance(aux, dict) or set(aux) - {"log_weight"}:
        raise ValueError(
            f"proposal: a plain-function proposal's aux must be {{}} or {{'log_weight': (M,)}}, "
            f"got {aux!r}; keep per-particle state with a Proposal and its init_aux"
        )
    return phi, ok, aux


def as_proposal(p) -> Proposal:
    """A `Proposal` as it is, a plain function wrapped by `from_function`."""
    if isinstance(p, Proposal):
        return p
    if not callable(p):
        raise ValueError(f"proposal: expected a Proposal or a function (key, state, parents, context), got {p!r}")
    return from_function(p)


#: per-frame probability that a particle's playback rate is redrawn uniformly
RATE_SWITCH = 0.05
#: share of the predictions of a model of several actions that move to another action
#: (with 1 %, a walk turning into a run, seen from the front with all joints, was never
#: relabelled: too few run particles to take the weight; 3 % relabels it in 0-0.07 s)
ACTION_SWITCH = 0.03


def learnt(model: ActionModel, params: TrackerParams, b_filt: int, gradient=None, rates=(1.0,)) -> Proposal:
    """Match (eq. 5.4-5.5), learnt dynamics (eq. 5.6) and posture filter (eq. 5.7 on
    the first b_filt aSpace dimensions; 0 accepts everything).

    gradient: None (the fast path, `sample_fast`: the match table has its own batching
    rule and is not differentiable) or a `differentiable.GradConfig`
    (`sample_differentiable`): the draws are made on stop-gradient values, predictions
    are reparameterised (φ′ differentiable in φ and noise_scale), and aux["log_weight"]
    carries the score of the match choice (value 0) and, under filter='sigmoid', the
    smooth stand-in of eq. 5.7 (then nothing is rejected).

    rates: the playback rates r of the match (`TrackerConfig.rates`); with any other set
    than (1.0,) a particle draws its window and its rate jointly and advances by its
    rate (`move_at_rates`).  A model of several actions: a share ACTION_SWITCH of the
    predictions moves to another action than the parent's (`switch_actions`; fast path
    only).

    Per-particle state (aux): "window" (N,) int32, the successor i+1 of the window each
    particle was matched to (with rates: the frame nearest the position reached; −1
    before the first frame); with rates also "rate" (N,) int32, the index of its rate."""
    b_filt = int(b_filt)
    soft = gradient is not None and gradient.filter == "sigmoid"
    rates = tuple(float(r) for r in rates)
    R = len(rates)
    settings = LearntSettings(
        model=model,
        params=params,
        b_filt=b_filt,
        rates=rates,
        rate_values=jnp.asarray(rates, model.mean.dtype),
        log_switch=jnp.log((1.0 - RATE_SWITCH) * jnp.eye(R) + RATE_SWITCH / R).astype(model.mean.dtype),
    )
    if gradient is None:
        prepare, sample = partial(match_table, settings=settings), partial(sample_fast, settings=settings)
    else:
        prepare = partial(match_table_differentiable, settings=settings)
        sample = partial(sample_differentiable, settings=settings, gradient=gradient)
    return Proposal(
        cache=partial(window_cache, model=model, rates=rates),
        prepare=prepare,
        sample=sample,
        can_reject=b_filt > 0 and not soft,
        init_aux=partial(initial_windows, rates=rates),
        admissible=partial(nearest_admissible, settings=settings),
    )


class LearntSettings(NamedTuple):
    """What `learnt` binds to its parts: the model, the parameters, b_filt (eq. 5.7),
    the playback rates (tuple of floats), their values (R,) in the model's dtype, and
    log_switch (R,R), the log of the sticky rate prior (RATE_SWITCH, `move_at_rates`)."""

    model: ActionModel
    params: TrackerParams
    b_filt: int
    rates: tuple
    rate_values: jnp.ndarray
    log_switch: jnp.ndarray

    @property
    def plain(self) -> bool:
        """Whether the one rate is the thesis's (1.0,)."""
        return self.rates == (1.0,)


def nearest_admissible(phi, aux, *, settings: LearntSettings):
    """The posture filter's nearest admissible posture of each prediction, in the band
    of the frame it reached (aux "window"; with rates the nearest frame, where the
    filter interpolates).  phi (M,b) -> (phi′ (M,b), aux unchanged)
    (`posture_filter.nearest_inside`)."""
    return posture_filter.nearest_inside(settings.model, phi, aux["window"], settings.params.k, settings.b_filt), aux


def window_cache(state, *, model: ActionModel, rates: tuple):
    """The learnt proposals' cache (`TrackerState.cache`): the history's part of eq. 5.4
    for every window, (F,) (`matching.window_terms`); with several rates a dict of the
    per-rate terms (R,F) and their "shared" part −log Σ_r exp(−terms_r) (F,)."""
    dtype = state.particles.dtype
    if rates == (1.0,):
        return matching.window_terms(model, state.history).astype(dtype)
    per_rate = jnp.stack([matching.window_terms(model, state.history, r) for r in rates]).astype(dtype)
    return {"shared": -jax.nn.logsumexp(-per_rate, axis=0), "per_rate": per_rate}


def shared_terms(cache, plain: bool):
    """The history terms of the match table (F,): the cache itself at one rate, else its
    part shared by the rates (`window_cache`)."""
    return cache if plain else cache["shared"]


def match_table(state, context, *, settings: LearntSettings):
    """The fast path's per-frame tables (``prepare``): the N×F match table of the
    particles and its block sums (`dynamics.match_weights`, custom batching rule)."""
    model, alpha = settings.model, settings.params.alpha
    shared = shared_terms(state.cache, settings.plain)
    w, bcum = dynamics.match_weights(model, state.history, state.particles, alpha, shared)
    return w, bcum


def match_table_differentiable(state, context, *, settings: LearntSettings):
    """`match_table` of the differentiable mode: the same table from stop-gradient inputs
    with plain differentiable operations (the draws carry no gradient)."""
    sg = jax.lax.stop_gradient
    model, alpha = settings.model, settings.params.alpha
    shared = sg(shared_terms(state.cache, settings.plain))
    w, bcum = dynamics.match_weights(model, sg(state.history), sg(state.particles), sg(alpha), shared, fast=False)
    return w, bcum


def initial_windows(state, *, rates: tuple) -> dict:
    """The learnt proposals' aux before the first frame: "window" −1 (none matched yet)
    and, with several rates, "rate" the index of rate 1 (else the first)."""
    aux = {"window": jnp.full(state.particles.shape[:1], -1, jnp.int32)}
    if rates != (1.0,):
        aux["rate"] = jnp.full(state.particles.shape[:1], rates.index(1.0) if 1.0 in rates else 0, jnp.int32)
    return aux


def draw_match(key_u, key_z, state, parents, tables, model: ActionModel):
    """Each parent's matched window i ~ s_i (eq. 5.5, from the frame's table), the
    standard normals of its noise and its posture.  parents (M,) -> (i (M,) int32,
    z (M,b), φ_parent (M,b))."""
    dtype = state.particles.dtype
    M = parents.shape[0]
    i = dynamics.sample_weights(
        tables[0], tables[1], parents, jax.random.uniform(key_u, (M,), dtype=dtype), n_valid=model.mean.shape[-2]
    )
    z = dynamics.draw_normals(key_z, (M, state.particles.shape[1]), dtype)
    return i, z, state.particles[parents]


def switch_actions(key, state, parents, tables, i, parent_phi, model: ActionModel):
    """The action-switch moves of a model of several actions: with probability
    ACTION_SWITCH a prediction moves to another action than its parent's (its window's,
    else the one just drawn), to that action's window of largest s for the parent
    (`switch_windows`), starting from that action's mean posture there, φ′ = ψ̄_{i+1} +
    η(Σ_{i+1}).

    The match draws over the union of every action's windows (eq. 5.4-5.5), but a
    particle deep in one action's band almost never draws another's (its postures lie a
    few σ away from the other action's in the directions only that action uses), so a
    step from the parent could never be accepted there.  When the person changes action
    these particles take the weight; when not, they die at the next resampling.  Without
    the moves the tracker never switches.  -> (i (M,), φ_parent (M,b))."""
    dtype = state.particles.dtype
    M = parents.shape[0]
    A = model.n_actions
    k_sw, k_act = jax.random.split(jax.random.fold_in(key, 1))
    sw = jax.random.uniform(k_sw, (M,), dtype=dtype) < ACTION_SWITCH
    prev = state.aux["window"][parents] if state.aux is not None and "window" in state.aux else i
    cur = frame_index.frame_action(model, jnp.where(prev >= 0, prev, i))
    new_a = (cur + 1 + jax.random.randint(k_act, (M,), 0, A - 1)) % A
    i, sw = switch_windows(model, tables[0], parents, sw, new_a, i)
    return i, jnp.where(sw[:, None], model.mean[i].astype(dtype), parent_phi)


def switch_windows(model: ActionModel, w, parents, sw, new_a, i):
    """The windows of the action-switch moves: for each prediction with ``sw``, its
    parent's window of largest s (row ``parents`` of the match table w (N,FP)) among
    action ``new_a``'s frames; the others keep ``i``.  -> (i (M,) int32, sw (M,) bool).

    Only the switching predictions' rows are searched: an argmax over every row of the
    table, per action, costs more than the rest of the step.  At most K =
    3·ACTION_SWITCH·M + 16 of them (a static size; a larger share is a binomial tail
    beyond 10 standard deviations for M ≥ 100, whose extra switches are dropped)."""
    M = parents.shape[0]
    F = model.F
    K = int(min(M, np.ceil(3.0 * ACTION_SWITCH * M) + 16))
    idx = jnp.nonzero(sw, size=K, fill_value=M)[0]  # the first K switching predictions
    got = idx < M
    safe = jnp.minimum(idx, M - 1)
    rows = w[parents[safe]]  # (K,FP)
    col = jnp.pad(frame_index.frame_action(model, jnp.arange(F)), (0, w.shape[-1] - F), constant_values=-1)
    best = jnp.argmax(jnp.where(col[None, :] == new_a[safe][:, None], rows, -1.0), axis=-1).astype(jnp.int32)
    at = jnp.where(got, idx, M)  # out of range: dropped
    kept = jnp.zeros((M,), bool).at[at].set(True, mode="drop")
    win = jnp.zeros((M,), jnp.int32).at[at].set(best, mode="drop")
    return jnp.where(kept, win, i).astype(i.dtype), kept


def move_at_rate_one(parent_phi, i, z, settings: LearntSettings):
    """The thesis's step (eq. 5.6) and its posture filter (eq. 5.7, evaluated when the
    returned ``accept()`` is called).  -> (φ′ (M,b), i+1 (M,), accept, aux)."""
    model, params = settings.model, settings.params
    phi, nxt = dynamics.propagate(model, parent_phi, i, z, params.noise_scale)
    accept = lambda: posture_filter.accept(model, phi, nxt, params.k, settings.b_filt)  # noqa: E731
    return phi, nxt, accept, {"window": nxt.astype(jnp.int32)}


def move_at_rates(key, state, parents, parent_phi, i, z, settings: LearntSettings):
    """The step at a playback rate drawn with the window (eq. 5.4-5.6 at rates r).

    log s_{r,i} (eq. 5.4) has the history part of the window played at r
    (`matching.window_terms(..., rate)`) and the particle's own part of rate 1 — the
    window ends at ψ̄_i with direction v_i at every rate (v_i is the direction of motion
    at i; the rate changes the pace, not where the motion goes).  So s_{r,i} = s_i^own ·
    exp(−shared_r,i) and the joint draw (r, i) ∝ s over all rates and windows factorises
    exactly: i from the match table with the shared part −log Σ_r exp(−shared_r,i), then
    r | i ∝ exp(−shared_r,i), the same for every particle, times a sticky prior that keeps
    the parent's rate (a switch to a uniformly drawn rate with probability RATE_SWITCH per
    frame: a performer keeps their pace, and without it the rate is redrawn nearly
    uniformly every frame, the history alone telling rates apart only weakly; the draw of
    i keeps the rate-uniform marginal, so with the prior the pair is a proposal, not the
    exact joint posterior).  The particle then advances by r frames
    (`dynamics.propagate_rate`) and the posture filter checks it there
    (`posture_filter.accept_at`).
    -> (φ′ (M,b), the frame nearest the position reached (M,), accept, aux, rate logits
    (M,R), drawn rate indices (M,))."""
    model, params = settings.model, settings.params
    dtype = state.particles.dtype
    rate_logits = -state.cache["per_rate"][:, i].T  # (M,R)
    if state.aux is not None and "rate" in state.aux:
        rate_logits = rate_logits + settings.log_switch[state.aux["rate"][parents]]
    ri = jax.random.categorical(key, jax.lax.stop_gradient(rate_logits), axis=-1).astype(jnp.int32)
    rate = settings.rate_values[ri].astype(dtype)
    phi, pos = dynamics.propagate_rate(model, parent_phi, i, rate, z, params.noise_scale)
    nxt = jnp.where(pos[2] < 0.5, pos[0], pos[1])
    accept = lambda: posture_filter.accept_at(model, phi, pos, params.k, settings.b_filt)  # noqa: E731
    return phi, nxt, accept, {"window": nxt.astype(jnp.int32), "rate": ri}, rate_logits, ri


def move(key, state, parents, parent_phi, i, z, settings: LearntSettings):
    """`move_at_rate_one` at the one rate (1.0,), else `move_at_rates` (key: the rate
    draw's).  -> (φ′ (M,b), nxt (M,), accept, aux, rate logits (M,R) or None, rate
    indices (M,) or None)."""
    if settings.plain:
        return move_at_rate_one(parent_phi, i, z, settings) + (None, None)
    return move_at_rates(key, state, parents, parent_phi, i, z, settings)


def draw_keys(key, settings: LearntSettings):
    """The draw's keys: the match's uniforms, the noise, and the rate (None at one rate)."""
    if settings.plain:
        ku, kz = jax.random.split(key)
        return ku, kz, None
    ku, kz, kr = jax.random.split(key, 3)
    return ku, kz, kr


def sample_fast(key, state, parents, context, tables, *, settings: LearntSettings):
    """The learnt proposals' draw, fast path (`state.ProposalSample`): match, action
    switch (a model of several actions), step at rate 1 or at a drawn rate, posture
    filter."""
    model = settings.model
    ku, kz, kr = draw_keys(key, settings)
    i, z, parent_phi = draw_match(ku, kz, state, parents, tables, model)
    if model.n_actions > 1:
        i, parent_phi = switch_actions(kz, state, parents, tables, i, parent_phi, model)
    phi, _, accept, aux, _, _ = move(kr, state, parents, parent_phi, i, z, settings)
    return phi, accept(), aux


def sample_differentiable(key, state, parents, context, tables, *, settings: LearntSettings, gradient):
    """The learnt proposals' draw in the differentiable mode (`state.ProposalSample`):
    the fast path's draws without the action switch (its moves have no score term), with
    aux["log_weight"] the zero-valued score of the match (and rate) choice, log p −
    sg(log p), and under filter='sigmoid' the smooth posture filter
    (`posture_filter.soft_accept_log`) in place of the rejection."""
    model, params, plain = settings.model, settings.params, settings.plain
    soft = gradient.filter == "sigmoid"
    ku, kz, kr = draw_keys(key, settings)
    dtype = state.particles.dtype
    M = parents.shape[0]
    i, z, parent_phi = draw_match(ku, kz, state, parents, tables, model)
    phi, nxt, accept, aux, rate_logits, ri = move(kr, state, parents, parent_phi, i, z, settings)
    ok = jnp.ones((M,), bool) if soft else accept()
    log_f = jnp.zeros((M,), dtype)
    if gradient.match_score:
        shared = shared_terms(state.cache, plain)
        log_s = matching.log_similarity_split(model, shared, state.history, parent_phi, params.alpha)
        logp = jnp.take_along_axis(jax.nn.log_softmax(log_s, axis=-1), i[:, None], axis=-1)[:, 0]
        if not plain:
            lr = jnp.take_along_axis(jax.nn.log_softmax(rate_logits, axis=-1), ri[:, None], axis=-1)[:, 0]
            logp = logp + lr
        log_f = log_f + (logp - jax.lax.stop_gradient(logp))
    if soft:
        if not plain:
            raise ValueError("gradient: filter='sigmoid' is not available with several playback rates")
        temperature = float(gradient.temperature)
        log_f = log_f + posture_filter.soft_accept_log(model, phi, nxt, params.k, settings.b_filt, temperature)
    return phi, ok, {**aux, "log_weight": log_f}


def pft(model: ActionModel, params: TrackerParams, b_filt: int = 3, gradient=None, rates=(1.0,)) -> Proposal:
    """The thesis's tracker (PFT): `learnt` with the posture filter on b_filt dims."""
    return learnt(model, params, b_filt, gradient, rates)


def npft(model: ActionModel, params: TrackerParams, gradient=None, rates=(1.0,)) -> Proposal:
    """The tracker without the posture filter (NPFT, §6.3.4)."""
    return learnt(model, params, 0, gradient, rates)


def generic(model: ActionModel, params: TrackerParams) -> Proposal:
    """The generic PF of §6.3.4: φ′ = φ + (φ̂_{t−1} − φ̂_{t−2}) + noise_scale·η(Σ_generic)
    (`dynamics.propagate_generic`); no matching, nothing rejected."""
    sample = partial(sample_generic, chol=dynamics.generic_chol(model), params=params)
    return Proposal(cache=_nothing, prepare=_nothing, sample=sample, can_reject=False)


def sample_generic(key, state, parents, context, tables, *, chol, params: TrackerParams):
    """The generic PF's draw: constant velocity of the last two estimates plus
    noise_scale·η(Σ_generic), chol (b,b) its Cholesky factor; nothing rejected."""
    dtype = state.particles.dtype
    velocity = state.estimate - state.history[-1]
    z = dynamics.draw_normals(key, (parents.shape[0], state.particles.shape[1]), dtype)
    phi = dynamics.propagate_generic(state.particles[parents], velocity, chol.astype(dtype), z, params.noise_scale)
    return phi, jnp.ones((parents.shape[0],), bool), {}


def for_variant(
    variant: str, model: ActionModel, params: TrackerParams, b_filt: int, gradient=None, rates=(1.0,)
) -> Proposal:
    """The proposal of a `TrackerConfig.variant` ('pft' | 'npft' | 'generic'); the PFT
    and NPFT differ only in b_filt (0 for the NPFT); rates: `TrackerConfig.rates` (the
    generic PF matches nothing, so it has none)."""
    if variant == "generic":
        return generic(model, params)
    if variant in ("pft", "npft"):
        return learnt(model, params, b_filt, gradient, rates)
    raise ValueError(f"variant: expected 'pft', 'npft' or 'generic', got {variant!r}")
