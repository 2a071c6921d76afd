"""The particle filter of Algorithm 5.1: `init`, a stateless `step`, `run` (lax.scan over
frames) and `run_batch` (vmap over keys and, optionally, sequences).

One step, from the particles at t−1 to those at t (SPEC §6):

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

`TRACE_COUNTS` counts how often `run`/`run_batch`/`step` are traced (tests use it to
check that N is static: one compilation per N, never one per frame).
"""

from __future__ import annotations

import collections
import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax import aspace as aspace_mod
from aspace_jax import body
from aspace_jax import camera as camera_mod
from aspace_jax import matching
from aspace_jax.action_model import ActionModel
from aspace_jax.evaluate import RunSummary, joint_error_mm, summarise_runs
from aspace_jax.tracker import dynamics, likelihood, posture_filter, resampling
from aspace_jax.tracker.state import (
    Context,
    Observation,
    StepOutput,
    TrackerConfig,
    TrackerParams,
    TrackerState,
)

TRACE_COUNTS: collections.Counter = collections.Counter()


# ----------------------------------------------------------------------------- init


def init(key, model: ActionModel, initial_postures, config: TrackerConfig, params: TrackerParams | None = None):
    """Initial state from the first d postures (ground truth, as in the thesis).

    initial_postures: (d,b) aSpace postures φ_1..φ_d, oldest first, or a pair
    ((d−1,b) history, (b,) current).  Every particle starts at φ_d with equal weight;
    the history holds φ_1..φ_{d−1}.  params is accepted for API symmetry (unused).
    """
    del params
    if isinstance(initial_postures, (tuple, list)):
        past, current = (jnp.asarray(a) for a in initial_postures)
    else:
        x = jnp.asarray(initial_postures)
        past, current = x[:-1], x[-1]
    d = int(config.d)
    if past.ndim != 2 or past.shape[0] != d - 1:
        raise ValueError(f"initial_postures: expected {d} postures (config.d), got {past.shape[0] + 1}")
    if current.shape != (model.mean.shape[-1],):
        raise ValueError(f"initial_postures: expected postures of b={model.mean.shape[-1]}, got {current.shape}")
    N = int(config.n_particles)
    dtype = current.dtype if jnp.issubdtype(current.dtype, jnp.floating) else jnp.result_type(float)
    current = current.astype(dtype)
    return TrackerState(
        particles=jnp.broadcast_to(current, (N, current.shape[0])),
        log_weights=jnp.zeros((N,), dtype),
        history=past.astype(dtype),
        estimate=current,
        key=key,
    )


# ----------------------------------------------------------------------------- step


def weighted_mean(particles, log_weights):
    """Estimate φ̂ = Σ π_n φ_n with π from log-sum-exp (eq. 5.3).  (N,b),(N,) -> (b,).

    All weights −inf/NaN -> the plain mean; particles with zero weight (even NaN ones)
    do not contribute."""
    w = resampling.normalise(log_weights)
    return jnp.sum(jnp.where(w[:, None] > 0, w[:, None] * particles, 0.0), axis=0)


def _predict_learnt(key, state: TrackerState, model: ActionModel, cdf, parents, params: TrackerParams, b_filt: int):
    """Steps 2-4 for given parents: match, propagate, filter.  -> (φ′ (M,b), ok (M,)).

    cdf: the frame's match table, the pair (w, block cumsums) of `dynamics.match_weights`."""
    ku, kz = jax.random.split(key)
    dtype = state.particles.dtype
    M = parents.shape[0]
    F = model.mean.shape[-2]
    i = dynamics.sample_weights(*cdf, parents, jax.random.uniform(ku, (M,), dtype=dtype), n_valid=F)
    z = dynamics.draw_normals(kz, (M, state.particles.shape[1]), dtype)
    phi, nxt = dynamics.propagate(model, state.particles[parents], i, z, params.noise_scale)
    ok = posture_filter.accept(model, phi, nxt, params.k, b_filt)
    return phi, ok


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


