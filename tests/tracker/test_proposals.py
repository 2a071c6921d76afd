"""`proposals.learnt` at playback rates and with action-switch moves: the joint draw of
(rate, window), the sticky rate prior, the switch moves, and the one rate as the
thesis's proposal, against NumPy enumerations of eq. 5.4 (`tests/reference/actions_ref.py`
for the frame rules)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax import prior
from aspace_jax.tracker import (
    TrackerParams,
    TrackerState,
    proposals,
)
from tests.helpers import make_model, make_space, two_actions
from tests.reference.actions_ref import maha, ref_interp, ref_nearest, segs_of


@pytest.fixture(scope="module")
def pair():
    """A cyclic action (F=7) and a non-cyclic one (F=5) in one aSpace, and their model
    (`helpers.two_actions`)."""
    return two_actions()


# ----------------------------------------------------------------------------- rate draw


def _np_v_phi(past, phi):
    X = np.concatenate([past, phi[None]], axis=0)
    steps = np.diff(X, axis=0)
    n = np.linalg.norm(steps, axis=-1, keepdims=True)
    steps = np.where(n > 0, steps / np.where(n > 0, n, 1), 0.0)
    v = steps.sum(axis=0)
    return v / np.linalg.norm(v)


@pytest.fixture(scope="module")
def rate_draw():
    """A tiny model of two actions (F = 5 + 4, b=2, d=3), a history played at rate 0.8
    near window 2, a particle near ψ̄_2, and the NumPy enumeration of log s_{r,i}
    (eq. 5.4 with the window played at r) and of the shared parts shared_r(i)."""
    d, b = 3, 2
    space = make_space(b, seed=4)
    m = prior.combine(
        [make_model(5, b, d, True, space, seed=21, scale=1.5), make_model(4, b, d, False, space, seed=22, scale=1.5)],
        ["a", "b"],
    )
    segs = segs_of([5, 4], [True, False])
    rates, alpha = (0.8, 1.0, 1.25), 1.5
    mean, eig, dirs = np.asarray(m.mean), np.asarray(space.eigvals), np.asarray(m.direction)
    rng = np.random.default_rng(23)
    past = np.stack([ref_interp(mean, 2, -(d - 1 - k) * 0.8, segs) for k in range(d - 1)])
    past = past + 0.1 * rng.normal(size=(d - 1, b))
    phi0 = mean[2] + 0.1 * rng.normal(size=b)
    v = _np_v_phi(past, phi0)
    shared = np.array(
        [
            [
                sum(maha(ref_interp(mean, i, -(d - 1 - k) * r, segs), past[k], eig) for k in range(d - 1))
                for i in range(m.F)
            ]
            for r in rates
        ]
    )
    own = np.array([-maha(mean[i], phi0, eig) + alpha * np.log((float(v @ dirs[i]) + 1) / 2) for i in range(m.F)])
    log_s = own[None, :] - shared  # (R,F)
    params = TrackerParams.defaults(alpha=alpha, noise_scale=0.0)
    prop = proposals.learnt(m, params, 0, rates=rates)
    state = TrackerState(
        particles=jnp.asarray(phi0[None]),
        log_weights=jnp.zeros(1),
        history=jnp.asarray(past),
        estimate=jnp.asarray(phi0),
        key=jax.random.key(0),
    )
    rho = 0  # the parent's rate (index) in the sticky draw

    @jax.jit
    def draws(key, state):
        """M_DRAW predictions from the one parent: with no rate kept (aux None), and with
        the parent's rate ρ kept; the initial aux."""
        state = state._replace(cache=prop.cache(state))
        parents = jnp.zeros((M_DRAW,), jnp.int32)
        free = prop.sample(key, state, parents, None, prop.prepare(state, None))
        kept = state._replace(aux={"window": jnp.asarray([2], jnp.int32), "rate": jnp.asarray([rho], jnp.int32)})
        sticky = prop.sample(key, kept, parents, None, prop.prepare(kept, None))
        return state.cache, free, sticky, prop.initial_aux(state)

    old, proposals.ACTION_SWITCH = proposals.ACTION_SWITCH, 0.0  # the match alone (read when traced)
    try:
        cache, free, sticky, aux0 = draws(jax.random.key(1), state)
    finally:
        proposals.ACTION_SWITCH = old
    return dict(
        m=m,
        segs=segs,
        rates=rates,
        phi0=phi0,
        shared=shared,
        log_s=log_s,
        prop=prop,
        state=state,
        params=params,
        cache=cache,
        free=free,
        sticky=sticky,
        aux0=aux0,
        rho=rho,
    )


M_DRAW = 20000


