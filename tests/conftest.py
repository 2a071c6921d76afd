"""Shared fixtures.  Tests run JAX in float64 so kernels can be compared exactly with
their NumPy references; the library itself keeps whatever dtype it is given."""

import atexit
import os
import shutil
import tempfile

# One XLA compilation cache for the whole session, shared with the CLI subprocesses the
# tests start (they inherit the environment): most of the suite's time is compiling the
# same tracker programs again in fresh processes.  Fresh per session, so a local run
# costs what a clean CI clone costs; JAX_COMPILATION_CACHE_DIR set by hand is kept.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="aspace-jax-tests-xla-")
    atexit.register(shutil.rmtree, _cache, True)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
# The tests compile XLA's CPU code the quick way: optimisation level 0, and the older
# fusion emitters (elemental IR) instead of the default MLIR ones.  Most of the suite's
# time is compiling, while its programs run small inputs: level 0 halves a tracker
# program's compilation, and the older emitters take another 60 % off (bench_compile).
# Results move only in the last bits, within every test's tolerance; the checks of
# bit-for-bit equality across devices and processes run their subprocesses with the
# package's own emitters (tests/tracker/test_sharding.py).  XLA_FLAGS given by
# hand win, flag by flag.
_CODEGEN = {"--xla_backend_optimization_level": "0", "--xla_cpu_use_fusion_emitters": "false"}
for _flag, _value in _CODEGEN.items():
    if _flag + "=" not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" {_flag}={_value}").strip()
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "-1")
# (jax reads these three at import, below)

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)

from aspace_jax.datasets.catalogued import data_dir  # noqa: E402


@pytest.fixture(scope="session")
def data_root():
    """The real CMU data folder.  Missing data is a failure in CI, a skip elsewhere."""
    root = data_dir(required=False)
    if root is None:
        if os.environ.get("CI"):
            pytest.fail("CMU data folder not found (../shared/data or $ASPACE_DATA) in CI")
        pytest.skip("CMU data folder not found")
    return root