def _redraw_stage(carry, D: int, state, model, cdf, res_cdf, params, b_filt: int, max_total: int):
    """One rejection stage with a static budget of D predictions (see `_predict`).

    carry: (φ′ (N,b), ok (N,), predictions drawn so far (), key).  The stage draws D
    i.i.d. predictions (new parent, match and noise each); the j-th accepted one goes to
    the j-th pending slot (lowest-numbered first).  It counts the predictions up to the
    one that filled the last pending slot (the rest were never needed), else all of
    them, and never draws past the frame's total of max_total."""
    phi, ok, total, key = carry
    dtype = phi.dtype
    key, k_par, k_pred = jax.random.split(key, 3)
    pend = ~ok
    pos = jnp.cumsum(pend.astype(jnp.int32)) - 1  # rank of each pending slot
    n_pend = pos[-1] + 1
    budget = jnp.minimum(D, max_total - total)
    new_parents = resampling.multinomial_from_cdf(res_cdf, jax.random.uniform(k_par, (D,), dtype=dtype))
    cand_phi, cand_ok = _predict_learnt(k_pred, state, model, cdf, new_parents, params, b_filt)
    j = jnp.arange(D, dtype=jnp.int32)
    acc = cand_ok & (j < budget)
    rank = jnp.cumsum(acc.astype(jnp.int32)) - 1  # rank of each accepted prediction
    n_acc = rank[-1] + 1
    which = jnp.zeros((D,), jnp.int32).at[jnp.where(acc, rank, D)].set(j, mode="drop")  # j-th accepted
    filled = pend & (pos < n_acc)
    phi = jnp.where(filled[:, None], cand_phi[which[jnp.clip(pos, 0, D - 1)]], phi)
    used = jnp.where(n_acc >= n_pend, which[jnp.clip(n_pend - 1, 0, D - 1)] + 1, budget)
    return phi, ok | filled, total + used, key


def _predict(key, state: TrackerState, model: ActionModel, config: TrackerConfig, params: TrackerParams,
             shared=None):
    """Steps 1-4 for all N slots.  shared: the frame's `matching.window_terms` (F,) or
    None.  -> (φ′ (N,b), predictions (), hit_bound ())."""
    N = int(config.n_particles)
    b = state.particles.shape[1]
    dtype = state.particles.dtype
    k_res, k_first, k_loop = jax.random.split(key, 3)
    parents = resampling.resample(k_res, state.log_weights, N, config.resampling)

    if config.variant == "generic":
        velocity = state.estimate - state.history[-1]
        z = dynamics.draw_normals(k_first, (N, b), dtype)
        phi = dynamics.propagate_generic(state.particles[parents], velocity, dynamics.generic_chol(model).astype(dtype), z, params.noise_scale)
        return phi, jnp.asarray(1.0, dtype), jnp.asarray(0.0, dtype)

    b_filt = min(int(config.b_filt), b)
    # once per frame: every current particle's match distribution (see dynamics)
    cdf = dynamics.match_weights(model, state.history, state.particles, params.alpha, shared)
    phi, ok = _predict_learnt(k_first, state, model, cdf, parents, params, b_filt)
    total = jnp.asarray(N, jnp.int32)

    if b_filt > 0 and config.max_rounds > 1:
        max_total = min(int(config.max_rounds) * N, 2**31 - 1)  # an int32 count
        res_cdf = resampling.cumulative(state.log_weights)  # once per frame, reused by every stage
        budgets = redraw_budgets(config)

        def pending_any(c):
            _, ok_, total_, _ = c
            return jnp.any(~ok_) & (total_ < max_total)

        def stage(D):
            return lambda c: _redraw_stage(c, D, state, model, cdf, res_cdf, params, b_filt, max_total)

        carry = (phi, ok, total, k_loop)
        for D in budgets:
            # run the stage only if some slot is pending: a while_loop of at most one
            # iteration, which (unlike lax.cond) is also skipped inside vmap when no run
            # needs it
            carry = jax.lax.while_loop(lambda c: c[0] & pending_any(c[1]),
                                       lambda c, D=D: (jnp.asarray(False), stage(D)(c[1])),
                                       (jnp.asarray(True), carry))[1]
        carry = jax.lax.while_loop(pending_any, stage(budgets[-1]), carry)
        phi, ok, total, _ = carry

    n_ok = jnp.sum(ok)
    predictions = total.astype(dtype) / jnp.maximum(n_ok, 1).astype(dtype)
    hit_bound = jnp.mean((~ok).astype(dtype))
    return phi, predictions, hit_bound