def _draws(rd, drawn):
    """The (rate, window) each prediction came from, counted: with noise_scale 0 a
    prediction is φ + ψ̄(i+r) − ψ̄_i, one point per (r, i)."""
    m, segs, rates, phi0 = rd["m"], rd["segs"], rd["rates"], rd["phi0"]
    mean, F = np.asarray(m.mean), m.F
    phi, ok, aux = drawn
    assert bool(jnp.all(ok)) and set(aux) == {"window", "rate"}
    ri, phi = np.asarray(aux["rate"]), np.asarray(phi)
    pred = np.array([[phi0 + ref_interp(mean, i, r, segs) - mean[i] for i in range(F)] for r in rates])  # (R,F,b)
    for r_ in range(len(rates)):
        assert (np.linalg.norm(pred[r_][:, None] - pred[r_][None], axis=-1) + np.eye(F)).min() > 1e-6
    dist = np.linalg.norm(phi[:, None, :] - pred[ri], axis=-1)  # (M,F)
    i = np.argmin(dist, axis=1)
    assert dist[np.arange(M_DRAW), i].max() < 1e-9
    # the window kept for the next frame: the frame nearest the position reached
    nearest = np.array([[ref_nearest(i_, r, segs) for i_ in range(F)] for r in rates])
    np.testing.assert_array_equal(np.asarray(aux["window"]), nearest[ri, i])
    counts = np.zeros((len(rates), F))
    np.add.at(counts, (ri, i), 1)
    return counts


def _assert_frequencies(counts, p):
    M = counts.sum()
    freq = counts / M
    se = np.sqrt(p * (1 - p) / M)
    assert np.abs(freq - p).max() < 0.02, (np.round(freq, 3), np.round(p, 3))
    assert np.all(np.abs(freq - p) <= 5 * se + 1e-3), (np.round(freq, 3), np.round(p, 3))
    chi2 = np.sum((counts - M * p) ** 2 / (M * p))
    assert chi2 < 3 * p.size, chi2  # mean p.size − 1 under the null


def test_rate_and_window_are_drawn_jointly_from_eq_5_4(rate_draw):
    """No rate kept yet (state.aux None): (r, i) ∝ s_{r,i} over every rate and window."""
    rd = rate_draw
    log_s = rd["log_s"]
    p = np.exp(log_s - log_s.max())
    p /= p.sum()
    # the draw is informative: the rate matters, and not the same way for every window
    pr_given_i = p / p.sum(axis=0, keepdims=True)
    assert np.ptp(pr_given_i, axis=0).max() > 0.3 and p.max() < 0.3 and p.sum(axis=1).max() > 0.45
    cache = rd["cache"]
    np.testing.assert_allclose(cache["per_rate"], rd["shared"], rtol=1e-12)
    np.testing.assert_allclose(cache["shared"], -np.log(np.exp(-rd["shared"]).sum(0)), rtol=1e-12)
    _assert_frequencies(_draws(rd, rd["free"]), p)


def test_rate_draw_with_the_parents_rate_is_sticky(rate_draw):
    """With a parent's rate ρ kept (aux["rate"]): i from the rate-marginal Σ_r s_{r,i},
    then r | i, ρ ∝ exp(−shared_r(i)) · ((1−ε)[r = ρ] + ε/R), ε = RATE_SWITCH."""
    rd = rate_draw
    aux0 = rd["aux0"]
    assert set(aux0) == {"window", "rate"}
    np.testing.assert_array_equal(aux0["rate"], [1])  # the index of rate 1.0
    np.testing.assert_array_equal(aux0["window"], [-1])
    R, eps, rho = len(rd["rates"]), proposals.RATE_SWITCH, rd["rho"]
    log_s, shared = rd["log_s"], rd["shared"]
    p_i = np.exp(log_s - log_s.max()).sum(axis=0)
    p_i /= p_i.sum()
    prior = (1 - eps) * (np.arange(R) == rho) + eps / R
    w = np.exp(-shared) * prior[:, None]
    q = p_i[None, :] * w / w.sum(axis=0, keepdims=True)
    assert np.ptp(q.sum(axis=1)) > 0.3  # the prior shows
    _assert_frequencies(_draws(rd, rd["sticky"]), q)


