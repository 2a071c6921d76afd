"""`posture_filter` (eq. 5.7) at a position between frames and in models of several
actions, against a plain NumPy reference (`tests/reference/actions_ref.py`, which never
calls the function it checks)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax import prior
from aspace_jax.tracker import (
    posture_filter,
)
from tests.helpers import B, two_actions
from tests.reference.actions_ref import ref_interp, ref_offset


@pytest.fixture(scope="module")
def pair():
    """A cyclic action (F=7) and a non-cyclic one (F=5) in one aSpace, and their model
    (`helpers.two_actions`)."""
    return two_actions()


def test_the_posture_filter_skips_the_directions_an_action_does_not_move_in(pair):
    walk, reach, _, segs = pair
    # σ = 0 in the walk's fixed directions: checked, every walk prediction would be rejected
    sig = np.asarray(walk.sigma).copy()
    sig[:, 1:] = 0.0
    m = prior.combine([walk._replace(sigma=jnp.asarray(sig)), reach], ["walk", "reach"], dims=[1, 3])
    rng = np.random.default_rng(14)
    M = 300
    mean, sigma = np.asarray(m.mean), np.asarray(m.sigma)
    i = rng.integers(0, 12, size=M)
    rate = rng.uniform(0.5, 2.0, size=M)
    k = 1.5

    @jax.jit
    def both(m, phi_rate, phi_one, i, rate):
        pos = prior.fractional_frames(m, i, rate)
        nxt = prior.successor(m, i)
        return posture_filter.accept_at(m, phi_rate, pos, k, 3), posture_filter.accept(m, phi_one, nxt, k, 3)

    mu = np.stack([ref_interp(mean, a, r, segs) for a, r in zip(i, rate)])
    sd = np.stack([ref_interp(sigma, a, r, segs) for a, r in zip(i, rate)])
    nx = np.array([ref_offset(a, 1, segs) for a in i])
    phi_rate = mu + 1.2 * np.maximum(sd, 0.3) * rng.normal(size=(M, B))
    phi_one = mean[nx] + 1.2 * np.maximum(sigma[nx], 0.3) * rng.normal(size=(M, B))
    got_rate, got_one = map(np.asarray, both(m, *map(jnp.asarray, (phi_rate, phi_one, i, rate))))
    for got, phi, mu_, sd_ in ((got_rate, phi_rate, mu, sd), (got_one, phi_one, mean[nx], sigma[nx])):
        inside = np.abs(phi - mu_) < k * sd_
        want = np.where(i < 7, inside[:, 0], inside.all(axis=-1))
        np.testing.assert_array_equal(got, want)
        assert 0 < want[i < 7].sum() < (i < 7).sum() and 0 < want[i >= 7].sum()


def test_accept_at_matches_reference(pair):
    walk, reach, m, segs = pair
    rng = np.random.default_rng(13)
    M = 300
    mean, sigma = np.asarray(m.mean), np.asarray(m.sigma)
    i = rng.integers(0, 12, size=M)
    rate = rng.uniform(0.5, 2.0, size=M)
    mu = np.stack([ref_interp(mean, a, r, segs) for a, r in zip(i, rate)])
    sd = np.stack([ref_interp(sigma, a, r, segs) for a, r in zip(i, rate)])
    phi = mu + 1.2 * sd * rng.normal(size=(M, B))
    phi[0] = np.nan
    k = 1.5

    @jax.jit
    def accept(m, phi, i, rate):
        pos = prior.fractional_frames(m, i, rate)
        return {bf: posture_filter.accept_at(m, phi, pos, k, bf) for bf in (0, 1, 2, 3)}

    got = jax.tree_util.tree_map(np.asarray, accept(m, jnp.asarray(phi), jnp.asarray(i), jnp.asarray(rate)))
    for b_filt in (1, 2, 3):
        with np.errstate(invalid="ignore"):
            want = np.all(np.abs(phi[:, :b_filt] - mu[:, :b_filt]) < k * sd[:, :b_filt], axis=-1)
        np.testing.assert_array_equal(got[b_filt], want, err_msg=f"b_filt={b_filt}")
        assert 0 < want.sum() < M and not got[b_filt][0]  # both outcomes, and NaN rejected
    assert got[0].all()


def test_nearest_inside_moves_only_what_eq_5_7_rejects(pair):
    """`nearest_inside` (the fallback of a slot the redraws could not fill): each checked
    coordinate outside ψ̄ ± kσ moves onto the band, a few ulps inside so that eq. 5.7
    accepts it; an accepted prediction, the walk's unchecked directions and the
    directions past b_filt are untouched; NaN stays NaN (and rejected)."""
    walk, reach, _, segs = pair
    m = prior.combine([walk, reach], ["walk", "reach"], dims=[1, 3])
    rng = np.random.default_rng(15)
    M, k = 400, 1.5
    mean, sigma = np.asarray(m.mean), np.asarray(m.sigma)
    i = rng.integers(0, 12, size=M)
    nx = np.array([ref_offset(a, 1, segs) for a in i])
    phi = mean[nx] + 2.0 * sigma[nx] * rng.normal(size=(M, B))
    phi[0] = np.nan
    got = np.asarray(
        jax.jit(posture_filter.nearest_inside, static_argnums=4)(m, jnp.asarray(phi), jnp.asarray(nx), k, 3)
    )
    eps = np.finfo(float).eps
    want = phi.copy()
    for n in range(M):
        checked = 1 if nx[n] < 7 else 3  # the walk moves in its first direction only
        for j in range(checked):
            width = k * sigma[nx[n], j]
            half = max(width - 8 * eps * (abs(mean[nx[n], j]) + width), 0.0)
            want[n, j] = min(max(phi[n, j], mean[nx[n], j] - half), mean[nx[n], j] + half)
    np.testing.assert_array_equal(got, want)
    accepted = np.asarray(posture_filter.accept(m, jnp.asarray(phi), jnp.asarray(nx), k, 3))
    now = np.asarray(posture_filter.accept(m, jnp.asarray(got), jnp.asarray(nx), k, 3))
    assert now[1:].all() and not now[0] and 0.2 < accepted.mean() < 0.9
    np.testing.assert_array_equal(got[accepted], phi[accepted])
    assert np.isnan(got[0]).all()
    np.testing.assert_array_equal(got[:, 3:], phi[:, 3:])
    moved = np.any(got[1:] != phi[1:], axis=1)
    assert moved.sum() == (~accepted[1:]).sum()
