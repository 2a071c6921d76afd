"""The tracker's pluggable parts: a user proposal, likelihood and resampler through
`tracker.build`, under jit, vmap and grad, checked against a different algorithm — the
Kalman filter — on a 1-D linear-Gaussian model:

    x_t = A x_{t−1} + √Q ε_t,   y_t = x_t + √R δ_t,   x_0 known.

The bootstrap filter's weighted means approach the Kalman filtered means, its
log-likelihood estimate log p̂(y_1:T) the exact one, and (in the differentiable mode,
DiffPF) its gradient the exact ∂ log p / ∂A, within Monte-Carlo error.
"""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax import tracker
from aspace_jax.core import aspace, camera
from aspace_jax.prior.action_model import ActionModel
from aspace_jax.tracker import TrackerConfig, TrackerParams, likelihood
from aspace_jax.tracker.differentiable import GradConfig

A_TRUE, Q, R = 0.9, 0.3**2, 0.5**2
X0 = 0.4
T = 25
D = 3


def toy_model():
    """A b = 1 ActionModel: the filter needs one for shapes and its joint output; the
    toy's parts never read its arrays."""
    F = 4
    basis = np.zeros((36, 1))
    basis[0, 0] = 1.0
    space = aspace.ASpace(
        mean=jnp.zeros(36).at[1].set(1.0),
        basis=jnp.asarray(basis),
        eigvals=jnp.ones(1),
        explained=jnp.asarray(1.0),
        all_eigvals=jnp.ones(36),
    )
    one = jnp.ones((F, 1))
    return ActionModel(
        mean=0 * one,
        sigma=one,
        direction=one,
        noise_cov=jnp.ones((F, 1, 1)),
        noise_chol=jnp.ones((F, 1, 1)),
        generic_cov=jnp.ones((1, 1)),
        cyclic=jnp.asarray(True),
        d=jnp.asarray(D),
        space=space,
    )


def simulate(seed=0):
    rng = np.random.default_rng(seed)
    x, ys = X0, []
    for _ in range(T):
        x = A_TRUE * x + math.sqrt(Q) * rng.normal()
        ys.append(x + math.sqrt(R) * rng.normal())
    return np.asarray(ys)


def kalman(ys, A):
    """Filtered means (T,) and log p(y_1:T), written as the textbook recursion (jnp so
    that jax.grad gives the exact score)."""
    m, P, ll, means = X0, 0.0, 0.0, []
    for y in ys:
        m, P = A * m, A * A * P + Q
        S = P + R
        ll = ll - 0.5 * (jnp.log(2 * jnp.pi * S) + (y - m) ** 2 / S)
        K = P / S
        m, P = m + K * (y - m), (1 - K) * P
        means.append(m)
    return jnp.stack(means), ll


def random_walk(A):
    """The user proposal: x′ = A x + √Q ε, nothing rejected."""

    def proposal(key, state, parents, context):
        eps = jax.random.normal(key, (parents.shape[0], 1), state.particles.dtype)
        return A * state.particles[parents] + math.sqrt(Q) * eps, jnp.ones(parents.shape, bool), {}

    return proposal


def gaussian_obs(particles, y, context, params):
    return -0.5 * (jnp.log(2 * jnp.pi * R) + (y - particles[:, 0]) ** 2 / R)


TOY_LIK = likelihood.Likelihood(on_joints=None, on_particles=gaussian_obs)


def stratified(key, log_weights, n):
    """A user resampler (not one of the built-in schemes): one uniform per stratum."""
    w = jnp.exp(log_weights - jax.nn.logsumexp(log_weights))
    u = (jnp.arange(n) + jax.random.uniform(key, (n,), log_weights.dtype)) / n
    return jnp.clip(jnp.searchsorted(jnp.cumsum(w), u), 0, log_weights.shape[0] - 1)


