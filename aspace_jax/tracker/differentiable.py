"""A differentiable particle filter (Algorithm 5.1) for learning the tracker's
parameters, and a gradient refinement of the main tracker's estimates.

`run` is `lax.scan` of one step that mirrors `filter._step` draw for draw, but keeps
the discrete choices (resampled parents, matched windows, accepted predictions) out
of the gradient and corrects for them with weight factors whose *value* is 1 and whose
*gradient* is the score of the discrete choice:

- resampling, 'stop_gradient' (Scibior & Wood 2021, "Differentiable particle
  filtering without modifying the forward pass"): parents a ~ π without gradient; the
  resampled particle carries log π_a − sg(log π_a) (value 0).  The forward pass is the
  ordinary filter, and the gradient of the marginal-likelihood estimate is unbiased.
- resampling, 'soft' (Karkus et al. 2018): parents from q = λ·π + (1−λ)/N and weight
  π_a / q_a (value ≠ 1 unless λ = 1); gradients flow through that ratio.  λ = 1 is the
  ordinary filter in value.
- match (eq. 5.5): i ~ p(i | Φ; α) is discrete; the matched window's log-probability
  enters as log p(i) − sg(log p(i)) (score function, same trick), so α gets a gradient
  through the match choice and the particle's own value through the reparameterised
  propagation φ′ = φ + Δψ̄_i + s·L_{i+1} z (eq. 5.6, differentiable in s and φ).
- posture filter (eq. 5.7), 'hard': the main tracker's rejection rounds (a fixed
  number, `config.max_rounds`, of full vectorised rounds; a scan rather than a
  while-loop so reverse mode works).  Acceptance is a step function of k, so **k gets
  no gradient under 'hard'**; it learns only under 'sigmoid'.
- posture filter, 'sigmoid' (training only): no rejection; each prediction is weighted
  by Π_{j<b_filt} sigmoid((k − |φ′_j − ψ̄_{i+1,j}| / σ_{i+1,j}) / τ), a smooth stand-in
  for the indicator of eq. 5.7 (τ in units of σ; τ → 0 recovers the indicator as an
  importance weight instead of a redraw).

`log_marginal` sums log (1/N) Σ_n ŵ_n p(I_t | φ_n) over frames (the particles' ŵ
carry the factors above).  `log_norm` is the per-frame log normaliser of the implied
observation density (see `log_normaliser`): the thesis's p(I|φ) ∝ exp(−γ·mean dist)
is not normalised in γ, so the marginal likelihood is only a valid objective for γ
with it added.
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from aspace_jax import aspace as aspace_mod
from aspace_jax import body
from aspace_jax import camera as camera_mod
from aspace_jax import matching
from aspace_jax.action_model import ActionModel, successor
from aspace_jax.tracker import dynamics, likelihood, posture_filter, resampling
from aspace_jax.tracker.filter import init as _init
from aspace_jax.tracker.state import Context, Observation, TrackerConfig, TrackerParams

RESAMPLING_GRADS = ("stop_gradient", "soft")
FILTERS = ("hard", "sigmoid")


class GradConfig(NamedTuple):
    """Static settings of the differentiable filter (hashable).

    resampling_grad: 'stop_gradient' (DiffPF, unbiased marginal-likelihood gradient,
    forward pass unchanged) | 'soft' (soft resampling with mixing weight soft_mix = λ);
    filter: 'hard' (rejection rounds, k gets no gradient) | 'sigmoid' (smooth posture
    filter with temperature τ = `temperature`, in standard deviations);
    match_score: keep the score-function factor of the match choice (α's gradient
    through eq. 5.5); False drops it (α then learns only through nothing — use it to
    measure that factor's variance).
    """

    resampling_grad: str = "stop_gradient"
    soft_mix: float = 0.5
    filter: str = "sigmoid"
    temperature: float = 0.25
    match_score: bool = True

    def validate(self) -> "GradConfig":
        """Return self, or raise ValueError naming the offending field."""
        if self.resampling_grad not in RESAMPLING_GRADS:
            raise ValueError(f"resampling_grad: expected one of {RESAMPLING_GRADS}, got {self.resampling_grad!r}")
        if self.filter not in FILTERS:
            raise ValueError(f"filter: expected one of {FILTERS}, got {self.filter!r}")
        if not 0.0 < float(self.soft_mix) <= 1.0:
            raise ValueError(f"soft_mix: expected λ in (0, 1], got {self.soft_mix}")
        if not float(self.temperature) > 0.0:
            raise ValueError(f"temperature: expected > 0, got {self.temperature}")
        return self


class DiffOutput(NamedTuple):
    """Per-frame outputs of the differentiable filter (stacked over T by `run`).

    estimate: (b,) weighted mean φ̂_t (eq. 5.3); joints: (15,3) its 3D joints (m);
    points2d: (15,2) its reprojection (pixels, eq. 5.8); log_lik: () log (1/N) Σ ŵ_n
    p(I_t|φ_n) with the unnormalised likelihood (eq. 5.10; the main tracker's
    `StepOutput.log_lik` when the ŵ are 1); log_norm: () log normaliser of the implied
    observation density (`log_normaliser`); reproj: () mean distance (m, at the
    subject's depth) between the reprojected estimate and the observed points (0 when
    nothing is observed); ess: () 1/Σπ².
    """

    estimate: jnp.ndarray
    joints: jnp.ndarray
    points2d: jnp.ndarray
    log_lik: jnp.ndarray
    log_norm: jnp.ndarray
    reproj: jnp.ndarray
    ess: jnp.ndarray


class DiffState(NamedTuple):
    """Carry of the scan: particles (N,b), log weights (N,) (with gradient factors),
    history (d−1,b), estimate (b,), key."""

    particles: jnp.ndarray
    log_weights: jnp.ndarray
    history: jnp.ndarray
    estimate: jnp.ndarray
    key: jnp.ndarray


def _sg(x):
    return jax.lax.stop_gradient(x)


def log_normaliser(obs: Observation, ctx: Context, gamma):
    """Log normaliser of the observation density implied by eq. 5.10.  -> ().

    p(I|φ) ∝ exp(−γ·s·(1/J) Σ_j ‖x_j − y_j‖) (s metres per pixel, J observed points) is
    a product over points of 2D densities ∝ exp(−β‖r‖) with β = γ·s/J per pixel, whose
    normaliser is ∫ exp(−β r) 2πr dr = 2π/β².  So log p = unnormalised + J·log(β²/2π).
    It is the same for every particle (weights and estimates do not see it) but makes
    the marginal likelihood a proper density in γ.  Unlabeled mode (eq. 5.9) is not
    exactly normalised by it (the nearest-joint map is not a bijection).
    """
    valid = likelihood.valid_mask(obs)
    J = jnp.sum(valid).astype(jnp.result_type(gamma, float))
    s = camera_mod.metres_per_pixel(ctx.camera, ctx.root)
    beta = gamma * s / jnp.maximum(J, 1.0)
    return jnp.where(J > 0, J * (2.0 * jnp.log(beta) - jnp.log(2.0 * jnp.pi)), 0.0)


def soft_accept_log(model: ActionModel, phi, nxt, k, b_filt: int, temperature: float):
    """Smooth posture filter (relaxation of eq. 5.7): Σ_{j<b_filt} log sigmoid((k −
    |φ′_j − ψ̄_{i+1,j}|/σ_{i+1,j}) / τ).  phi (M,b), nxt (M,) -> (M,) log factor."""
    if b_filt == 0:
        return jnp.zeros(phi.shape[:-1], phi.dtype)
    sigma = jnp.maximum(model.sigma[nxt, :b_filt], jnp.finfo(phi.dtype).tiny)
    # a smooth |x| keeps the gradient finite where a prediction sits on the mean
    dev = jnp.sqrt((phi[..., :b_filt] - model.mean[nxt, :b_filt]) ** 2 + 1e-12) / sigma
    return jnp.sum(jax.nn.log_sigmoid((k - dev) / temperature), axis=-1)


class Draws(NamedTuple):
    """The discrete and random choices of one frame, made on a reference state.

    parents: (N,) resampled (or redrawn) parent of each slot; log_pi: (N,) the
    reference log π of that parent; log_q: (N,) the reference log q of it (soft
    resampling; = log_pi otherwise); redrawn: (N,) bool, the slot's kept prediction
    came from a rejection round (parent drawn from π, not q); i: (N,) matched window;
    logp_i: (N,) reference log p(i | Φ); z: (N,b) standard normals.
    """

    parents: jnp.ndarray
    log_pi: jnp.ndarray
    log_q: jnp.ndarray
    redrawn: jnp.ndarray
    i: jnp.ndarray
    logp_i: jnp.ndarray
    z: jnp.ndarray


def _log_q(log_pi, N, grad):
    """Soft-resampling proposal log q = log(λ·π + (1−λ)/N); log π when not soft."""
    if grad.resampling_grad == "soft" and float(grad.soft_mix) < 1.0:
        lam = float(grad.soft_mix)
        return jnp.logaddexp(math.log(lam) + log_pi, math.log(1.0 - lam) - math.log(N))
    return log_pi


def _draws(key, ref: DiffState, model, config, params, grad) -> Draws:
    """Steps 1-4's random choices on the reference state `ref` (no gradient), drawn
    as `filter._predict` draws them, so the forward pass equals the main tracker's for
    the same key when there are no rejection rounds (here every round redraws all
    pending slots, the main tracker a bounded subset).  The rejection loop is a
    while-loop: nothing in it is differentiated."""
    ref, params = _sg(ref), _sg(params)
    N = int(config.n_particles)
    b = ref.particles.shape[1]
    dtype = ref.particles.dtype
    k_res, k_first, k_loop = jax.random.split(key, 3)
    log_pi = resampling.log_normalise(ref.log_weights)
    log_q = _log_q(log_pi, N, grad)
    parents = resampling.resample(k_res, log_q, N, config.resampling)
    no = jnp.zeros((N,), bool)
    if config.variant == "generic":
        z = dynamics.draw_normals(k_first, (N, b), dtype)
        zi = jnp.zeros((N,), jnp.int32)
        return Draws(parents, log_pi[parents], log_q[parents], no, zi, jnp.zeros((N,), dtype), z)
    b_filt = min(int(config.b_filt), b)
    log_s = dynamics.match_log_s(model, ref.history, ref.particles, params.alpha)
    cdf = dynamics.match_cdf(model, ref.history, ref.particles, params.alpha)

    def predict(k, par):
        ku, kz = jax.random.split(k)
        i = dynamics.sample_rows(cdf, par, jax.random.uniform(ku, (par.shape[0],), dtype=dtype))
        z = dynamics.draw_normals(kz, (par.shape[0], b), dtype)
        return i, z

    i, z = predict(k_first, parents)
    redrawn = no
    if grad.filter == "hard" and b_filt > 0 and int(config.max_rounds) > 1:
        def ok_of(par, i_, z_):
            phi, nxt = dynamics.propagate(model, ref.particles[par], i_, z_, params.noise_scale)
            return posture_filter.accept(model, phi, nxt, params.k, b_filt)

        def cond(c):
            return jnp.any(~c[4]) & (c[5] < int(config.max_rounds))

        def body_fn(c):
            par, i_, z_, red, ok, r, k = c
            k, k_par, k_new = jax.random.split(k, 3)
            p2 = resampling.multinomial(k_par, log_pi, N)
            i2, z2 = predict(k_new, p2)
            ok2 = ok_of(p2, i2, z2)
            take = ~ok
            return (jnp.where(take, p2, par), jnp.where(take, i2, i_), jnp.where(take[:, None], z2, z_),
                    red | take, ok | (take & ok2), r + 1, k)

        c0 = (parents, i, z, redrawn, ok_of(parents, i, z), jnp.asarray(1), k_loop)
        parents, i, z, redrawn, _, _, _ = jax.lax.while_loop(cond, body_fn, c0)
    logp = jnp.take_along_axis(jax.nn.log_softmax(log_s[parents], axis=-1), i[:, None], axis=-1)[:, 0]
    return Draws(parents, log_pi[parents], log_q[parents], redrawn, i, logp, z)


def _apply(state: DiffState, draws: Draws, obs: Observation, ctx: Context, model: ActionModel,
           config: TrackerConfig, params: TrackerParams, grad: GradConfig):
    """Steps 1-6 for given draws, differentiably (the weight factors of the module
    docstring).  -> (DiffState, DiffOutput)."""
    N = int(config.n_particles)
    b = state.particles.shape[1]
    dtype = state.particles.dtype
    log_pi = resampling.log_normalise(state.log_weights)
    a = draws.parents
    # resampling factor: π_a / π_a^ref (DiffPF) or π_a / q_a (soft); redrawn slots drew from π
    if grad.resampling_grad == "soft":
        log_den = jnp.where(draws.redrawn, draws.log_pi, _log_q(log_pi, N, grad)[a])
    else:
        log_den = draws.log_pi
    log_f = log_pi[a] - log_den
    parents_phi = state.particles[a]
    if config.variant == "generic":
        velocity = state.estimate - state.history[-1]
        phi = dynamics.propagate_generic(parents_phi, velocity, dynamics.generic_chol(model).astype(dtype),
                                         draws.z, params.noise_scale)
    else:
        b_filt = min(int(config.b_filt), b)
        phi, nxt = dynamics.propagate(model, parents_phi, draws.i, draws.z, params.noise_scale)
        if grad.match_score:
            # score of the match choice (eq. 5.5): only the parents' rows are needed
            log_s = dynamics.match_log_s(model, state.history, parents_phi, params.alpha)
            logp = jnp.take_along_axis(jax.nn.log_softmax(log_s, axis=-1), draws.i[:, None], axis=-1)[:, 0]
            log_f = log_f + (logp - draws.logp_i)
        if grad.filter == "sigmoid":
            log_f = log_f + soft_accept_log(model, phi, nxt, params.k, b_filt, float(grad.temperature))

    ll = likelihood.log_likelihood(model.space, phi, obs, ctx, params.gamma, bool(config.unlabeled))
    ll = jnp.where(jnp.isnan(ll), -jnp.inf, ll).astype(dtype)
    logw = log_f + ll
    # log (1/N) Σ ŵ p: the DiffPF marginal-likelihood increment (ŵ = exp(log_f))
    log_lik = resampling.log_mean_weight(logw)
    w = jnp.exp(resampling.log_normalise(logw))
    estimate = jnp.sum(jnp.where(w[:, None] > 0, w[:, None] * phi, 0.0), axis=0)
    joints = body.forward(aspace_mod.reconstruct(model.space, estimate), ctx.lengths, ctx.root)
    pts = camera_mod.project(ctx.camera, joints)
    out = DiffOutput(
        estimate=estimate,
        joints=joints,
        points2d=pts,
        log_lik=log_lik,
        log_norm=log_normaliser(obs, ctx, params.gamma),
        reproj=reprojection_error(pts, obs, ctx, bool(config.unlabeled)),
        ess=1.0 / jnp.sum(w * w),
    )
    new = DiffState(
        particles=phi,
        log_weights=logw,
        history=jnp.concatenate([state.history[1:], state.estimate[None]], axis=0),
        estimate=estimate,
        key=state.key,
    )
    return new, out


def _step(state: DiffState, obs, ctx, model, config, params, grad, ref=None, ref_params=None):
    """One frame.  Draws are made on `ref` at `ref_params` (default: this state and
    params without gradient — the estimator); an explicit reference makes the output a
    smooth function of params for fixed draws (finite-difference tests)."""
    key, k_pred = jax.random.split(state.key)
    if ref is None:
        draws = _draws(k_pred, state, model, config, params, grad)
        new, out = _apply(state, draws, obs, ctx, model, config, params, grad)
        return new._replace(key=key), out, None
    draws = _draws(k_pred, ref, model, config, ref_params, grad)
    new, out = _apply(state, draws, obs, ctx, model, config, params, grad)
    new_ref, _ = _apply(_sg(ref), draws, obs, ctx, model, config, _sg(ref_params), grad)
    return new._replace(key=key), out, _sg(new_ref)


def reprojection_error(points2d, obs: Observation, ctx: Context, unlabeled: bool = False):
    """Mean distance (m at the subject's depth) of observed points to the projected
    estimate's joints (eq. 5.9-5.10 without γ).  points2d (15,2) -> ()."""
    dist = likelihood.point_distances(points2d[None], obs, unlabeled)[0]
    valid = likelihood.valid_mask(obs).astype(dist.dtype)
    n = jnp.sum(valid)
    return jnp.where(n > 0, jnp.sum(dist * valid) / jnp.maximum(n, 1.0), 0.0) * camera_mod.metres_per_pixel(ctx.camera, ctx.root)


def _run(key, model, initial_postures, observations, contexts, config, params, grad, ref_params=None):
    s0 = _init(key, model, initial_postures, config, params)
    state = DiffState(s0.particles, s0.log_weights, s0.history, s0.estimate, s0.key)
    ref = None if ref_params is None else state

    def body_fn(carry, xs):
        s, r = carry
        obs, ctx = xs
        s, out, r = _step(s, obs, ctx, model, config, params, grad, r, ref_params)
        return (s, r), out

    _, outs = jax.lax.scan(body_fn, (state, ref), (observations, contexts))
    return outs


@partial(jax.jit, static_argnames=("config", "grad"))
def run(key, model: ActionModel, initial_postures, observations: Observation, contexts: Context,
        config: TrackerConfig, params: TrackerParams, grad: GradConfig = GradConfig(), ref_params=None):
    """Track a sequence with the differentiable filter (lax.scan over T frames).

    initial_postures: (d,b) (as `tracker.init`); observations: (T,J,2),(T,J) leaves;
    contexts: leading T axis (`tracker.make_contexts`).  -> DiffOutput with a leading T
    axis, differentiable w.r.t. params (and initial postures, model arrays).  With
    resampling_grad='stop_gradient', filter='hard' and no rejection rounds
    (b_filt=0 or max_rounds=1) the forward pass equals `tracker.run` for the same key.

    ref_params: optional TrackerParams at which every discrete choice is made (a
    reference filter runs alongside, at twice the cost).  Then the outputs are a smooth
    function of params for fixed draws, whose gradient at params = ref_params is the
    estimator's — what the finite-difference tests use.  Default: params themselves.
    """
    grad.validate()
    return _run(key, model, initial_postures, observations, contexts, config, params, grad, ref_params)


def log_marginal(outs: DiffOutput, normalised: bool = True):
    """Σ_t log p̂(I_t | I_{1:t−1}) from `run`'s outputs; with the γ normaliser by
    default (`log_normaliser`).  -> ()."""
    ll = jnp.sum(outs.log_lik, axis=-1)
    return ll + jnp.sum(outs.log_norm, axis=-1) if normalised else ll


# ----------------------------------------------------------------------------- refinement


class RefineConfig(NamedTuple):
    """Static settings of the post-hoc estimate refinement.

    steps: gradient steps per frame (0 = off); lr: Adam step size in aSpace units;
    prior_scale: factor on the prior covariance Σ_{i+1} (eq. 5.6's η, times
    noise_scale²); larger trusts the 2D evidence more.
    """

    steps: int = 0
    lr: float = 0.02
    prior_scale: float = 1.0


def log_posterior(phi, obs: Observation, ctx: Context, model: ActionModel, prior_mean, prior_prec, gamma,
                  unlabeled: bool = False):
    """log p(I|φ) + log N(φ; μ, Σ) up to constants (eq. 5.10 + eq. 5.6's Gaussian).
    phi (b,), prior_mean (b,), prior_prec (b,b) = Σ⁻¹ -> ()."""
    ll = likelihood.log_likelihood(model.space, phi[None], obs, ctx, gamma, unlabeled)[0]
    r = phi - prior_mean
    return ll - 0.5 * r @ prior_prec @ r


def refine_estimate(estimate, obs: Observation, ctx: Context, model: ActionModel, prior_mean, prior_cov,
                    params: TrackerParams, steps: int, lr: float, unlabeled: bool = False):
    """A few Adam steps up the log-posterior from the filter's estimate.

    estimate, prior_mean: (b,); prior_cov: (b,b).  -> (b,) refined estimate.  Pure;
    `steps` is static.  A step that would make the objective non-finite is skipped.
    """
    import optax

    prec = jnp.linalg.inv(prior_cov)
    prec = 0.5 * (prec + prec.T)
    f = lambda p: -log_posterior(p, obs, ctx, model, prior_mean, prec, params.gamma, unlabeled)
    opt = optax.adam(lr)

    def body_fn(carry, _):
        p, st = carry
        val, g = jax.value_and_grad(f)(p)
        g = jnp.where(jnp.isfinite(g), g, 0.0)
        upd, st = opt.update(g, st, p)
        return (optax.apply_updates(p, upd), st), val

    (p, _), _ = jax.lax.scan(body_fn, (estimate, opt.init(estimate)), None, length=int(steps))
    ok = jnp.isfinite(f(p))
    return jnp.where(ok, p, estimate)


def prior_from_history(model: ActionModel, window, params: TrackerParams, prior_scale: float = 1.0):
    """Gaussian prior of the next posture from the d previous estimates (eq. 5.4-5.6
    with the most similar window instead of a draw).  window: (d,b) oldest first ->
    (mean (b,), cov (b,b))."""
    log_s = matching.log_similarity(model, window, params.alpha)
    i = jnp.argmax(log_s)
    nxt = successor(model, i)
    mean = window[-1] + model.mean[nxt] - model.mean[i]
    cov = (prior_scale * params.noise_scale ** 2) * model.noise_cov[nxt]
    return mean, cov


@partial(jax.jit, static_argnames=("refine", "unlabeled"))
def refine_sequence(model: ActionModel, initial_postures, estimates, observations: Observation, contexts: Context,
                    params: TrackerParams, refine: RefineConfig, unlabeled: bool = False):
    """Refine every frame's estimate post hoc (vmapped over frames).

    initial_postures: (d,b); estimates: (T,b) the tracker's φ̂; observations /
    contexts with a leading T axis.  Frame t's prior comes from the unrefined
    estimates φ̂_{t−d..t−1} (so this is a smoothing of the output: the filter itself
    is untouched, and frames are refined independently).  -> (T,b).
    """
    d = initial_postures.shape[0]
    allp = jnp.concatenate([initial_postures.astype(estimates.dtype), estimates], axis=0)  # (d+T,b)
    T = estimates.shape[0]
    idx = jnp.arange(T)[:, None] + jnp.arange(d)[None, :]  # window ending at t−1
    windows = allp[idx]

    def one(window, est, obs, ctx):
        mean, cov = prior_from_history(model, window, params, float(refine.prior_scale))
        return refine_estimate(est, obs, ctx, model, mean, cov, params, int(refine.steps), float(refine.lr), unlabeled)

    return jax.vmap(one)(windows, estimates, observations, contexts)


def run_refined(key, model: ActionModel, joints_gt, camera="lateral", joint_ids=None,
                config: TrackerConfig | None = None, params: TrackerParams | None = None,
                runs: int = 30, noise_px: float = 0.0, refine: RefineConfig = RefineConfig(steps=10)):
    """`tracker.track_sequence`, then `refine_sequence` on every run's estimates.

    Same arguments as `track_sequence` plus refine.  -> (unrefined TrackResult,
    refined TrackResult) — the refined one has estimates/joints/errors/summary replaced;
    the filter's diagnostics are the unrefined run's.
    """
    import numpy as np

    from aspace_jax.evaluate import joint_error_mm, summarise_runs
    from aspace_jax.tracker.filter import make_contexts, observe, track_sequence

    config = (config or TrackerConfig.defaults()).validate()
    params = params or TrackerParams.defaults()
    res = track_sequence(key, model, joints_gt, camera, joint_ids, config, params, runs=runs, noise_px=noise_px)
    if int(refine.steps) <= 0:
        return res, res
    dtype = model.mean.dtype
    gt = jnp.asarray(joints_gt).astype(dtype)
    d = int(config.d)
    roots = gt[:, body.PELVIS]
    cam = res.camera
    k_obs, _ = jax.random.split(key)  # the same split as track_sequence, so the same observations
    obs = observe(cam, gt[d:], joint_ids, bool(config.unlabeled), noise_px, k_obs)
    ctxs = make_contexts(cam, roots[d:], body.limb_lengths(gt))
    init_post = aspace_mod.project(model.space, body.directions(gt[:d]))
    est = jnp.asarray(res.estimates, dtype)
    refined = jax.vmap(lambda e: refine_sequence(model, init_post, e, obs, ctxs, params, refine,
                                                 bool(config.unlabeled)))(est)
    joints = jax.vmap(jax.vmap(lambda p, c: body.forward(aspace_mod.reconstruct(model.space, p), c.lengths, c.root),
                               in_axes=(0, 0)), in_axes=(0, None))(refined, ctxs)
    errors = np.asarray(joint_error_mm(joints, gt[d:][None]))
    joints = np.asarray(joints)
    return res, res._replace(estimates=np.asarray(refined), joints=joints, errors=errors,
                             summary=summarise_runs(errors, joints))
