"""The tracker's differentiable mode: gradient estimators of the one filter
(`filter.build(..., gradient=GradConfig(...))`, whose steps 1-4 are `predict` here) and
the objectives learning uses.

The step is the ordinary one; the discrete choices (resampled parents, matched windows,
accepted predictions) are kept out of the gradient and corrected by weight factors
whose *value* is 1 and whose *gradient* is the score of the discrete choice:

- resampling, 'stop_gradient' (Scibior & Wood 2021, "Differentiable particle
  filtering without modifying the forward pass"): parents a ~ π without gradient; the
  resampled particle carries log π_a − sg(log π_a) (value 0).  The forward pass is the
  ordinary filter, and the gradient of the marginal-likelihood estimate is unbiased.
- resampling, 'soft' (Karkus et al. 2018): parents from q = λ·π + (1−λ)/N and weight
  π_a / q_a (value ≠ 1 unless λ = 1); gradients flow through that ratio.  λ = 1 is the
  ordinary filter in value.
- match (eq. 5.5): i ~ p(i | Φ; α) is discrete; the matched window's log-probability
  enters as log p(i) − sg(log p(i)) (the same trick), so α gets a gradient through the
  match choice and the particle's own value through the reparameterised propagation
  φ′ = φ + Δψ̄_i + s·L_{i+1} z (eq. 5.6, differentiable in s and φ).
- posture filter (eq. 5.7), 'hard': the rejection redraws, in a static number of stages
  (`rejection.redraw_budgets`; no fallback loop, so reverse mode works).  Acceptance is a
  step function of k, so **k gets no gradient under 'hard'**; it learns only under
  'sigmoid'.
- posture filter, 'sigmoid' (training only): no rejection; each prediction is weighted
  by Π_{j<b_filt} sigmoid((k − |φ′_j − ψ̄_{i+1,j}| / σ_{i+1,j}) / τ)
  (`posture_filter.soft_accept_log`).

`log_marginal` sums log (1/N) Σ_n ŵ_n p(I_t | φ_n) over frames (the particles' ŵ
carry the factors above) plus `log_normaliser`: the thesis's p(I|φ) ∝ exp(−γ·mean
dist) is not normalised in γ, so the marginal likelihood is only a valid objective for
γ with it added.
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from aspace_jax.core import camera as camera_mod
from aspace_jax.prior.action_model import ActionModel
from aspace_jax.tracker import likelihood, rejection, resampling
from aspace_jax.tracker.filter import Prediction, build, fall_back, first_round
from aspace_jax.tracker.proposals import Proposal
from aspace_jax.tracker.state import Context, Observation, TrackerConfig, TrackerParams, TrackerState

RESAMPLING_GRADS = ("stop_gradient", "soft")
FILTERS = ("hard", "sigmoid")


class GradConfig(NamedTuple):
    """Static settings of the differentiable mode (hashable).

    resampling_grad: 'stop_gradient' (DiffPF, unbiased marginal-likelihood gradient,
    forward pass unchanged) | 'soft' (soft resampling with mixing weight soft_mix = λ);
    filter: 'hard' (rejection redraws, k gets no gradient) | 'sigmoid' (smooth posture
    filter with temperature τ = `temperature`, in standard deviations);
    match_score: keep the score-function factor of the match choice (α's gradient
    through eq. 5.5); False drops it (to measure that factor's variance).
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

    def predict(self, key, state: TrackerState, context, *, proposal: Proposal, resample, config, b: int):
        """Steps 1-4 in this mode (`predict` with these settings): what `filter.build`
        binds in place of `filter.predict`.  -> filter.Prediction."""
        return predict(key, state, context, gradient=self, proposal=proposal, resample=resample, config=config, b=b)


def log_q(log_pi, N: int, gradient: GradConfig):
    """Soft-resampling proposal log q = log(λ·π + (1−λ)/N); log π when not soft (or λ = 1).
    log_pi (N,) -> (N,)."""
    if gradient.resampling_grad == "soft" and float(gradient.soft_mix) < 1.0:
        lam = float(gradient.soft_mix)
        return jnp.logaddexp(math.log(lam) + log_pi, math.log(1.0 - lam) - math.log(N))
    return log_pi


def predict(
    key,
    state: TrackerState,
    context,
    *,
    gradient: GradConfig,
    proposal: Proposal,
    resample,
    config: TrackerConfig,
    b: int,
) -> Prediction:
    """Steps 1-4 of the differentiable mode for all N slots: parents resampled on
    stop-gradient weights (from q = λ·π + (1−λ)/N under 'soft'), the proposal's draw,
    the rejection stages of `rejection.redraw_budgets` run unconditionally (no fallback
    loop: reverse mode needs a static number of them; the slots left rejected take
    `filter.fall_back`'s posture), and the resampling factor of each
    slot's parent, π_a / sg(π_a) (value 1; DiffPF) or π_a / q_a (soft), in log_factor.
    -> filter.Prediction."""
    dtype = state.particles.dtype
    N = int(config.n_particles)
    sg = jax.lax.stop_gradient
    k_res, k_first, k_loop = jax.random.split(key, 3)
    lw = sg(state.log_weights)
    log_pi = resampling.log_normalise(state.log_weights)
    soft = gradient.resampling_grad == "soft"
    parents = resample(k_res, sg(log_q(log_pi, N, gradient)) if soft else lw, N)
    sample, slots, ok, total = first_round(k_first, parents, state, context, proposal=proposal, b=b)
    if proposal.can_reject and int(config.max_rounds) > 1:
        limit = rejection.max_total(config)
        res_cdf = resampling.cumulative(lw)  # once per frame, reused by every stage
        carry = (slots, ok, total, k_loop)
        # a stage with nothing pending changes nothing
        for D in rejection.redraw_budgets(config):
            carry = rejection.redraw_stage(carry, D, sample, res_cdf, limit, True)
        slots, ok, total, _ = carry
        slots = fall_back(slots, ok, proposal, config)
    phi, aux, parents, redrawn = slots
    draws, hit_bound = rejection.acceptance(ok, total, dtype)
    # redrawn slots drew their parent from π
    log_den = sg(log_pi[parents])
    if soft:
        log_den = jnp.where(redrawn, log_den, log_q(log_pi, N, gradient)[parents])
    return Prediction(phi, aux, log_pi[parents] - log_den, draws, hit_bound)


class DiffOutput(NamedTuple):
    """Per-frame outputs of `run` (leading T axis).

    estimate: (b,) weighted mean φ̂_t (eq. 5.3); joints: (15,3) its 3D joints (m);
    points2d: (15,2) its reprojection (pixels, eq. 5.8); log_lik: () log (1/N) Σ ŵ_n
    p(I_t|φ_n) with the unnormalised likelihood (eq. 5.10; `StepOutput.log_lik`);
    log_norm: () log normaliser of the implied observation density
    (`log_normaliser`); reproj: () mean distance (m, at the subject's depth) between the
    reprojected estimate and the observed points (0 when nothing is observed);
    ess: () 1/Σπ².
    """

    estimate: jnp.ndarray
    joints: jnp.ndarray
    points2d: jnp.ndarray
    log_lik: jnp.ndarray
    log_norm: jnp.ndarray
    reproj: jnp.ndarray
    ess: jnp.ndarray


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


def reprojection_error(points2d, obs: Observation, ctx: Context, unlabeled: bool = False):
    """Mean distance (m at the subject's depth) of observed points to the projected
    estimate's joints (eq. 5.9-5.10 without γ).  points2d (15,2) -> ()."""
    dist = likelihood.point_distances(points2d[None], obs, unlabeled)[0]
    valid = likelihood.valid_mask(obs).astype(dist.dtype)
    n = jnp.sum(valid)
    mean = jnp.where(n > 0, likelihood.reduce_distances(jnp.sum(dist * valid), n, "mean"), 0.0)
    return mean * camera_mod.metres_per_pixel(ctx.camera, ctx.root)


@partial(jax.jit, static_argnames=("config", "grad"))
def run(
    key,
    model: ActionModel,
    initial_postures,
    observations: Observation,
    contexts: Context,
    config: TrackerConfig,
    params: TrackerParams,
    grad: GradConfig = GradConfig(),
):
    """Track a sequence in the differentiable mode and add the learning objectives'
    terms.  -> DiffOutput (T,…), differentiable w.r.t. params (and initial postures,
    model arrays).

    initial_postures: (d,b); observations / contexts with a leading T axis.  With
    resampling_grad='stop_gradient' and filter='hard' the forward pass is the fast
    filter's for the same key unless a frame needs the fast filter's fallback redraw
    loop (more rejections than the static stages can fill).
    """
    trk = build(model, config, params, gradient=grad)
    _, outs = trk.run(trk.init(key, initial_postures), observations, contexts)
    pts = jax.vmap(camera_mod.project)(contexts.camera, outs.joints)
    unlabeled = bool(config.unlabeled)
    return DiffOutput(
        estimate=outs.estimate,
        joints=outs.joints,
        points2d=pts,
        log_lik=outs.log_lik,
        log_norm=jax.vmap(log_normaliser, in_axes=(0, 0, None))(observations, contexts, params.gamma),
        reproj=jax.vmap(lambda p, o, c: reprojection_error(p, o, c, unlabeled))(pts, observations, contexts),
        ess=outs.ess,
    )


def log_marginal(outs: DiffOutput, normalised: bool = True):
    """Σ_t log p̂(I_t | I_{1:t−1}) from `run`'s outputs; with the γ normaliser by
    default (`log_normaliser`).  -> ()."""
    ll = jnp.sum(outs.log_lik, axis=-1)
    return ll + jnp.sum(outs.log_norm, axis=-1) if normalised else ll