def _step(state: TrackerState, obs: Observation, ctx: Context, model: ActionModel, config: TrackerConfig,
          params: TrackerParams, shared=None):
    key, k_pred = jax.random.split(state.key)
    phi, predictions, hit_bound = _predict(k_pred, state, model, config, params, shared)
    logw = likelihood.log_likelihood(model.space, phi, obs, ctx, params.gamma, bool(config.unlabeled))
    logw = jnp.where(jnp.isnan(logw), -jnp.inf, logw).astype(phi.dtype)
    estimate = weighted_mean(phi, logw)
    joints = body.forward(aspace_mod.reconstruct(model.space, estimate), ctx.lengths, ctx.root)
    new_state = TrackerState(
        particles=phi,
        log_weights=logw,
        history=jnp.concatenate([state.history[1:], state.estimate[None]], axis=0),
        estimate=estimate,
        key=key,
    )
    out = StepOutput(
        estimate=estimate,
        joints=joints,
        predictions=predictions,
        hit_bound=hit_bound,
        ess=resampling.ess(logw),
        log_lik=resampling.log_mean_weight(logw),
    )
    return new_state, out


def _window_terms(state: TrackerState, model: ActionModel, config: TrackerConfig):
    """The shared part of eq. 5.4 for the state's history ((F,); zeros for the generic PF,
    which does not match)."""
    if config.variant == "generic":
        return jnp.zeros(model.mean.shape[-2], state.particles.dtype)
    return matching.window_terms(model, state.history).astype(state.particles.dtype)


@partial(jax.jit, static_argnames=("config",))
def step(state: TrackerState, obs: Observation, ctx: Context, model: ActionModel, config: TrackerConfig, params: TrackerParams):
    """One frame of Algorithm 5.1 (pure).  -> (TrackerState, StepOutput).

    state: particles (N,b) at t−1; obs: Observation of frame t; ctx: Context of frame t.
    """
    TRACE_COUNTS["step"] += 1
    return _step(state, obs, ctx, model, config, params)


# ----------------------------------------------------------------------------- run


def _run(key, model, initial_postures, observations, contexts, config, params):
    state = init(key, model, initial_postures, config, params)

    # the window sums of the next frame travel in the scan carry: a carry is a
    # materialised buffer, so XLA cannot fuse (and repeat) them into the N×F match kernel
    def body_fn(carry, xs):
        s, shared = carry
        obs, ctx = xs
        s, out = _step(s, obs, ctx, model, config, params, shared)
        return (s, _window_terms(s, model, config)), out

    _, outs = jax.lax.scan(body_fn, (state, _window_terms(state, model, config)), (observations, contexts))
    return outs


@partial(jax.jit, static_argnames=("config",))
def run(key, model: ActionModel, initial_postures, observations: Observation, contexts: Context, config: TrackerConfig, params: TrackerParams):
    """Track a sequence: `init` then `lax.scan` of `step` over T frames.

    initial_postures: (d,b) (see `init`); observations: Observation with (T,J,2),(T,J)
    leaves; contexts: Context with a leading T axis on every leaf (`make_contexts`).
    -> StepOutput with a leading T axis.
    """
    TRACE_COUNTS["run"] += 1
    return _run(key, model, initial_postures, observations, contexts, config, params)


