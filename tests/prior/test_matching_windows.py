"""`matching`'s windows over the frames of several actions and at playback rates,
against a plain NumPy reference (`tests/reference/actions_ref.py`, which never calls
the function it checks).

Each test runs the code under test in one jitted function: op-by-op dispatch
compiles every primitive and is several times slower here than one compilation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax.prior import matching
from tests.helpers import DWIN, B, two_actions
from tests.reference.actions_ref import maha, ref_interp, ref_offset


@pytest.fixture(scope="module")
def pair():
    """A cyclic action (F=7) and a non-cyclic one (F=5) in one aSpace, and their model
    (`helpers.two_actions`)."""
    return two_actions()


# ----------------------------------------------------------------------------- windows

DS = (1, 3, 4, 6, 9)
RATES = (0.6, 1.0, 1.5)


def test_window_indices_and_terms_match_reference(pair):
    walk, reach, m, segs = pair
    rng = np.random.default_rng(5)
    eig, mean = np.asarray(m.space.eigvals), np.asarray(m.mean)
    past = rng.normal(size=(DWIN - 1, B))

    @jax.jit
    def windows(m, walk, reach, past):
        return dict(
            idx={d: matching.window_indices(m, d) for d in DS},
            walk=matching.window_indices(walk, 3),
            reach=matching.window_indices(reach, 3),
            terms=matching.window_terms(m, past),
            rated={r: matching.window_terms(m, past, r) for r in RATES},
        )

    got = jax.tree_util.tree_map(np.asarray, windows(m, walk, reach, jnp.asarray(past)))
    for d in DS:
        want = np.array([[ref_offset(i, k - (d - 1), segs) for k in range(d)] for i in range(12)])
        np.testing.assert_array_equal(got["idx"][d], want, err_msg=f"d={d}")
    # a model of one action: wrapped / clamped over its own F
    np.testing.assert_array_equal(got["walk"][:2], [[5, 6, 0], [6, 0, 1]])
    np.testing.assert_array_equal(got["reach"][:2], [[0, 0, 0], [0, 0, 1]])
    want = [
        sum(maha(mean[ref_offset(i, k - (DWIN - 1), segs)], past[k], eig) for k in range(DWIN - 1)) for i in range(12)
    ]
    np.testing.assert_allclose(got["terms"], want, rtol=1e-12, atol=1e-12)
    for rate in RATES:
        want = [
            sum(maha(ref_interp(mean, i, -(DWIN - 1 - k) * rate, segs), past[k], eig) for k in range(DWIN - 1))
            for i in range(12)
        ]
        np.testing.assert_allclose(got["rated"][rate], want, rtol=1e-12, atol=1e-12, err_msg=f"rate={rate}")
