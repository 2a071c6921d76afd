"""The suite's own scheduling (tests/conftest.py): the longest test files go first."""

from pathlib import Path
from types import SimpleNamespace

from tests import conftest

REPO = Path(__file__).resolve().parents[1]


def test_longest_first_names_test_files_once():
    # a renamed or moved file would silently fall back to the end of the queue
    assert len(set(conftest.LONGEST_FIRST)) == len(conftest.LONGEST_FIRST)
    for f in conftest.LONGEST_FIRST:
        assert (REPO / f).is_file(), f


def test_collection_puts_the_longest_files_first_and_keeps_each_files_order():
    first, second = conftest.LONGEST_FIRST[:2]
    ids = ["tests/a.py::t1", f"{second}::t1", "tests/b.py::t1", f"{first}::t1", f"{second}::t2", "tests/a.py::t2"]
    items = [SimpleNamespace(nodeid=i) for i in ids]
    conftest.pytest_collection_modifyitems(None, None, items)
    assert [i.nodeid for i in items] == [
        f"{first}::t1",
        f"{second}::t1",
        f"{second}::t2",
        "tests/a.py::t1",
        "tests/b.py::t1",
        "tests/a.py::t2",
    ]
