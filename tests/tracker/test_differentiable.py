"""The tracker's differentiable mode: forward value equals the fast filter's, which
parameters get gradients, soft resampling at λ=1, refinement.  (Its gradient against
an exact oracle, the Kalman filter, is in test_tracker_parts.)

Kept fast (compilation dominates: every distinct static config / GradConfig / jit
wrapper is one XLA compile of the whole scan): N=16 particles, T=5 tracked frames,
one model shared with tests/tuning/test_learn.py and test_tracker (`synthetic_case`).
Every differentiable-mode run and gradient of the file (four reverse-mode gradients,
the forward runs, the fast run they are compared with) is ONE compiled program
(`derived`): XLA's fixed costs are paid once and the gradients' identical forward
parts compiled once, about half the compilation of the pieces compiled apart.  The
main tracker is compiled once per config (`_main_tracker_runs`; CFG1's also reused by
run_refined and test_learn's compare_params test).  Everything is
float64 (conftest): the FD check needs it, and one dtype lets test_learn reuse these
compilations.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax import tracker
from aspace_jax.core import aspace, body, camera
from aspace_jax.tracker import TrackerConfig, TrackerParams
from aspace_jax.tracker import differentiable as diff
from aspace_jax.tuning import refine
from tests.helpers import walking_case

D = 10
T = 5  # tracked frames
N = 16  # particles
TH0 = np.log([30.0, 80.0, 3.0, 1.0])  # thesis defaults, log α, γ, k, s


def synthetic_case():
    """(model, motions): a b=5, d=10 walking model learnt from synthetic subjects 0 and
    2; motions[1] is a held-out trial (`helpers.walking_case`: learnt once per process,
    shared with test_learn and test_tracker)."""
    return walking_case()


@pytest.fixture(scope="module")
def case():
    """The synthetic model, and T frames of a held-out trial observed frontally (3
    joints), exactly as `tracker.track_sequence` observes it."""
    model, motions = synthetic_case()
    gt = jnp.asarray(motions[1].joints[: D + T])
    cam = camera.viewpoint("frontal", np.asarray(gt[:, body.PELVIS]))
    ip = aspace.project(model.space, body.directions(gt[:D]))
    obs = tracker.observe(cam, gt[D:], body.parse_joint_set("3"))
    ctx = tracker.make_contexts(cam, gt[D:, body.PELVIS], body.limb_lengths(gt))
    return model, ip, obs, ctx, gt


# the main tracker is compiled once for the whole file and test_learn: through
# track_sequence (run_batch), frontal / 3 joints / N / max_rounds=1 / 2 runs
CFG1 = TrackerConfig.defaults("pft", n_particles=N, max_rounds=1)
RUNS = 2


#: the differentiable mode's configs and settings of the tests below
CFG_NPFT = TrackerConfig.defaults("npft", n_particles=N)
CFG_SIGMOID = TrackerConfig.defaults("pft", n_particles=N)
CFG_ROUNDS = TrackerConfig.defaults("pft", n_particles=N, max_rounds=5)
#: one stage of N candidates fills every pending slot: the fast filter's fallback loop
#: is not needed, so its forward pass is the differentiable mode's
CFG_REDRAW = TrackerConfig.defaults("pft", n_particles=N, max_rounds=5, round_fraction=1.0)
HARD = diff.GradConfig(filter="hard")
HARD_SOFT = diff.GradConfig(filter="hard", resampling_grad="soft", soft_mix=0.5)
SIGMOID = diff.GradConfig(filter="sigmoid")
SIGMOID_NO_SCORE = diff.GradConfig(filter="sigmoid", match_score=False)
#: log α, γ, k, s of the redraw test: k=2, a tighter filter (slots are redrawn)
TH_REDRAW = np.log([30.0, 80.0, 2.0, 1.0])


def _run_keys(key):
    """The keys of track_sequence's RUNS runs for ``key`` (its protocol's split)."""
    _, k_runs = jax.random.split(key)
    return jax.random.split(k_runs, RUNS)


def _main_tracker_runs(cfg, key):
    model, motions = synthetic_case()
    res = tracker.track_sequence(
        key, model, motions[1].joints[: D + T], "frontal", body.parse_joint_set("3"), cfg, runs=RUNS
    )
    return res, _run_keys(key)


@pytest.fixture(scope="module")
def derived(case):
    """Everything the tests below compute in the differentiable mode, as one compiled
    program (see the module docstring): reverse-mode gradients (jax.grad) of the mean
    reprojection objective in log α, γ, k, s; forward runs for the main tracker's keys;
    the fast filter's run the redraw test compares with.  -> dict of NumPy trees."""
    model, ip, obs, ctx, _ = case

    def objective(th, cfg, grad, key):
        out = diff.run(key, model, ip, obs, ctx, cfg, TrackerParams(*jnp.exp(th)), grad)
        return jnp.mean(out.reproj), out

    def gradient(th, cfg, grad, key):
        return jax.grad(lambda t: objective(t, cfg, grad, key)[0])(th)

    def forward(cfg, keys):  # one unbatched run per key (lax.map: a loop, not a vmap)
        return jax.lax.map(lambda k: diff.run(k, model, ip, obs, ctx, cfg, TrackerParams.defaults(), HARD), keys)

    @jax.jit
    def everything(th0, th_redraw, keys):
        k2, k4 = jax.random.PRNGKey(2), jax.random.PRNGKey(4)
        redraw_grad, redraw_out = jax.grad(lambda t: objective(t, CFG_REDRAW, HARD, k4), has_aux=True)(th_redraw)
        fast = tracker.build(model, CFG_REDRAW, TrackerParams(*jnp.exp(th_redraw)))
        return {
            "forward_pft": forward(CFG1, keys),
            "forward_npft": forward(CFG_NPFT, keys),
            "sigmoid": gradient(th0, CFG_SIGMOID, SIGMOID, k2),
            "sigmoid_no_score": gradient(th0, CFG_SIGMOID, SIGMOID_NO_SCORE, k2),
            "hard_soft": gradient(th0, CFG_ROUNDS, HARD_SOFT, k2),
            "redraw_grad": redraw_grad,
            "redraw_out": redraw_out,
            "redraw_fast": fast.run(fast.init(k4, ip), obs, ctx)[1],
        }

    out = everything(jnp.asarray(TH0), jnp.asarray(TH_REDRAW), _run_keys(jax.random.PRNGKey(3)))
    return jax.tree_util.tree_map(np.asarray, out)