def contexts():
    cam = camera.Camera(f=jnp.asarray(1000.0), c=jnp.zeros(2), R=jnp.eye(3), t=jnp.asarray([0.0, 0.0, 5.0]))
    return tracker.make_contexts(cam, jnp.zeros((T, 3)), jnp.full((12,), 0.3))


N = 4000
RUNS = 6
CFG = TrackerConfig(n_particles=N, d=D, b_filt=0, variant="generic")


def _tracker(A, gradient=None):
    return tracker.build(
        toy_model(),
        CFG,
        TrackerParams.defaults(),
        proposal=tracker.proposals.from_function(random_walk(A), can_reject=False),
        log_likelihood=TOY_LIK,
        resample=stratified,
        gradient=gradient,
    )


@functools.lru_cache(maxsize=None)
def _runs():
    ys = jnp.asarray(simulate())
    trk = _tracker(A_TRUE)
    keys = jax.random.split(jax.random.key(0), RUNS)
    init = jnp.full((D, 1), X0)
    _, outs = jax.jit(trk.run_batch)(keys, init, ys, contexts())
    return ys, outs


def test_user_parts_match_the_kalman_filter():
    ys, outs = _runs()
    km, kll = kalman(np.asarray(ys), A_TRUE)
    est = np.asarray(outs.estimate[..., 0])  # (RUNS,T)
    # posterior std ≈ 0.26: the mean of N particles errs by ~0.26/√N per run
    assert np.max(np.abs(est.mean(0) - np.asarray(km))) < 0.02
    assert np.max(np.abs(est - np.asarray(km)[None])) < 0.05
    ll = np.asarray(outs.log_lik.sum(-1))  # (RUNS,)
    se = ll.std(ddof=1) / math.sqrt(RUNS) + 0.01
    assert abs(ll.mean() - float(kll)) < 4 * se + 0.05, (ll, float(kll))
    # a different A is clearly worse in likelihood (the test would notice a broken proposal)
    assert float(kalman(np.asarray(ys), 0.3)[1]) < float(kll) - 1.0


def test_user_parts_under_jit_equal_eager():
    ys, outs = _runs()
    trk = _tracker(A_TRUE)
    keys = jax.random.split(jax.random.key(0), RUNS)
    st = trk.init(keys[2], jnp.full((D, 1), X0))
    _, eager = trk.run(st, ys, contexts())
    np.testing.assert_allclose(eager.estimate, outs.estimate[2], rtol=1e-9, atol=1e-12)


def test_user_resampler_is_used():
    """Replacing the resampler changes the draws (the part is not ignored)."""
    ys, outs = _runs()
    trk = tracker.build(
        toy_model(), CFG, TrackerParams.defaults(), proposal=random_walk(A_TRUE), log_likelihood=TOY_LIK
    )
    keys = jax.random.split(jax.random.key(0), RUNS)
    _, other = jax.jit(trk.run_batch)(keys, jnp.full((D, 1), X0), ys, contexts())
    assert not np.allclose(other.estimate, outs.estimate)
    assert np.max(np.abs(np.asarray(other.estimate).mean(0) - np.asarray(outs.estimate).mean(0))) < 0.03


def test_differentiable_mode_gradient_matches_kalman():
    """∂ log p̂ / ∂A by jax.grad through run (DiffPF: the resampling's zero-valued score
    factors) against the exact Kalman score.  Without those factors (soft resampling at
    λ = 1, the same forward pass) the gradient is far off: the factors matter."""
    ys = jnp.asarray(simulate())
    keys = jax.random.split(jax.random.key(1), RUNS)

    def grads_of(grad):
        def loglik(A, key):
            trk = _tracker(A, grad)
            _, outs = trk.run(trk.init(key, jnp.full((D, 1), X0)), ys, contexts())
            return jnp.sum(outs.log_lik)

        vals, g = jax.jit(jax.vmap(jax.value_and_grad(loglik), in_axes=(None, 0)))(A_TRUE, keys)
        return np.asarray(vals), np.asarray(g)

    exact = float(jax.grad(lambda a: kalman(ys, a)[1])(A_TRUE))
    vals, g = grads_of(GradConfig(resampling_grad="stop_gradient", filter="hard"))
    assert np.all(np.isfinite(g))
    se = g.std(ddof=1) / math.sqrt(RUNS)
    assert abs(g.mean() - exact) < 4 * se + 0.1 * abs(exact), (g, exact)
    # the forward pass is the ordinary filter's
    trk = _tracker(A_TRUE)
    _, o = jax.jit(trk.run)(trk.init(keys[0], jnp.full((D, 1), X0)), ys, contexts())
    np.testing.assert_allclose(vals[0], jnp.sum(o.log_lik), rtol=1e-9)
    vals1, g1 = grads_of(GradConfig(resampling_grad="soft", soft_mix=1.0, filter="hard"))
    np.testing.assert_allclose(vals1, vals, rtol=1e-9)
    assert abs(g1.mean() - exact) > 10 * (se + 0.1 * abs(exact)), (g1, exact)


