"""`dynamics` at playback rates and in models of several actions (an action moves only
in its own directions), against a plain NumPy reference (`tests/reference/actions_ref.py`,
which never calls the function it checks)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax import prior
from aspace_jax.tracker import (
    dynamics,
)
from tests.helpers import B, two_actions
from tests.reference.actions_ref import ref_interp, ref_offset


@pytest.fixture(scope="module")
def pair():
    """A cyclic action (F=7) and a non-cyclic one (F=5) in one aSpace, and their model
    (`helpers.two_actions`)."""
    return two_actions()


# ----------------------------------------------------------------------------- dynamics


def test_propagate_rate_matches_reference(pair):
    walk, reach, m, segs = pair
    rng = np.random.default_rng(11)
    M = 40
    mean, chol = np.asarray(m.mean), np.asarray(m.noise_chol)
    i = rng.integers(0, 12, size=M)
    i[:4] = [6, 11, 10, 0]  # the last frames: wrap (cyclic) and clamp (not cyclic)
    rate = rng.uniform(0.4, 2.5, size=M)
    phi = mean[i] + 0.1 * rng.normal(size=(M, B))
    z = rng.normal(size=(M, B))
    # rate 1 from every frame, against the thesis's step ψ̄_{i+1} − ψ̄_i (`successor`)
    phi1 = mean + 0.1 * rng.normal(size=(12, B))
    z1 = rng.normal(size=(12, B))

    @jax.jit
    def prop(m, phi, i, rate, z, phi1, z1):
        new, pos = dynamics.propagate_rate(m, phi, i, rate, z, 0.7)
        one = dynamics.propagate_rate(m, phi1, jnp.arange(12), jnp.ones(12), z1, 0.7)
        old = dynamics.propagate(m, phi1, jnp.arange(12), z1, 0.7)
        return new, prior.at_position(m.mean, *pos), one, old

    new, at, one, old = jax.tree_util.tree_map(np.asarray, prop(m, *map(jnp.asarray, (phi, i, rate, z, phi1, z1))))
    for n in range(M):
        target = ref_interp(mean, i[n], rate[n], segs)
        L = ref_interp(chol, i[n], rate[n], segs)
        want = phi[n] + (target - mean[i[n]]) + 0.7 * math.sqrt(rate[n]) * (L @ z[n])
        np.testing.assert_allclose(new[n], want, rtol=0, atol=1e-12, err_msg=f"n={n}")
    np.testing.assert_allclose(at, np.stack([ref_interp(mean, a, r, segs) for a, r in zip(i, rate)]), atol=1e-12)
    new1, (j0, _, jw) = one
    np.testing.assert_array_equal(new1, old[0])
    np.testing.assert_array_equal(j0, old[1])
    np.testing.assert_array_equal(jw, 0.0)


def test_an_action_moves_only_in_its_own_directions(pair):
    """Segments.dims: the walk (dims 1) moves in the first direction only and follows
    ψ̄ in the others; the reach (dims 3) moves in all.  By hand: eq. 5.6 (and its
    playback-rate form) in the free directions, ψ̄ at the position reached elsewhere."""
    walk, reach, _, segs = pair
    m = prior.combine([walk, reach], ["walk", "reach"], dims=[1, 3])
    rng = np.random.default_rng(12)
    M = 40
    mean, chol = np.asarray(m.mean), np.asarray(m.noise_chol)
    i = rng.integers(0, 12, size=M)
    i[:4] = [6, 11, 10, 0]
    rate = rng.uniform(0.4, 2.5, size=M)
    phi = mean[i] + 0.3 * rng.normal(size=(M, B))
    z = rng.normal(size=(M, B))
    new, _ = jax.jit(dynamics.propagate_rate)(m, *map(jnp.asarray, (phi, i, rate, z)), 0.7)
    one, nxt = jax.jit(dynamics.propagate)(m, *map(jnp.asarray, (phi, i, z)), 0.7)
    new, one, nxt = np.asarray(new), np.asarray(one), np.asarray(nxt)
    for n in range(M):
        free = 1 if i[n] < 7 else 3
        target = ref_interp(mean, i[n], rate[n], segs)
        L = ref_interp(chol, i[n], rate[n], segs)
        want = phi[n] + (target - mean[i[n]]) + 0.7 * math.sqrt(rate[n]) * (L @ z[n])
        want[free:] = target[free:]
        np.testing.assert_allclose(new[n], want, rtol=0, atol=1e-12, err_msg=f"n={n}")
        j = ref_offset(i[n], 1, segs)
        want = phi[n] + mean[j] - mean[i[n]] + 0.7 * (chol[j] @ z[n])
        want[free:] = mean[j, free:]
        np.testing.assert_allclose(one[n], want, rtol=0, atol=1e-12, err_msg=f"n={n}")
        assert nxt[n] == j
    # the walk's fixed directions really are fixed: without dims they move
    plain, _ = dynamics.propagate(pair[2], jnp.asarray(phi), jnp.asarray(i), jnp.asarray(z), 0.7)
    walkers = i < 7
    assert np.abs(np.asarray(plain)[walkers, 1:] - one[walkers, 1:]).min() > 1e-6
