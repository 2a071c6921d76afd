"""The filter (`filter.build`) on models of several actions and at playback rates: the
rates checked against the shortest action, the action posterior and the mean rate of
end-to-end runs, `build` under jit."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax import prior, tracker
from aspace_jax.core import aspace, body, camera
from aspace_jax.datasets import synthetic
from aspace_jax.tracker import (
    TrackerConfig,
    TrackerParams,
)
from tests.helpers import DWIN, two_actions


@pytest.fixture(scope="module")
def pair():
    """A cyclic action (F=7) and a non-cyclic one (F=5) in one aSpace, and their model
    (`helpers.two_actions`)."""
    return two_actions()


def test_build_checks_the_rates_against_the_shortest_action(pair):
    # a window at the fastest rate must fit in the shortest action (F=5): 3·2.0 ≥ 5
    m = pair[2]
    with pytest.raises(ValueError, match="rates"):
        tracker.build(m, TrackerConfig(d=DWIN, rates=(1.0, 2.0)))
    tracker.build(m, TrackerConfig(d=DWIN, rates=(1.0, 1.3)))  # 3·1.3 < 5


# ----------------------------------------------------------------------------- end to end


D_E2E = 5
T_E2E = 10


@pytest.fixture(scope="module")
def walks():
    """A synthetic walk (A) in a walker-fitted aSpace, and for a far (3 sd) and a near
    (0.5 sd) shift: the same walk shifted in aSpace (B), the model of both actions,
    and ground truth generated from B's mean (B's frames 7, 8, …, one per frame)."""
    motions = synthetic.walker(seed=0, n_subjects=2, n_cycles=2, trials_per_subject=1)
    J = np.asarray(motions[0].joints)
    psi = np.asarray(jax.jit(body.directions)(jnp.asarray(np.concatenate([np.asarray(mm.joints) for mm in motions]))))
    space = aspace.fit(psi, b=4)
    x = np.asarray(aspace.project(space, psi[: len(J)]))
    cycle = x[::3][:40]  # about one cycle at 40 fps
    F, b = cycle.shape
    eig = np.asarray(space.eigvals)

    def one(mean):
        cov = np.broadcast_to(np.diag(0.02 * eig), (F, b, b)).copy()
        return prior.ActionModel(
            mean=jnp.asarray(mean),
            sigma=jnp.asarray(np.broadcast_to(0.3 * np.sqrt(eig), (F, b)).copy()),
            direction=jnp.asarray(prior.directions(mean, D_E2E, True)),
            noise_cov=jnp.asarray(cov),
            noise_chol=jnp.asarray(np.linalg.cholesky(cov)),
            generic_cov=jnp.asarray(np.diag(0.05 * eig)),
            cyclic=jnp.asarray(True),
            d=jnp.asarray(D_E2E),
            space=space,
            fps=jnp.asarray(40.0),
        )

    a = one(cycle)
    lengths = np.asarray(body.limb_lengths(jnp.asarray(J)))
    T = D_E2E + T_E2E
    roots = np.stack([1.3 * np.arange(T) / 40.0, np.full(T, 0.9), np.zeros(T)], axis=-1)
    cam = camera.lateral(roots)

    @jax.jit
    def observed(xs):
        """Observations and contexts of the frames after the first d, from aSpace postures."""
        gt = body.forward(aspace.reconstruct(space, xs), jnp.asarray(lengths), jnp.asarray(roots))
        return (
            tracker.observe(cam, gt[D_E2E:]),
            tracker.make_contexts(cam, jnp.asarray(roots[D_E2E:]), jnp.asarray(lengths)),
        )

    out = {}
    for name, sd in (("far", 3.0), ("near", 0.5)):
        shift = np.zeros(b)
        shift[:2] = sd * np.sqrt(eig[:2])
        bm = one(cycle + shift)
        xs = (cycle + shift)[np.arange(7, 7 + T) % F]
        data = (jnp.asarray(xs[:D_E2E]),) + observed(jnp.asarray(xs))
        out[name] = (bm, prior.combine([a, bm], ["walk", "shifted"]), xs, data)
    return out


@functools.partial(jax.jit, static_argnames=("config",))
def _track(key, model, initial, obs, ctxs, config):
    """The default tracker's run (model traced: models of one structure share a compile)."""
    trk = tracker.build(model, config, TrackerParams.defaults())
    return trk.run(trk.init(key, initial), obs, ctxs)


def _weight_shares(final, F_a, rates=None):
    """NumPy: the weight share of the particles' windows per action, and their weighted
    mean rate, from a filter state."""
    lw = np.asarray(final.log_weights)
    pi = np.exp(lw - lw.max())
    pi /= pi.sum()
    win = np.asarray(final.aux["window"])
    assert win.min() >= 0 and win.max() < 2 * F_a
    post = np.array([pi[win < F_a].sum(), pi[win >= F_a].sum()])
    return post, (None if rates is None else float(np.sum(pi * np.asarray(rates)[np.asarray(final.aux["rate"])])))


