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
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "-1")
# (jax reads these three at import, below)

import jax  # noqa: E402
import pytest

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


# ----------------------------------------------------------------------------- scheduling

#: the test files that take longest (worker-seconds of a 2-worker `make test`), longest
#: first.  `make test` gives each worker whole files (--dist loadfile) as it asks for
#: work, in collection order; by default xdist orders files by their number of tests,
#: which put the longest files last, so one worker ran alone for the last minutes.
#: Longest first, with the many short files filling in at the end, keeps both busy.
LONGEST_FIRST = (
    "tests/world/test_world.py",
    "tests/tracker/test_sharding.py",
    "tests/cli/test_cli.py",
    "tests/experiments/test_actions_experiment.py",
    "tests/tracker/test_tracker.py",
    "tests/experiments/test_experiments.py",
    "tests/tracker/test_tracker_parts.py",
    "tests/tracker/test_person.py",
    "tests/tracker/test_differentiable.py",
    "tests/tracker/test_filter.py",
    "tests/io/test_detect.py",
    "tests/prior/test_sync.py",
    "tests/test_missing_joints.py",
    "tests/experiments/test_keypoint_experiment.py",
    "tests/tuning/test_learn.py",
    "tests/cli/test_recognise_cli.py",
    "tests/tuning/test_calibration.py",
    "tests/evaluation/test_misfit.py",
    "tests/evaluation/test_gait_id.py",
)


def pytest_configure(config):
    # keep the collection order below (xdist's reordering by test count undoes it)
    if hasattr(config.option, "loadscopereorder"):
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(session, config, items):
    """Files of `LONGEST_FIRST` first, in its order; every other file after them in
    collection order (a stable sort: the tests of a file keep their order)."""
    rank = {f: i for i, f in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda it: rank.get(it.nodeid.split("::")[0], len(rank)))