def test_action_switch_moves_to_the_other_actions_best_window(rate_draw, monkeypatch):
    """A switch move (every prediction, ACTION_SWITCH = 1) goes to the other action's
    window of largest s for the parent and starts from that action's mean posture:
    φ′ = ψ̄_{i+1} with no noise."""
    rd = rate_draw
    m, st, log_s = rd["m"], rd["state"], rd["log_s"]
    monkeypatch.setattr(proposals, "ACTION_SWITCH", 1.0)
    prop = proposals.learnt(m, rd["params"], 0)  # one rate: row 1 of log_s (rate 1.0)

    @jax.jit
    def draw(key, st):
        st = st._replace(cache=prop.cache(st), aux={"window": jnp.asarray([2], jnp.int32)})  # parent in action a
        return prop.sample(key, st, jnp.zeros((64,), jnp.int32), None, prop.prepare(st, None))

    phi, ok, aux = draw(jax.random.key(3), st)
    # the parent sits near ψ̄_2 of action a (frames 0-4): every move goes to action b (5-8)
    best = 5 + int(np.argmax(log_s[1, 5:]))
    nxt = min(best + 1, 8)  # b is not cyclic
    np.testing.assert_array_equal(np.asarray(aux["window"]), nxt)
    np.testing.assert_allclose(np.asarray(phi), np.broadcast_to(np.asarray(m.mean)[nxt], phi.shape), atol=1e-12)
    assert bool(jnp.all(ok))


def test_switch_windows_search_only_the_switching_rows(pair, monkeypatch):
    """`switch_windows` against a NumPy argmax over the parent's row restricted to the
    new action's frames; predictions that do not switch keep their window; beyond the
    static cap K the extra switches are dropped (never a wrong window)."""
    _, _, m, _ = pair  # frames 0-6: walk, 7-11: reach
    rng = np.random.default_rng(5)
    N, FP, M = 6, 16, 40
    w = rng.uniform(size=(N, FP))
    w[:, m.F :] = 0.0  # the table's padding
    parents = rng.integers(0, N, size=M)
    sw = rng.uniform(size=M) < 0.7
    new_a = rng.integers(0, 2, size=M)
    i0 = rng.integers(0, m.F, size=M)
    action = np.r_[np.zeros(7, int), np.ones(5, int)]

    def ref(sw_):
        out = i0.copy()
        for j in np.where(sw_)[0]:
            cols = np.where(action == new_a[j])[0]
            out[j] = cols[np.argmax(w[parents[j], cols])]
        return out

    fn = jax.jit(lambda *a: proposals.switch_windows(m, *a))
    args = [jnp.asarray(a) for a in (w, parents, sw, new_a, i0.astype(np.int32))]
    monkeypatch.setattr(proposals, "ACTION_SWITCH", 1.0)  # K = M: every switch kept
    i, kept = fn(*args)
    np.testing.assert_array_equal(np.asarray(kept), sw)
    np.testing.assert_array_equal(np.asarray(i), ref(sw))
    monkeypatch.setattr(proposals, "ACTION_SWITCH", 0.0)  # K = 16: the first 16 switch
    i, kept = jax.jit(lambda *a: proposals.switch_windows(m, *a))(*args)
    first = sw & (np.cumsum(sw) <= 16)
    assert sw.sum() > 16
    np.testing.assert_array_equal(np.asarray(kept), first)
    np.testing.assert_array_equal(np.asarray(i), ref(first))


def test_one_rate_is_the_thesis_proposal_draw_for_draw(rate_draw):
    rd = rate_draw
    m, st = rd["m"], rd["state"]
    params = rd["params"]._replace(noise_scale=jnp.asarray(0.4))
    rng = np.random.default_rng(29)
    st = st._replace(
        particles=jnp.asarray(rd["phi0"][None] + 0.05 * rng.normal(size=(6, 2))), log_weights=jnp.zeros(6), cache=None
    )
    parents = jnp.asarray([0, 1, 2, 3, 4, 5, 0, 1])
    props = (proposals.learnt(m, params, 2), proposals.learnt(m, params, 2, rates=(1.0,)))

    @jax.jit
    def run(key, st):
        outs = []
        for pr in props:
            s_ = st._replace(cache=pr.cache(st))
            s_ = s_._replace(aux=pr.initial_aux(s_))
            outs.append(pr.sample(key, s_, parents, None, pr.prepare(s_, None)))
        return outs

    outs = run(jax.random.key(5), st)
    for o in outs[1:]:
        np.testing.assert_array_equal(o[0], outs[0][0])
        np.testing.assert_array_equal(o[1], outs[0][1])
        assert set(o[2]) == {"window"}
        np.testing.assert_array_equal(o[2]["window"], outs[0][2]["window"])
    # the thesis's posture filter (eq. 5.7 on 2 dims) at the window kept, by hand
    mean, sigma = np.asarray(m.mean), np.asarray(m.sigma)
    phi, ok, aux = (np.asarray(a) for a in (outs[0][0], outs[0][1], outs[0][2]["window"]))
    want = np.all(np.abs(phi[:, :2] - mean[aux, :2]) < float(params.k) * sigma[aux, :2], axis=-1)
    np.testing.assert_array_equal(ok, want)
