"""The differentiable filter: forward value equals the main tracker's, gradients equal
central finite differences (float64, fixed draws), soft resampling at λ=1, refinement."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax import action_model, aspace, body, camera, synthetic, tracker
from aspace_jax.tracker import TrackerConfig, TrackerParams
from aspace_jax.tracker import differentiable as diff

D = 10
T = 8  # tracked frames


@pytest.fixture(scope="module")
def case():
    """A synthetic walking model, and a trial of a training subject observed laterally."""
    motions = synthetic.walker(seed=0, n_subjects=3, n_cycles=3, trials_per_subject=2)
    model, _ = action_model.learn_from_motions(motions[0::2], b=5, d=D)
    gt = jnp.asarray(motions[1].joints[: D + T])
    cam = camera.lateral(np.asarray(gt[:, body.PELVIS]))
    ip = aspace.project(model.space, body.directions(gt[:D]))
    obs = tracker.observe(cam, gt[D:], body.parse_joint_set("3"))
    ctx = tracker.make_contexts(cam, gt[D:, body.PELVIS], body.limb_lengths(gt))
    return model, ip, obs, ctx, gt


@pytest.mark.parametrize("variant,over", [("pft", dict(max_rounds=1)), ("npft", {})])
def test_forward_equals_main_tracker(case, variant, over):
    """stop_gradient estimator, hard filter, no rejection rounds: the same log marginal
    likelihood and estimates as tracker.run for the same key (to 1e-10)."""
    model, ip, obs, ctx, _ = case
    cfg = TrackerConfig.defaults(variant, n_particles=64, **over)
    p = TrackerParams.defaults()
    key = jax.random.PRNGKey(3)
    ref = tracker.run(key, model, ip, obs, ctx, cfg, p)
    out = diff.run(key, model, ip, obs, ctx, cfg, p, diff.GradConfig(filter="hard"))
    np.testing.assert_allclose(out.log_lik, ref.log_lik, atol=1e-10)
    np.testing.assert_allclose(out.estimate, ref.estimate, atol=1e-10)
    # soft resampling with λ = 1 is standard resampling in value
    soft = diff.run(key, model, ip, obs, ctx, cfg, p, diff.GradConfig(filter="hard", resampling_grad="soft", soft_mix=1.0))
    np.testing.assert_allclose(soft.log_lik, ref.log_lik, atol=1e-10)


def _loss(th, th0, case, cfg, grad, which):
    model, ip, obs, ctx, _ = case
    outs = diff.run(jax.random.PRNGKey(1), model, ip, obs, ctx, cfg, TrackerParams(*jnp.exp(th)), grad,
                    TrackerParams(*jnp.exp(th0)))
    return jnp.mean(outs.reproj) if which == "reproj" else -diff.log_marginal(outs)


@pytest.mark.parametrize("which", ["reproj", "ml"])
def test_gradient_matches_finite_differences(case, which):
    """jax.grad w.r.t. (log α, log γ, log k, log s) equals central differences of the
    same objective with the draws fixed at θ0 (ref_params), N=64, sigmoid filter,
    stop-gradient estimator; tolerance rtol 1e-5 + atol 1e-6·max|g| (float64, ε=1e-5).
    At θ = θ0 that gradient is the estimator's own (checked too)."""
    model, ip, obs, ctx, _ = case
    cfg = TrackerConfig.defaults("pft", n_particles=64)
    grad = diff.GradConfig(filter="sigmoid", resampling_grad="stop_gradient")
    th0 = jnp.log(jnp.array([30.0, 80.0, 3.0, 1.0]))
    g = jax.grad(_loss)(th0, th0, case, cfg, grad, which)
    eps = 1e-5
    fd = np.array([(_loss(th0.at[j].add(eps), th0, case, cfg, grad, which)
                    - _loss(th0.at[j].add(-eps), th0, case, cfg, grad, which)) / (2 * eps) for j in range(4)])
    assert np.all(np.isfinite(g)) and np.all(np.abs(g) > 0)
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(fd)))

    def est(th):
        outs = diff.run(jax.random.PRNGKey(1), model, ip, obs, ctx, cfg, TrackerParams(*jnp.exp(th)), grad)
        return jnp.mean(outs.reproj) if which == "reproj" else -diff.log_marginal(outs)

    np.testing.assert_allclose(jax.grad(est)(th0), g, rtol=1e-9, atol=1e-12)


def test_hard_filter_gives_k_no_gradient_and_no_nan(case):
    model, ip, obs, ctx, _ = case
    cfg = TrackerConfig.defaults("pft", n_particles=32, max_rounds=5)
    th0 = jnp.log(jnp.array([30.0, 80.0, 3.0, 1.0]))
    for grad in (diff.GradConfig(filter="hard"), diff.GradConfig(resampling_grad="soft", soft_mix=0.5)):
        def f(th):
            outs = diff.run(jax.random.PRNGKey(2), model, ip, obs, ctx, cfg, TrackerParams(*jnp.exp(th)), grad)
            return jnp.mean(outs.reproj)
        g = jax.grad(f)(th0)
        assert np.all(np.isfinite(g))
        if grad.filter == "hard":
            assert g[2] == 0.0


def test_gradconfig_errors_name_the_field():
    with pytest.raises(ValueError, match="resampling_grad"):
        diff.GradConfig(resampling_grad="x").validate()
    with pytest.raises(ValueError, match="soft_mix"):
        diff.GradConfig(soft_mix=0.0).validate()
    with pytest.raises(ValueError, match="filter"):
        diff.GradConfig(filter="x").validate()


def test_refine_estimate_raises_log_posterior(case):
    model, ip, obs, ctx, gt = case
    p = TrackerParams.defaults()
    o = jax.tree_util.tree_map(lambda a: a[0], obs)
    c = jax.tree_util.tree_map(lambda a: a[0], ctx)
    mean, cov = diff.prior_from_history(model, ip, p)
    start = mean + 0.05 * jnp.ones_like(mean)
    prec = jnp.linalg.inv(cov)
    before = diff.log_posterior(start, o, c, model, mean, prec, p.gamma)
    new = diff.refine_estimate(start, o, c, model, mean, cov, p, steps=20, lr=0.01)
    after = diff.log_posterior(new, o, c, model, mean, prec, p.gamma)
    assert float(after) > float(before) + 1.0


def test_run_refined_returns_both(case):
    model, ip, obs, ctx, _ = case
    motions = synthetic.walker(seed=0, n_subjects=3, n_cycles=3, trials_per_subject=2)
    gt = motions[1].joints[: D + 12]
    cfg = TrackerConfig.defaults("pft", n_particles=32)
    res, ref = diff.run_refined(jax.random.PRNGKey(0), model, gt, "lateral", None, cfg, runs=2,
                                refine=diff.RefineConfig(steps=5))
    assert ref.errors.shape == res.errors.shape == (2, 12)
    assert np.all(np.isfinite(ref.errors)) and not np.allclose(ref.errors, res.errors)
