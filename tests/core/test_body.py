import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax.core import body
from aspace_jax.datasets import synthetic
from tests.reference import body_ref


@pytest.fixture(scope="module")
def walk():
    return synthetic.walker(seed=1, n_subjects=1, n_cycles=2)[0].joints


def test_constants_match_spec():
    assert len(body.JOINTS) == 15 and len(body.LIMBS) == 12
    assert body.LIMB_NAMES[:4] == ("hip", "torso", "shoulder", "neck")
    assert body.JOINTS[12] == "l_heel" and body.JOINTS[4] == "head"
    assert body.parse_joint_set("3") == (4, 7, 12)
    assert body.parse_joint_set("head,r_wrist") == (4, 10)
    with pytest.raises(ValueError, match="unknown joint"):
        body.parse_joint_set("head,tail")


def test_directions_match_reference(walk):
    np.testing.assert_allclose(body.directions(walk), body_ref.directions(walk), atol=1e-12)
    u = np.asarray(body.directions(walk)).reshape(-1, 12, 3)
    np.testing.assert_allclose(np.linalg.norm(u, axis=-1), 1.0, atol=1e-12)


def test_forward_matches_reference_and_inverts(walk):
    psi = np.asarray(body.directions(walk))
    L = np.asarray(body.limb_lengths(walk))
    root = walk[:, 0]
    fk = np.asarray(body.forward(psi, L, root))
    np.testing.assert_allclose(fk, body_ref.forward(psi, L, root), atol=1e-12)
    # with the exact per-frame lengths FK inverts directions exactly
    per_frame = np.linalg.norm(np.asarray(body.limb_vectors(walk)), axis=-1)
    exact = np.asarray(body.forward(psi, per_frame, root))
    np.testing.assert_allclose(exact, walk, atol=1e-10)
    # with the mean lengths the error is bounded by the length deviations along each chain
    dev = np.abs(per_frame - L)  # (T,12)
    err = np.linalg.norm(fk - walk, axis=-1)
    bound = 0.5 * dev[:, [0]] + dev[:, [1]] + dev.sum(axis=1, keepdims=True)
    assert np.all(err <= bound + 1e-12)


def test_jit_vmap_and_degenerate_limbs(walk):
    f = jax.jit(jax.vmap(body.directions))
    out = f(jnp.asarray(walk[None]))
    assert out.shape == (1, walk.shape[0], 36)
    zero = np.zeros((15, 3))
    assert np.all(np.isfinite(body.directions(zero)))
    assert np.all(np.isfinite(body.normalise_limbs(jnp.zeros(36))))
    psi = body.normalise_limbs(jnp.arange(36.0) + 1.0)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(psi).reshape(12, 3), axis=-1), 1.0)


def test_thigh_angle_left_behind_positive(walk):
    a = np.asarray(body.thigh_angle(walk))
    lk, rk = walk[:, body.L_KNEE, 0], walk[:, body.R_KNEE, 0]
    behind = lk < rk - 0.05
    assert np.all(a[behind] > 0)


def test_directions_keep_nan_and_zero_limbs_apart():
    """A NaN joint gives NaN directions for its limbs (not a zero vector that would pass
    every NaN check); a zero-length limb gives the zero vector; the other limbs are
    unaffected."""
    import numpy as np

    from aspace_jax.core import body
    from aspace_jax.datasets import synthetic

    j = np.array(synthetic.walker(seed=0, n_subjects=1, n_cycles=1, trials_per_subject=1)[0].joints[:2])
    j[0, body.HEAD] = np.nan
    j[1, body.L_HEEL] = j[1, body.L_KNEE]
    u = np.asarray(body.directions(j)).reshape(2, 12, 3)
    assert np.all(np.isnan(u[0, body.LIMB_INDEX["neck"]]))
    assert np.all(np.isfinite(np.delete(u[0], body.LIMB_INDEX["neck"], axis=0)))
    np.testing.assert_array_equal(u[1, body.LIMB_INDEX["l_leg"]], 0.0)
    assert np.all(np.isfinite(u[1]))