def _forward_check(derived, name, cfg):
    res, _ = _main_tracker_runs(cfg, jax.random.PRNGKey(3))
    ref, out = res.outputs, derived[name]
    assert np.all(np.isfinite(ref.log_lik)) and not np.allclose(ref.estimate[0, 0], ref.estimate[0, -1])
    for r in range(RUNS):
        np.testing.assert_allclose(out.log_lik[r], ref.log_lik[r], atol=1e-10)
        np.testing.assert_allclose(out.estimate[r], ref.estimate[r], atol=1e-10)


def test_forward_equals_main_tracker_pft(derived):
    """stop_gradient estimator, hard filter, no rejection rounds (max_rounds=1): the
    same per-frame log marginal likelihood and estimates as the main tracker
    (track_sequence's vmapped runs) for the same keys (atol 1e-10)."""
    _forward_check(derived, "forward_pft", CFG1)


@pytest.mark.slow
def test_forward_equals_main_tracker_npft(derived):
    """The same for NPFT (b_filt=0: no posture filter at all)."""
    _forward_check(derived, "forward_npft", CFG_NPFT)


def test_soft_resampling_proposal():
    """Soft resampling's proposal q = λπ + (1−λ)/N: at λ = 1 it is π itself (so the
    forward pass is standard resampling, weight factor π_a/q_a = 1); at λ = 0.5 the
    mixture, normalised."""
    log_pi = jnp.log(jnp.array([0.7, 0.2, 0.1, 0.0]))
    one = diff.log_q(log_pi, 4, diff.GradConfig(resampling_grad="soft", soft_mix=1.0))
    np.testing.assert_array_equal(one, log_pi)
    half = np.exp(diff.log_q(log_pi, 4, diff.GradConfig(resampling_grad="soft", soft_mix=0.5)))
    np.testing.assert_allclose(half, 0.5 * np.array([0.7, 0.2, 0.1, 0.0]) + 0.125, rtol=1e-12)
    np.testing.assert_array_equal(diff.log_q(log_pi, 4, diff.GradConfig()), log_pi)


