"""Which ASF goes with an AMC (`asf_paths`): CMU's subject rule, HDM05's longer names
found by the longest name prefix, the error listing what was tried, the warning about
another subject's skeleton; `aspace-jax info` on the HDM05 files."""

import json
import re

import numpy as np
import pytest

from aspace_jax import cli
from aspace_jax.io import mocap
from aspace_jax.io.mocap import asf_paths
from tests.test_fuzz import synthetic_amc, synthetic_asf


def _touch(folder, *names):
    for n in names:
        (folder / n).write_text("")


def test_subject_rule_first(tmp_path):
    """CMU: 16_15.amc goes with 16.asf, even beside a longer 16_15.asf."""
    _touch(tmp_path, "16.asf", "16_15.asf", "1.asf")
    assert asf_paths.skeleton_path(tmp_path / "16_15.amc") == tmp_path / "16.asf"


@pytest.mark.parametrize(
    "amc, present, want",
    [
        # HDM05: the subject rule gives HDM.asf; HDM_b and HDM_bk do not begin the name up to a separator
        ("HDM_bd_jogLeftCircle4StepsRstart_001_120.amc", ["HDM_b.asf", "HDM_bd.asf", "HDM_bk.asf"], "HDM_bd.asf"),
        ("HDM_dg_06-03_03_120.amc", ["HDM_dg.asf", "HDM_dg_06-03.asf", "HDM_mm.asf"], "HDM_dg_06-03.asf"),
        ("walk_07-2.amc", ["w.asf", "walk_07.asf"], "walk_07.asf"),  # '-' ends a prefix too
        ("HDM_bd.amc", ["HDM_b.asf", "HDM_bd.asf"], "HDM_bd.asf"),  # the whole name is a prefix
    ],
)
def test_longest_name_prefix(tmp_path, amc, present, want):
    _touch(tmp_path, *present)
    assert asf_paths.skeleton_path(tmp_path / amc) == tmp_path / want


def test_nothing_fits_lists_what_was_tried(tmp_path):
    _touch(tmp_path, "HDM_bk.asf", "HDM_mm.asf", "16.asf")
    amc = tmp_path / "HDM_bd_jog_001_120.amc"
    with pytest.raises(FileNotFoundError) as e:
        asf_paths.skeleton_path(amc)
    msg = str(e.value)
    assert msg.startswith(f"{amc}: skeleton not found: tried {tmp_path / 'HDM.asf'} (the subject")
    assert "(16.asf, HDM_bk.asf, HDM_mm.asf)" in msg and msg.endswith("pass skeleton=FILE.asf")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match=re.escape("whose name begins '77_01' (there are none)")):
        asf_paths.skeleton_path(empty / "77_01.amc")


def _bk_asf():
    """`synthetic_asf` with a longer left femur (7 -> 9 units): another performer."""
    text = synthetic_asf()
    i = text.index("name lfemur")
    return text[:i] + text[i:].replace("length 7.0", "length 9.0", 1)


def test_the_prefix_skeleton_is_loaded(tmp_path, capsys):
    """HDM05's layout end to end: the AMC loads with HDM_bd.asf (the joints of naming it
    explicitly, not those of HDM_bk.asf); with neither skeleton there, `info` says what
    it tried and names --skeleton."""
    (tmp_path / "HDM_bd.asf").write_text(synthetic_asf())
    (tmp_path / "HDM_bk.asf").write_text(_bk_asf())
    amc = tmp_path / "HDM_bd_walk_001_120.amc"
    amc.write_text(synthetic_amc(frames=4))
    got = mocap.load_world(amc, trim=False).joints
    np.testing.assert_array_equal(got, mocap.load_world(amc, tmp_path / "HDM_bd.asf", trim=False).joints)
    other = mocap.load_world(amc, tmp_path / "HDM_bk.asf", trim=False).joints
    assert np.abs(other - got).max() > 0.05  # 2 units of femur: 0.11 m
    lone = tmp_path / "lone"
    lone.mkdir()
    (lone / amc.name).write_text(synthetic_amc(frames=4))
    capsys.readouterr()
    assert cli.main(["info", str(lone / amc.name)]) == 2
    err = capsys.readouterr().err
    assert "skeleton not found: tried" in err and err.strip().endswith("pass --skeleton FILE.asf"), err


def test_subject_mismatch(tmp_path):
    _touch(tmp_path, "HDM_bd.asf")
    assert asf_paths.subject_mismatch(tmp_path / "16_01.amc", tmp_path / "16.asf") is None
    assert asf_paths.subject_mismatch(tmp_path / "walk.amc", tmp_path / "16.asf") is None  # no subject in the name
    assert asf_paths.subject_mismatch(tmp_path / "16_01.bvh", tmp_path / "02.asf") is None  # only AMC files
    assert asf_paths.subject_mismatch(tmp_path / "HDM_bd_jog_001.amc", tmp_path / "HDM_bd.asf") is None
    msg = asf_paths.subject_mismatch(tmp_path / "02_01.amc", tmp_path / "16.asf")
    assert "skeleton of subject '16'" in msg and "02_01.amc is a motion of subject '02'" in msg
    # the motion's subject is that of the skeleton found beside it
    msg = asf_paths.subject_mismatch(tmp_path / "HDM_bd_jog_001.amc", tmp_path / "HDM_bk.asf")
    assert "skeleton of subject 'HDM_bk'" in msg and "a motion of subject 'HDM_bd'" in msg


@pytest.mark.realdata
def test_info_on_every_hdm05_amc(data_root, capsys):
    """`aspace-jax info` on each HDM05 AMC finds its HDM_<actor>.asf: 15 joints; thigh and
    shank 0.3-0.55 m, left and right within 5 %."""
    files = sorted((data_root / "other" / "hdm05").glob("*.amc"))
    assert len(files) == 9
    capsys.readouterr()
    assert cli.main(["info", *map(str, files), "--json"]) == 0
    summaries = json.loads(capsys.readouterr().out.strip().split("\n")[-1])["files"]
    for path, s in zip(files, summaries):
        assert len(s["joints_found"]) == 15 and s["joints_missing"] == [], path
        L = s["limb_lengths_mm"]
        for limb in ("thigh", "leg"):
            left, right = L[f"l_{limb}"], L[f"r_{limb}"]
            assert 300 < left < 550 and 300 < right < 550, (path, limb, left, right)
            assert abs(left - right) < 0.05 * max(left, right), (path, limb, left, right)
