"""The action model's file (`model_file`): a round trip keeps every field, and a file of
another kind, version or shape is refused naming the file and the field."""

import numpy as np
import pytest

from aspace_jax.prior import action_model as am
from aspace_jax.prior import model_file
from tests.prior.helpers import make_space, performances


def test_save_load_round_trip(tmp_path):
    m = am.learn(performances(), make_space(4), d=5)
    path = tmp_path / "walk.npz"
    model_file.save(m, path)
    m2 = model_file.load(path)
    for name in am.ActionModel._fields:
        if name != "space":
            a, b_ = getattr(m, name), getattr(m2, name)
            assert (a is None) == (b_ is None), name  # learn() knows no body: lengths and fps stay None
            if a is not None:
                np.testing.assert_array_equal(a, b_)
    for a, b_ in zip(m.space, m2.space):
        np.testing.assert_array_equal(a, b_)
    assert bool(m2.cyclic) and int(m2.d) == 5


def test_load_foreign_and_mismatched(tmp_path):
    m = am.learn(performances(), make_space(4), d=5)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, kind=np.array("aspace"), format_version=np.array(1))
    with pytest.raises(ValueError, match=r"foreign\.npz.*'kind'"):
        model_file.load(foreign)
    arrays = {k: np.asarray(v) for k, v in m._asdict().items() if k != "space" and v is not None}
    space = {"space_" + k: np.asarray(v) for k, v in m.space._asdict().items()}
    bad = tmp_path / "bad_sigma.npz"
    np.savez(
        bad,
        kind=np.array("action_model"),
        format_version=np.array(1),
        **{**arrays, "sigma": arrays["sigma"][:-1]},
        **space,
    )
    with pytest.raises(ValueError, match=r"bad_sigma\.npz.*'sigma'"):
        model_file.load(bad)
    missing = tmp_path / "missing.npz"
    np.savez(
        missing,
        kind=np.array("action_model"),
        format_version=np.array(1),
        **{k: v for k, v in arrays.items() if k != "noise_chol"},
        **space,
    )
    with pytest.raises(ValueError, match=r"missing\.npz.*'noise_chol'"):
        model_file.load(missing)
    nospace = tmp_path / "nospace.npz"
    np.savez(nospace, kind=np.array("action_model"), format_version=np.array(1), **arrays)
    with pytest.raises(ValueError, match=r"nospace\.npz.*space_mean"):
        model_file.load(nospace)
    version = tmp_path / "version.npz"
    np.savez(version, kind=np.array("action_model"), format_version=np.array(99), **arrays, **space)
    with pytest.raises(ValueError, match=r"version\.npz.*'format_version'"):
        model_file.load(version)
