"""Frame indices inside an action (`frame_index`): successor and predecessor of a model
of one action, cyclic and not (models of several actions: tests/test_actions.py)."""

import jax.numpy as jnp

from aspace_jax.prior import action_model as am
from aspace_jax.prior import frame_index
from tests.prior.helpers import make_space, performances


def test_successor_predecessor():
    X = performances(F=10)
    mc = am.learn(X, make_space(4), d=3, cyclic=True)
    mn = am.learn(X, make_space(4), d=3, cyclic=False)
    i = jnp.arange(10)
    assert list(frame_index.successor(mc, i)) == [1, 2, 3, 4, 5, 6, 7, 8, 9, 0]
    assert list(frame_index.successor(mn, i)) == [1, 2, 3, 4, 5, 6, 7, 8, 9, 9]
    assert list(frame_index.predecessor(mc, i)) == [9, 0, 1, 2, 3, 4, 5, 6, 7, 8]
    assert list(frame_index.predecessor(mn, i)) == [0, 0, 1, 2, 3, 4, 5, 6, 7, 8]