def test_action_posterior_of_a_filter_on_two_actions(walks):
    cfg = TrackerConfig.defaults("npft", n_particles=64, d=D_E2E)
    bm, m, xs, data = walks["far"]
    final, out = _track(jax.random.key(0), m, *data, cfg)
    post = np.asarray(out.action_posterior)
    assert post.shape == (T_E2E, 2)
    np.testing.assert_allclose(post.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(post[2:, 1] > 0.9), post
    np.testing.assert_array_equal(np.asarray(out.rate), 1.0)
    np.testing.assert_allclose(post[-1], _weight_shares(final, 40)[0], atol=1e-12)
    err = np.abs(np.asarray(out.estimate) - xs[D_E2E:]) / np.sqrt(np.asarray(bm.space.eigvals))
    assert err.mean() < 0.5, err.mean()  # in B's standard deviations; measured 0.07

    # near actions (same compile): a posterior between 0 and 1, still the weight share
    bm, m, xs, data = walks["near"]
    final, out = _track(jax.random.key(0), m, *data, cfg)
    post = np.asarray(out.action_posterior)
    np.testing.assert_allclose(post.sum(axis=1), 1.0, atol=1e-12)
    assert post[:, 1].mean() > 0.5 and post[:, 1].min() < 0.9999, post
    np.testing.assert_allclose(post[-1], _weight_shares(final, 40)[0], atol=1e-12)


def test_playback_rates_in_the_filter(walks):
    rates = (0.8, 1.0, 1.25)
    cfg = TrackerConfig.defaults("pft", n_particles=64, d=D_E2E, max_rounds=8, rates=rates)
    bm, m, xs, (initial, obs, ctxs) = walks["far"]
    # built outside jit: `build` reads the segment lengths of a traced model with NumPy
    # (see test_build_with_rates_under_jit)
    trk = tracker.build(m, cfg, TrackerParams.defaults())
    final, out = jax.jit(lambda key: trk.run(trk.init(key, initial), obs, ctxs))(jax.random.key(0))
    post = np.asarray(out.action_posterior)
    np.testing.assert_allclose(post.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(post[2:, 1] > 0.9), post
    rate = np.asarray(out.rate)
    assert rate.shape == (T_E2E,) and np.all((rate >= 0.8 - 1e-12) & (rate <= 1.25 + 1e-12)), rate
    assert np.ptp(rate) > 0  # a weighted mean of drawn rates, not a constant
    want_post, want_rate = _weight_shares(final, 40, rates)
    np.testing.assert_allclose(post[-1], want_post, atol=1e-12)
    np.testing.assert_allclose(rate[-1], want_rate, atol=1e-12)
    assert float(out.draws_per_accept.max()) >= 1.0
    err = np.abs(np.asarray(out.estimate) - xs[D_E2E:]) / np.sqrt(np.asarray(bm.space.eigvals))
    assert err.mean() < 0.5, err.mean()


def test_a_walk_particle_follows_the_mean_in_the_other_actions_directions(walks):
    """A PFT on two actions with dims (2, 4): every particle matched into the walk holds
    ψ̄ of its window in directions 2-3, whatever its history; the shifted action's
    particles move in all four."""
    cfg = TrackerConfig.defaults("pft", n_particles=64, d=D_E2E, max_rounds=8)
    bm, m, xs, data = walks["near"]
    m = prior.combine(prior.split(m), m.action_names, dims=[2, 4])
    final, _ = _track(jax.random.key(3), m, *data, cfg)
    win = np.asarray(final.aux["window"])
    phi, mean = np.asarray(final.particles), np.asarray(m.mean)
    walkers = win < 40
    assert 0 < walkers.sum() < len(win)
    np.testing.assert_array_equal(phi[walkers, 2:], mean[win[walkers], 2:])
    assert np.abs(phi[~walkers, 2:] - mean[win[~walkers], 2:]).min() > 0


def test_build_with_rates_under_jit(pair):
    """`build` inside jit, on a traced model of two actions (its segment lengths cannot be
    read, so the rates are checked by the caller): three frames at two playback rates
    equal those of the tracker built outside jit on the concrete model: the same draws
    (windows, rates, weights' order) and the same numbers to 1e-12 relative.  XLA folds
    the concrete model's constants, so sums may differ in the last bits."""
    m = pair[2]
    cfg = TrackerConfig(d=DWIN, rates=(0.9, 1.0), n_particles=32)
    T = 3
    roots = jnp.stack([0.03 * jnp.arange(T), jnp.full(T, 0.9), jnp.zeros(T)], axis=-1)
    gt = body.forward(aspace.reconstruct(m.space, m.mean[DWIN - 1 : DWIN - 1 + T]), m.lengths, roots)
    cam = camera.lateral(np.asarray(roots))
    obs, ctxs = tracker.observe(cam, gt), tracker.make_contexts(cam, roots, m.lengths)
    key = jax.random.key(0)

    def track(trk, mm):
        return trk.run(trk.init(key, mm.mean[:DWIN]), obs, ctxs)

    final, outs = jax.jit(lambda mm: track(tracker.build(mm, cfg), mm))(m)
    built = tracker.build(m, cfg)
    want_final, want = jax.jit(lambda: track(built, m))()
    for f in want._fields:
        np.testing.assert_allclose(getattr(outs, f), getattr(want, f), rtol=1e-12, atol=1e-15, err_msg=f)
    for f in ("particles", "log_weights", "history", "estimate"):
        np.testing.assert_allclose(getattr(final, f), getattr(want_final, f), rtol=1e-12, atol=1e-15, err_msg=f)
    for k in ("window", "rate"):
        np.testing.assert_array_equal(final.aux[k], want_final.aux[k], err_msg=k)
    for k in ("shared", "per_rate"):
        np.testing.assert_allclose(final.cache[k], want_final.cache[k], rtol=1e-12, err_msg=k)
    assert float(outs.draws_per_accept.max()) > 1.0  # rejections were redrawn


def test_action_posterior_of_one_action_is_one(walks):
    bm, m, xs, data = walks["far"]
    cfg = TrackerConfig.defaults("npft", n_particles=64, d=D_E2E)
    _, out = _track(jax.random.key(0), bm, *data, cfg)
    assert out.action_posterior.shape == (T_E2E, 1)
    np.testing.assert_array_equal(np.asarray(out.action_posterior), 1.0)
    np.testing.assert_array_equal(np.asarray(out.rate), 1.0)