@partial(jax.jit, static_argnames=("config", "batch_sequences"))
def run_batch(keys, model: ActionModel, initial_postures, observations: Observation, contexts: Context,
              config: TrackerConfig, params: TrackerParams, batch_sequences: bool = False):
    """R runs in one vmapped call.  keys: (R,) keys.  With batch_sequences, the initial
    postures, observations and contexts carry a leading R axis too (one sequence per
    key); otherwise every run tracks the same sequence.  -> StepOutput (R,T,…)."""
    TRACE_COUNTS["run_batch"] += 1
    seq_axis = 0 if batch_sequences else None
    fn = jax.vmap(lambda k, ip, ob, cx: _run(k, model, ip, ob, cx, config, params),
                  in_axes=(0, seq_axis, seq_axis, seq_axis))
    return fn(keys, initial_postures, observations, contexts)


# ----------------------------------------------------------------------------- helpers


def make_contexts(camera: camera_mod.Camera, roots, lengths):
    """Contexts for T frames: a fixed camera and limb lengths, per-frame roots (T,3)."""
    roots = jnp.asarray(roots)
    T = roots.shape[0]
    cam = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(jnp.asarray(a), (T,) + jnp.shape(a)), camera)
    lengths = jnp.asarray(lengths)
    return Context(camera=cam, root=roots, lengths=jnp.broadcast_to(lengths, (T,) + lengths.shape[-1:]))


def observe(camera: camera_mod.Camera, joints, joint_ids=None, unlabeled: bool = False, noise_px: float = 0.0, key=None):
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


def track_sequence(key, model: ActionModel, joints_gt, camera="lateral", joint_ids=None,
                   config: TrackerConfig | None = None, params: TrackerParams | None = None,
                   runs: int = 30, noise_px: float = 0.0) -> TrackResult:
    """The thesis's tracking experiment on one ground-truth sequence (§6.3.4).

    joints_gt: (T,15,3) in the performance frame; camera: a Camera or 'lateral' /
    'frontal' (centred on the sequence's pelvis trajectory); joint_ids: the observed
    joints (default all; `body.JOINT_SETS['3']` for head, L wrist, L heel).
    2D observations are the projected ground truth (+ optional pixel noise); root and
    limb lengths come from the ground truth; the first d postures (projected into the
    aSpace) initialise the tracker, frames d..T−1 are tracked.  All `runs` runs go
    through one vmapped `run_batch` call.
    """
    config = (config or TrackerConfig.defaults()).validate()
    params = params or TrackerParams.defaults()
    gt = jnp.asarray(joints_gt)
    d = int(config.d)
    if gt.ndim != 3 or gt.shape[1:] != (body.N_JOINTS, 3):
        raise ValueError(f"joints_gt: expected shape (T, {body.N_JOINTS}, 3), got {tuple(gt.shape)}")
    if gt.shape[0] <= d:
        raise ValueError(f"joints_gt: need more than d={d} frames to track, got {gt.shape[0]}")
    if not bool(jnp.all(jnp.isfinite(gt))):
        raise ValueError("joints_gt: contains NaN or inf (the ground truth gives root, limb lengths and the error)")
    if d != int(model.d):
        raise ValueError(f"config.d: the model's directions were learnt with d={int(model.d)}, got d={d}")
    if int(config.b_filt) > int(model.mean.shape[-1]):
        raise ValueError(f"config.b_filt: {config.b_filt} exceeds the model's b={int(model.mean.shape[-1])}")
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
    lengths = body.limb_lengths(gt)
    init_post = aspace_mod.project(model.space, body.directions(gt[:d]))
    k_obs, k_runs = jax.random.split(key)
    obs = observe(camera, gt[d:], joint_ids, bool(config.unlabeled), noise_px, k_obs)
    ctxs = make_contexts(camera, roots[d:], lengths)
    keys = jax.random.split(k_runs, int(runs))
    outs = run_batch(keys, model, init_post, obs, ctxs, config, params)
    errors = joint_error_mm(outs.joints, gt[d:][None])
    outs = jax.tree_util.tree_map(np.asarray, outs)
    errors = np.asarray(errors)
    return TrackResult(
        frames=np.arange(d, gt.shape[0]),
        estimates=outs.estimate,
        joints=outs.joints,
        errors=errors,
        outputs=outs,
        summary=summarise_runs(errors, outs.joints),
        camera=camera,
    )
