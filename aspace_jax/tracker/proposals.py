"""Proposals: how particles move from frame t−1 to frame t (Algorithm 5.1 steps 2-4).

A proposal is a `Proposal`, five parts the filter uses:

- ``cache(state) -> pytree``: what the proposal precomputes from the history for the
  next frame (carried in `TrackerState.cache`);
- ``prepare(state, context) -> frame``: tables shared by every draw of one frame (the
  PFT's N×F match table), computed once per frame and reused by every rejection stage;
- ``sample(key, state, parents, context, frame) -> (predictions (M,b), accepted (M,)
  bool, aux)``: one prediction per parent index (M,).  ``aux`` is a dict of
  per-prediction arrays (leading axis M) that the filter keeps per slot through the
  rejection redraws; its entry ``"log_weight"`` (M,), when present, is added to the
  prediction's log weight (an importance correction, or a zero-valued factor that
  carries a gradient, see `differentiable`); the other entries are per-particle state
  kept in `TrackerState.aux` for the next frame;
- ``can_reject``: a static bool; False skips the rejection stages altogether;
- ``init_aux(state) -> dict``: that per-particle state before the first frame (the
  keys, shapes and dtypes that ``sample`` returns for N particles, without
  "log_weight").

A plain function ``(key, state, parents, context) -> (predictions, accepted, aux)`` is
a proposal too (`from_function`: no cache, no per-frame tables; aux may hold only
"log_weight").  One that never rejects should say so, ``from_function(fn,
can_reject=False)``: the filter then skips the redraw stages.

The thesis's variants (§6.3.4) are built here from the same pieces: `pft` (match +
learnt dynamics + posture filter), `npft` (the same without the filter) and `generic`
(constant velocity + fixed noise, no matching).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax.prior import frame_index, matching
from aspace_jax.prior.action_model import ActionModel
from aspace_jax.tracker import dynamics, posture_filter
from aspace_jax.tracker.state import TrackerParams


class Proposal(NamedTuple):
    """The parts of a proposal (see the module docstring for each signature)."""

    cache: Callable
    prepare: Callable
    sample: Callable
    can_reject: bool = True
    init_aux: Callable = None

    def initial_aux(self, state) -> dict:
        """`init_aux(state)`, or {} when the proposal keeps no per-particle state."""
        return {} if self.init_aux is None else self.init_aux(state)


def _nothing(*_):
    return ()


def from_function(fn, can_reject: bool = True) -> Proposal:
    """A `Proposal` from a plain ``fn(key, state, parents, context) -> (predictions
    (M,b), accepted (M,), aux)``; nothing is cached or prepared per frame."""

    def sample(key, state, parents, context, frame):
        phi, ok, aux = fn(key, state, parents, context)
        aux = {} if aux is None else aux
        if not isinstance(aux, dict) or set(aux) - {"log_weight"}:
            raise ValueError(
                f"proposal: a plain-function proposal's aux must be {{}} or {{'log_weight': (M,)}}, "
                f"got {aux!r}; keep per-particle state with a Proposal and its init_aux"
            )
        return phi, ok, aux

    return Proposal(cache=_nothing, prepare=_nothing, sample=sample, can_reject=can_reject)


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


def _switch_windows(model: ActionModel, w, parents, sw, new_a, i):
    """The windows of the action-switch moves: for each prediction with ``sw``, its
    parent's window of largest s (row ``parents`` of the match table w (N,FP)) among
    action ``new_a``'s frames; the others keep ``i``.  -> (i (M,) int32, sw (M,) bool).

    Only the switching predictions' rows are searched: an argmax over every row of the
    table, per action, cost more than the rest of the step (12 of 24 ms at N = 10,000,
    two actions, on CPU).  At most K = 3·ACTION_SWITCH·M + 16 of them (a static size; a
    larger share is a binomial tail beyond 10 standard deviations for M ≥ 100, whose
    extra switches are dropped)."""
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


def learnt(model: ActionModel, params: TrackerParams, b_filt: int, gradient=None, rates=(1.0,)) -> Proposal:
    """Match (eq. 5.4-5.5), learnt dynamics (eq. 5.6) and posture filter (eq. 5.7 on
    the first b_filt aSpace dimensions; 0 accepts everything).

    gradient: None (the fast path: the match table has its own batching rule and is
    not differentiable) or a `differentiable.GradConfig`: the draws are made on
    stop-gradient values, predictions are reparameterised (φ′ differentiable in φ and
    noise_scale), and aux["log_weight"] carries the score of the match choice (value 0)
    and, under filter='sigmoid', the smooth stand-in of eq. 5.7 (then nothing is
    rejected).

    rates: the playback rates r of the match (`TrackerConfig.rates`).  With any other
    set than (1.0,), the windows of every rate are matched: log s_{r,i} (eq. 5.4) has
    the history part of the window played at r (`matching.window_terms(..., rate)`) and
    the particle's own part of rate 1 — the window ends at ψ̄_i with direction v_i at
    every rate (v_i is the direction of motion at i; the rate changes the pace, not
    where the motion goes).  So s_{r,i} = s_i^own · exp(−shared_r,i) and the joint draw
    (r, i) ∝ s over all rates and windows factorises exactly: i from the match table
    with the shared part −log Σ_r exp(−shared_r,i), then r | i ∝ exp(−shared_r,i), the
    same for every particle, times a sticky prior that keeps the parent's rate (a
    switch to a uniformly drawn rate with probability RATE_SWITCH per frame: a
    performer keeps their pace, and without it the rate is redrawn nearly uniformly
    every frame, the history alone telling rates apart only weakly; the draw of i keeps
    the rate-uniform marginal, so with the prior the pair is a proposal, not the exact
    joint posterior).  The particle then advances by r frames
    (`dynamics.propagate_rate`) and the posture filter checks it there
    (`posture_filter.accept_at`).

    A model of several actions: the match draws over the union of every action's windows
    (eq. 5.4-5.5), but a particle deep in one action's band almost never draws another's
    (its postures lie a few σ away from the other action's in the directions only that
    action uses).  So a share ACTION_SWITCH of the predictions instead moves to another
    action than the parent's: to that action's window of largest s for the parent,
    starting from that action's mean posture there, φ′ = ψ̄_{i+1} + η(Σ_{i+1}).  When
    the person changes action these particles take the weight; when not, they die at the
    next resampling.  0.03 per prediction and frame (ACTION_SWITCH; measured on S1+R1
    joined and on S2, 10 runs, eq. 5.10 summed over the joints): the switch is recognised
    0-0.07 s after it happens in every cell; with 0.01 the walk joined to a run, seen
    from the front with all joints, was never relabelled (too few run particles to take
    the weight).  The moves cost the walks that never switch almost nothing: with each
    action in its own directions (`action_model.Segments`, dims) S1 and S2 are within
    0.2 mm of the walking model or better in every cell.  Without the moves the tracker
    never switches.  Not in the differentiable mode.

    Per-particle state (aux): "window" (N,) int32, the successor i+1 of the window each
    particle was matched to (with rates: the frame nearest the position reached; −1
    before the first frame); with rates also "rate" (N,) int32, the index of its rate."""
    b_filt = int(b_filt)
    F = model.mean.shape[-2]
    soft = gradient is not None and gradient.filter == "sigmoid"
    sg = jax.lax.stop_gradient
    rates = tuple(float(r) for r in rates)
    plain = rates == (1.0,)
    rate_arr = jnp.asarray(rates, model.mean.dtype)
    A = model.n_actions
    # the switch moves have no score term: the differentiable mode keeps the plain match
    switching = A > 1 and gradient is None
    R = len(rates)
    log_switch = jnp.log((1.0 - RATE_SWITCH) * jnp.eye(R) + RATE_SWITCH / R).astype(model.mean.dtype)

    def shared_of(cache_):
        return cache_ if plain else cache_["shared"]

    def cache(state):
        dtype = state.particles.dtype
        if plain:
            return matching.window_terms(model, state.history).astype(dtype)
        per_rate = jnp.stack([matching.window_terms(model, state.history, r) for r in rates]).astype(dtype)
        return {"shared": -jax.nn.logsumexp(-per_rate, axis=0), "per_rate": per_rate}

    def prepare(state, context):
        if gradient is None:
            w, bcum = dynamics.match_weights(
                model, state.history, state.particles, params.alpha, shared_of(state.cache)
            )
        else:
            w, bcum = dynamics.match_weights(
                model, sg(state.history), sg(state.particles), sg(params.alpha), sg(shared_of(state.cache)), fast=False
            )
        return w, bcum

    def sample(key, state, parents, context, frame):
        if plain:
            ku, kz = jax.random.split(key)
        else:
            ku, kz, kr = jax.random.split(key, 3)
        dtype = state.particles.dtype
        M = parents.shape[0]
        i = dynamics.sample_weights(frame[0], frame[1], parents, jax.random.uniform(ku, (M,), dtype=dtype), n_valid=F)
        z = dynamics.draw_normals(kz, (M, state.particles.shape[1]), dtype)
        parent_phi = state.particles[parents]
        if switching:
            # with probability ACTION_SWITCH a prediction moves to another action than its
            # parent's: to that action's best window for the parent, from the action's own mean
            # posture there (a posture of one action is outside another's band, so a
            # step from the parent could never be accepted)
            k_sw, k_act = jax.random.split(jax.random.fold_in(kz, 1))
            sw = jax.random.uniform(k_sw, (M,), dtype=dtype) < ACTION_SWITCH
            # the parent's own action (its window's), else the one just drawn
            prev = state.aux["window"][parents] if state.aux is not None and "window" in state.aux else i
            cur = frame_index.frame_action(model, jnp.where(prev >= 0, prev, i))
            new_a = (cur + 1 + jax.random.randint(k_act, (M,), 0, A - 1)) % A
            i, sw = _switch_windows(model, frame[0], parents, sw, new_a, i)
            parent_phi = jnp.where(sw[:, None], model.mean[i].astype(dtype), parent_phi)
        if plain:
            phi, nxt = dynamics.propagate(model, parent_phi, i, z, params.noise_scale)
            accept = lambda: posture_filter.accept(model, phi, nxt, params.k, b_filt)
            aux = {"window": nxt.astype(jnp.int32)}
        else:
            # r | i and the parent's own rate: a performer keeps their pace from frame to
            # frame, so the rate is sticky (RATE_SWITCH per frame)
            rate_logits = -state.cache["per_rate"][:, i].T  # (M,R)
            if state.aux is not None and "rate" in state.aux:
                rate_logits = rate_logits + log_switch[state.aux["rate"][parents]]
            ri = jax.random.categorical(kr, sg(rate_logits), axis=-1).astype(jnp.int32)
            phi, pos = dynamics.propagate_rate(model, parent_phi, i, rate_arr[ri].astype(dtype), z, params.noise_scale)
            nxt = jnp.where(pos[2] < 0.5, pos[0], pos[1])
            accept = lambda: posture_filter.accept_at(model, phi, pos, params.k, b_filt)
            aux = {"window": nxt.astype(jnp.int32), "rate": ri}
        ok = jnp.ones((M,), bool) if soft else accept()
        if gradient is None:
            return phi, ok, aux
        log_f = jnp.zeros((M,), dtype)
        if gradient.match_score:
            log_s = matching.log_similarity_split(
                model, shared_of(state.cache), state.history, parent_phi, params.alpha
            )
            logp = jnp.take_along_axis(jax.nn.log_softmax(log_s, axis=-1), i[:, None], axis=-1)[:, 0]
            if not plain:
                lr = jnp.take_along_axis(jax.nn.log_softmax(rate_logits, axis=-1), ri[:, None], axis=-1)[:, 0]
                logp = logp + lr
            log_f = log_f + (logp - sg(logp))
        if soft:
            if not plain:
                raise ValueError("gradient: filter='sigmoid' is not available with several playback rates")
            log_f = log_f + posture_filter.soft_accept_log(
                model, phi, nxt, params.k, b_filt, float(gradient.temperature)
            )
        return phi, ok, {**aux, "log_weight": log_f}

    def init_aux(state):
        aux = {"window": jnp.full(state.particles.shape[:1], -1, jnp.int32)}
        if not plain:
            aux["rate"] = jnp.full(state.particles.shape[:1], rates.index(1.0) if 1.0 in rates else 0, jnp.int32)
        return aux

    return Proposal(cache=cache, prepare=prepare, sample=sample, can_reject=b_filt > 0 and not soft, init_aux=init_aux)


def pft(model: ActionModel, params: TrackerParams, b_filt: int = 3, gradient=None, rates=(1.0,)) -> Proposal:
    """The thesis's tracker (PFT): `learnt` with the posture filter on b_filt dims."""
    return learnt(model, params, b_filt, gradient, rates)


def npft(model: ActionModel, params: TrackerParams, gradient=None, rates=(1.0,)) -> Proposal:
    """The tracker without the posture filter (NPFT, §6.3.4)."""
    return learnt(model, params, 0, gradient, rates)


def generic(model: ActionModel, params: TrackerParams) -> Proposal:
    """The generic PF of §6.3.4: φ′ = φ + (φ̂_{t−1} − φ̂_{t−2}) + noise_scale·η(Σ_generic)
    (`dynamics.propagate_generic`); no matching, nothing rejected."""
    chol = dynamics.generic_chol(model)

    def sample(key, state, parents, context, frame):
        dtype = state.particles.dtype
        velocity = state.estimate - state.history[-1]
        z = dynamics.draw_normals(key, (parents.shape[0], state.particles.shape[1]), dtype)
        phi = dynamics.propagate_generic(state.particles[parents], velocity, chol.astype(dtype), z, params.noise_scale)
        return phi, jnp.ones((parents.shape[0],), bool), {}

    return Proposal(cache=_nothing, prepare=_nothing, sample=sample, can_reject=False)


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