def test_sigmoid_filter_gradients_and_match_score(derived):
    """Sigmoid filter, stop-gradient estimator: every parameter moves the reprojection
    objective (k too, through the smooth filter); α reaches it only through the match
    choice's score factor, so without that factor its gradient is exactly 0."""
    with_score, without = derived["sigmoid"], derived["sigmoid_no_score"]
    assert np.all(np.isfinite(with_score)) and np.all(with_score != 0.0)
    assert without[0] == 0.0 and np.all(without[1:] != 0.0)


@pytest.mark.slow
def test_hard_filter_gives_k_no_gradient_and_no_nan(derived):
    """With rejection rounds (max_rounds=5, so slots are redrawn) and the soft (λ=0.5)
    resampling factor (redrawn slots divide by π, the others by q): the gradient is
    finite, exactly 0 for k (the hard filter is a step function of k) and non-zero for
    α, γ and s."""
    g = derived["hard_soft"]
    assert np.all(np.isfinite(g)) and g[2] == 0.0 and np.all(g[[0, 1, 3]] != 0.0)


def test_gradconfig_errors_name_the_field():
    with pytest.raises(ValueError, match="resampling_grad"):
        diff.GradConfig(resampling_grad="x").validate()
    with pytest.raises(ValueError, match="soft_mix"):
        diff.GradConfig(soft_mix=0.0).validate()
    with pytest.raises(ValueError, match="filter"):
        diff.GradConfig(filter="x").validate()
    with pytest.raises(ValueError, match="temperature"):
        diff.GradConfig(temperature=0.0).validate()


def test_refine_estimate_raises_log_posterior(case):
    """20 Adam steps from a perturbed start raise the log-posterior by more than 1."""
    model, ip, obs, ctx, gt = case
    p = TrackerParams.defaults()
    o = jax.tree_util.tree_map(lambda a: a[0], obs)
    c = jax.tree_util.tree_map(lambda a: a[0], ctx)

    @jax.jit
    def before_after(ip):
        mean, cov = refine.prior_from_history(model, ip, p)
        start = mean + 0.05 * jnp.ones_like(mean)
        prec = jnp.linalg.inv(cov)
        new = refine.refine_estimate(start, o, c, model, mean, cov, p, steps=20, lr=0.01)
        return (
            refine.log_posterior(start, o, c, model, mean, prec, p.gamma),
            refine.log_posterior(new, o, c, model, mean, prec, p.gamma),
        )

    before, after = before_after(ip)
    assert float(after) > float(before) + 1.0


def test_run_refined_returns_both():
    """Refinement changes the per-frame errors and keeps them finite.  (The same
    sequence length, N, runs and RefineConfig as test_learn's compare_params test, so
    the two share their compilations.)"""
    model, motions = synthetic_case()
    gt = motions[1].joints[: D + T]
    res, ref = refine.run_refined(
        jax.random.PRNGKey(0),
        model,
        gt,
        "frontal",
        body.parse_joint_set("3"),
        CFG1,
        runs=RUNS,
        refine=refine.RefineConfig(steps=3),
    )
    assert ref.errors.shape == res.errors.shape == (2, T)
    assert np.all(np.isfinite(ref.errors)) and not np.allclose(ref.errors, res.errors)


def test_hard_filter_with_redraws_forward_equals_fast_filter(derived):
    """Differentiable mode, hard filter, rejections redrawn in its static stages: the
    same forward pass as the fast filter (whose fallback loop is not needed here: one
    stage of N candidates fills every pending slot), and a finite gradient, exactly 0
    for k (the forward pass is the one jax.grad differentiates, k=2)."""
    fast, out, g = derived["redraw_fast"], derived["redraw_out"], derived["redraw_grad"]
    assert float(np.max(fast.draws_per_accept)) > 1.0  # slots were redrawn
    np.testing.assert_allclose(out.log_lik, fast.log_lik, atol=1e-10)
    np.testing.assert_allclose(out.estimate, fast.estimate, atol=1e-10)
    assert np.all(np.isfinite(g)) and float(g[2]) == 0.0
