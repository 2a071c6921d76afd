"""Shared fixtures.  Tests run JAX in float64 so kernels can be compared exactly with
their NumPy references; the library itself keeps whatever dtype it is given."""

import os

import jax
import pytest

jax.config.update("jax_enable_x64", True)

from aspace_jax.datasets import data_dir  # noqa: E402


@pytest.fixture(scope="session")
def data_root():
    """The real CMU data folder.  Missing data is a failure in CI, a skip elsewhere."""
    root = data_dir(required=False)
    if root is None:
        if os.environ.get("CI"):
            pytest.fail("CMU data folder not found (../shared/data or $ASPACE_DATA) in CI")
        pytest.skip("CMU data folder not found")
    return root
