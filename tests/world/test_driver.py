"""`world.driver` on models of several actions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax.core import camera
from aspace_jax.prior import action_model as am
from aspace_jax.world import driver as world
from tests.helpers import two_actions


@pytest.fixture(scope="module")
def pair():
    """A cyclic action (F=7) and a non-cyclic one (F=5) in one aSpace, and their model
    (`helpers.two_actions`)."""
    return two_actions()


def test_keypoint_tracking_refuses_a_model_of_several_actions(pair):
    """The world tracker's start search scans one action's phases: a combined model is
    refused by name, before any work, and one of its actions is accepted by `select`."""
    m = pair[2]._replace(lengths=jnp.full((12,), 0.3), fps=jnp.asarray(120.0))
    pts = np.zeros((5, 15, 2))
    with pytest.raises(ValueError, match=r"one action.*\['walk', 'reach'\].*select"):
        world.track(jax.random.key(0), m, pts, np.ones((5, 15)), camera.default_camera(1280, 720), 30.0)
    assert am.select(m, "reach").segments is None