def test_readme_library_example_runs(capsys):
    """The README's "Use it as a library" block runs as printed and tracks the walk
    (a custom likelihood through build, under jit and vmap)."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    section = text.split("## Use it as a library", 1)[1]
    code = section.split("```python", 1)[1].split("```", 1)[0]
    ns = {}
    exec(compile(code, "README.md", "exec"), ns)
    out = capsys.readouterr().out
    err_mm = float(out.split("mean 3D error", 1)[1].split()[0])
    assert ns["outs"].joints.shape == (8, 60, 15, 3)
    assert err_mm < 40.0, out


def test_joints_likelihood_part_equals_fast_path_and_differentiates():
    """A likelihood of the documented joints signature, (joints (N,15,3), observation,
    context, params) -> (N,): eq. 5.10 written that way gives the default tracker's
    run, and jax.grad reaches γ through it in the differentiable mode."""
    from aspace_jax.core import body
    from aspace_jax.datasets import synthetic
    from aspace_jax.prior import from_motions

    walks = synthetic.walker(seed=0, n_subjects=3, n_cycles=3, trials_per_subject=2)
    model, _ = from_motions.learn_from_motions(walks[0::2], b=5, d=10)
    gt = jnp.asarray(walks[1].joints[:18])
    cam = camera.viewpoint("frontal", np.asarray(gt[:, 0]))
    obs = tracker.observe(cam, gt[10:], (4, 7, 12))
    ctx = tracker.make_contexts(cam, gt[10:, 0], body.limb_lengths(gt))
    init = aspace.project(model.space, body.directions(gt[:10]))
    cfg = TrackerConfig.defaults("pft", n_particles=32)
    on_joints = lambda j, o, c, p: likelihood.log_likelihood_joints(j, o, c, p.gamma)

    def run(params, ll=None, gradient=None):
        trk = tracker.build(model, cfg, params, log_likelihood=ll, gradient=gradient)
        return trk.run(trk.init(jax.random.key(5), init), obs, ctx)[1]

    a = jax.jit(lambda p: run(p))(TrackerParams.defaults())
    b = jax.jit(lambda p: run(p, on_joints))(TrackerParams.defaults())
    np.testing.assert_allclose(b.estimate, a.estimate, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(b.log_lik, a.log_lik, rtol=1e-7, atol=1e-9)
    g = jax.jit(
        jax.grad(
            lambda gam: jnp.sum(run(TrackerParams.defaults(gamma=gam), on_joints, GradConfig(filter="sigmoid")).log_lik)
        )
    )(80.0)
    assert np.isfinite(float(g)) and float(g) != 0.0


@pytest.mark.realdata
def test_readme_python_use_runs_from_any_folder(data_root, tmp_path, monkeypatch):
    """The README's "Python use" block finds the data wherever it is run from."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    code = text.split("## Python use", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("ASPACE_DATA", str(data_root))
    ns = {}
    exec(compile(code, "README.md", "exec"), ns)
    assert ns["x"].shape == (ns["m"].joints.shape[0], 5)
