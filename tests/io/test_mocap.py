"""Tests of aspace_jax.io.mocap: ASF/AMC and BVH readers against NumPy twins and hand-made
files, the performance frame, cycle segmentation, malformed input and `aspace-jax info`."""

import json
import re

import numpy as np
import pytest

from aspace_jax import cli
from aspace_jax.core import body
from aspace_jax.datasets import catalogue, synthetic
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.io import mocap
from aspace_jax.io.mocap import asf_amc, bvh
from tests.reference import bvh_ref, fk_ref

WALK = "16_15"  # a straight Table 4.2 walk


def _trial(root, tid):
    return datasets.trial_path(root, tid)


@pytest.fixture(scope="session")
def cat():
    return catalogue.load()


@pytest.fixture(scope="session")
def walks(data_root, cat):
    """{trial: (world Motion, performance-frame Motion)} of every straight CMU walk (whole
    trials: those straight only in catalogued spans are left to test_catalogue)."""
    out = {}
    for t in (t for t in cat.trials("walk", straight=True) if not cat.entries[t].spans):
        w = mocap.load_world(_trial(data_root, t))
        out[t] = (w, w._replace(joints=mocap.to_performance_frame(w.joints)))
    return out


# ---------------------------------------------------------------- ASF/AMC vs reference


@pytest.mark.realdata
@pytest.mark.parametrize("tid,frame", [("16_15", 100), ("02_01", 1), ("35_01", 200), ("10_04", 300)])
def test_amc_matches_reference_fk(data_root, tid, frame):
    path = _trial(data_root, tid)
    got = mocap.load_world(path, trim=False).joints[frame - 1]
    want = fk_ref.joints_ref(asf_amc.skeleton_path(path), path, frame)
    np.testing.assert_allclose(got, want, atol=1e-6, rtol=0)


@pytest.mark.realdata
def test_bone_lengths_are_rigid(walks):
    # bones are rigid in ASF/AMC, so limbs that are single bones keep their length exactly
    j = walks[WALK][0].joints
    n = np.linalg.norm(np.asarray(body.limb_vectors(j)), axis=-1)
    for limb in ("l_thigh", "r_thigh", "l_leg", "r_leg", "l_arm", "l_forearm"):
        k = body.LIMB_INDEX[limb]
        assert np.ptp(n[:, k]) < 1e-9


@pytest.mark.realdata
def test_root_height_and_units(data_root):
    # The README's check: ASF root heights 0.95-1.01 m with the ASF unit.
    path = _trial(data_root, WALK)
    skel = asf_amc.read_asf(asf_amc.skeleton_path(path))
    assert skel.unit == pytest.approx(0.0254 / 0.45)
    amc = asf_amc.read_amc(path, skel)
    _, _, _, root = asf_amc.bone_transforms(skel, amc)
    assert 0.9 < root[:, 1].mean() < 1.05


# ---------------------------------------------------------------- BVH


@pytest.mark.realdata
@pytest.mark.parametrize("tid", ["16_15", "35_01"])
def test_bvh_export_roundtrip(data_root, tmp_path, tid):
    amc = _trial(data_root, tid)
    frames = list(range(1, 41))
    out = tmp_path / f"{tid}.bvh"
    fk_ref.write_cgspeed_bvh(asf_amc.skeleton_path(amc), amc, out, frames)
    b = mocap.load_world(out, trim=False)
    a = mocap.load_world(amc, trim=False)
    assert b.fps == 120.0 and b.name == tid
    np.testing.assert_allclose(b.joints, a.joints[: len(frames)], atol=1e-6, rtol=0)


TINY = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT LeftUpLeg
  {
    OFFSET 1 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT LeftLeg
    {
      OFFSET 0 -4 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT LeftFoot
      {
        OFFSET 0 -4 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        End Site
        {
          OFFSET 0 0 1
        }
      }
    }
  }
  JOINT RightUpLeg
  {
    OFFSET -1 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT RightLeg
    {
      OFFSET 0 -4 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT RightFoot
      {
        OFFSET 0 -4 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        End Site
        {
          OFFSET 0 0 1
        }
      }
    }
  }
  JOINT Spine
  {
    OFFSET 0 2 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT Head
    {
      OFFSET 0 3 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 2 0
      }
    }
    JOINT LeftArm
    {
      OFFSET 2 2 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT LeftForeArm
      {
        OFFSET 3 0 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        JOINT LeftHand
        {
          OFFSET 3 0 0
          CHANNELS 3 Zrotation Xrotation Yrotation
          End Site
          {
            OFFSET 1 0 0
          }
        }
      }
    }
    JOINT RightArm
    {
      OFFSET -2 2 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT RightForeArm
      {
        OFFSET -3 0 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        JOINT RightHand
        {
          OFFSET -3 0 0
          CHANNELS 3 Zrotation Xrotation Yrotation
          End Site
          {
            OFFSET -1 0 0
          }
        }
      }
    }
  }
}
MOTION
"""
# channel columns: Hips 0-5, LeftUpLeg 6-8, LeftLeg 9-11, LeftFoot 12-14, RightUpLeg 15-17,
# RightLeg 18-20, RightFoot 21-23, Spine 24-26, Head 27-29, LeftArm 30-32, ...
N_CH = 6 + 3 * 14


def _tiny_frames(*edits):
    rows = []
    for ed in edits:
        r = [0.0] * N_CH
        r[1] = 10.0  # root height
        for col, v in ed.items():
            r[col] = v
        rows.append(" ".join(f"{v:g}" for v in r))
    return f"Frames: {len(rows)}\nFrame Time: 0.0333333\n" + "\n".join(rows) + "\n"


def _write(tmp_path, name, text, newline="\n"):
    p = tmp_path / name
    p.write_bytes(text.replace("\n", newline).encode())
    return p


def test_bvh_tiny_known_positions(tmp_path):
    p = _write(
        tmp_path,
        "tiny.bvh",
        TINY
        + _tiny_frames(
            {},  # rest pose
            {4: 90.0},  # Hips Yrotation 90°
            {7: 90.0},  # LeftUpLeg Xrotation 90°
            {30: 90.0, 31: 90.0},  # LeftArm Z=90 then X=90, intrinsic: R = Rz·Rx
        ),
    )
    m = mocap.load_world(p, scale=1.0)
    assert m.fps == 30.0 and m.joints.shape == (4, 15, 3)
    J = body.JOINT_INDEX
    rest = m.joints[0]
    np.testing.assert_allclose(rest[J["l_hip"]], [1, 10, 0], atol=1e-12)
    np.testing.assert_allclose(rest[J["pelvis"]], [0, 10, 0], atol=1e-12)
    np.testing.assert_allclose(rest[J["l_heel"]], [1, 2, 0], atol=1e-12)
    np.testing.assert_allclose(rest[J["head"]], [0, 16, 0], atol=1e-12)  # Head + half end site
    np.testing.assert_allclose(rest[J["neck"]], [0, 14, 0], atol=1e-12)
    np.testing.assert_allclose(rest[J["l_wrist"]], [8, 14, 0], atol=1e-12)
    np.testing.assert_allclose(rest[J["r_wrist"]], [-8, 14, 0], atol=1e-12)
    turned = m.joints[1]  # Ry(90°) takes +x to -z
    np.testing.assert_allclose(turned[J["l_hip"]], [0, 10, -1], atol=1e-12)
    np.testing.assert_allclose(turned[J["l_shoulder"]], [0, 14, -2], atol=1e-12)
    leg = m.joints[2]  # Rx(90°) takes -y to -z
    np.testing.assert_allclose(leg[J["l_knee"]], [1, 10, -4], atol=1e-12)
    np.testing.assert_allclose(leg[J["l_heel"]], [1, 10, -8], atol=1e-12)
    arm = m.joints[3]  # Rz(90)·Rx(90) takes +x to +y (Rx·Rz would give +z)
    np.testing.assert_allclose(arm[J["l_elbow"]], [2, 17, 0], atol=1e-12)
    np.testing.assert_allclose(arm[J["l_wrist"]], [2, 20, 0], atol=1e-12)


def test_bvh_default_scale_is_cmu_unit(tmp_path):
    p = _write(tmp_path, "tiny.bvh", TINY + _tiny_frames({}))
    m = mocap.load_world(p)
    np.testing.assert_allclose(m.joints[0, body.L_HIP], np.array([1, 10, 0]) * 0.0254 / 0.45, atol=1e-12)


def test_bvh_crlf_equals_lf(tmp_path):
    text = TINY + _tiny_frames({}, {4: 30.0, 7: 20.0})
    a = mocap.load_world(_write(tmp_path, "lf.bvh", text), scale=1.0)
    b = mocap.load_world(_write(tmp_path, "crlf.bvh", text, "\r\n"), scale=1.0)
    np.testing.assert_array_equal(a.joints, b.joints)


# position channels replace the OFFSET: the root's (100 100 100 is never read), Mid's
# (5 in the OFFSET, 7 in frame 1) and Side's Yposition alone (its X and Z from the OFFSET)
REPLACING = """HIERARCHY
ROOT Base
{
  OFFSET 100 100 100
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Mid
  {
    OFFSET 0 5 0
    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
    JOINT Tip
    {
      OFFSET 2 0 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 1 0
      }
    }
  }
  JOINT Side
  {
    OFFSET 1 1 1
    CHANNELS 2 Yposition Xrotation
    End Site
    {
      OFFSET 0 0 1
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.1
1 2 3 0 0 0 0 5 0 0 0 0 0 0 0 4 0
1 2 3 90 0 0 0 7 0 0 0 0 0 0 0 4 90
"""


def test_bvh_position_channels_replace_the_offset(tmp_path):
    """By hand (Rz(90°): (x, y, z) -> (−y, x, z)): frame 0 Base (1,2,3), Mid (1,2,3)+(0,5,0),
    Tip Mid+(2,0,0), Side t = (1,4,1); frame 1 the root turned 90° about Z and Mid's
    channel 7: Mid (1,2,3)+(−7,0,0), Tip Mid+(0,2,0), Side (1,2,3)+(−4,1,1).  Adding the
    channels to the OFFSETs would put the root at (101,102,103) and Mid 10 above it."""
    b = bvh.read_bvh(_write(tmp_path, "replacing.bvh", REPLACING))
    assert b.hierarchy.names == ("Base", "Mid", "Tip", "Side")
    _, P = bvh.joint_transforms(b, 1.0)
    want = [
        [[1, 2, 3], [1, 7, 3], [3, 7, 3], [2, 6, 4]],
        [[1, 2, 3], [-6, 2, 3], [-6, 4, 3], [-3, 3, 4]],
    ]
    np.testing.assert_allclose(P, want, atol=1e-12)
    np.testing.assert_allclose(bvh.joint_transforms(b, 0.01)[1], np.asarray(want) * 0.01, atol=1e-14)


def _cmu_bvh_files(root):
    return sorted((root / "cmu").glob("*/*.bvh"))


@pytest.mark.realdata
def test_cmu_bvh_read_as_before(data_root):
    """Every CMU (cgspeed) BVH has position channels on its root alone, with a zero root
    OFFSET, so taking the channels in place of the OFFSET or adding them gives the same
    joints; the reader's joints (frames 0, 1, 100, the last) are those of the independent
    reader (`bvh_ref`) either way, to 1e-9 m."""
    files = _cmu_bvh_files(data_root)
    assert len(files) == 17
    for path in files:
        b = bvh_ref.parse(path)
        with_pos = [n for n, ch in zip(b["names"], b["channels"]) if any(c.endswith("position") for c in ch)]
        assert with_pos == ["Hips"] and b["offsets"][0] == [0.0, 0.0, 0.0], path
        got = mocap.load_world(path, trim=False).joints
        frames = [0, 1, 100, len(got) - 1]
        for replace in (True, False):
            want = bvh_ref.joints15(path, scale=0.0254 / 0.45, frames=frames, replace=replace)
            np.testing.assert_allclose(got[frames], want, atol=1e-9, rtol=0, err_msg=str(path))


@pytest.mark.realdata
def test_bandai_bvh_bones_not_doubled(data_root):
    """A Bandai Namco file repeats every joint's OFFSET in its position channels: its
    joints are the independent reader's with the channels in place of the OFFSETs, and its
    thigh is LowerLeg_L's OFFSET long (39.0811 cm in the file), where adding the channels
    gives twice that."""
    path = data_root / "other" / "bandai_namco" / "dataset-1_walk_normal_001.bvh"
    names = {"head": "Head"} | {
        f"{s}_{j}": f"{f}_{s.upper()}"
        for s in "lr"
        for j, f in (("hip", "UpperLeg"), ("knee", "LowerLeg"), ("heel", "Foot"))
        + (("shoulder", "UpperArm"), ("elbow", "LowerArm"), ("wrist", "Hand"))
    }
    pr = mocap.probe(path, trim=False)
    assert (pr.convention, pr.units, pr.up, pr.missing) == ("bandai", "cm", "y", ())
    frames = [0, 50, len(pr.motion.joints) - 1]
    want = bvh_ref.joints15(path, names, scale=0.01, frames=frames)
    np.testing.assert_allclose(pr.motion.joints[frames], want, atol=1e-9, rtol=0)
    thigh = np.linalg.norm(pr.motion.joints[:, body.L_KNEE] - pr.motion.joints[:, body.L_HIP], axis=-1)
    np.testing.assert_allclose(thigh, 0.390811, atol=1e-5)
    doubled = bvh_ref.joints15(path, names, scale=0.01, frames=frames, replace=False)
    np.testing.assert_allclose(
        np.linalg.norm(doubled[:, body.L_KNEE] - doubled[:, body.L_HIP], axis=-1), 0.781622, atol=2e-5
    )


# ---------------------------------------------------------------- malformed input


def _msg(path, line):
    return re.escape(f"{path}:{line}:")


@pytest.fixture(scope="module")
def small_amc(data_root, tmp_path_factory):
    """A 3-frame AMC of 16_15 with its ASF, written to a temp folder: (asf text, amc lines)."""
    src = _trial(data_root, WALK)
    asf_text = asf_amc.skeleton_path(src).read_text()
    lines = src.read_text().split("\n")
    # header (3 lines) + 3 frames of (1 + 29) lines
    return asf_text, lines[: 3 + 3 * 30]


def _amc_case(tmp_path, small_amc, lines, asf_text=None):
    asf, _ = small_amc
    (tmp_path / "16.asf").write_text(asf_text or asf)
    p = tmp_path / "16_99.amc"
    p.write_text("\n".join(lines) + "\n")
    return p


@pytest.mark.realdata
def test_amc_small_reads(tmp_path, small_amc):
    m = mocap.load(_amc_case(tmp_path, small_amc, small_amc[1]))
    assert m.joints.shape == (3, 15, 3) and m.name == "16_99" and m.fps == 120.0


@pytest.mark.realdata
def test_amc_crlf_equals_lf(tmp_path, small_amc):
    asf, lines = small_amc
    a = mocap.load_world(_amc_case(tmp_path, small_amc, lines)).joints
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "16.asf").write_bytes(asf.replace("\n", "\r\n").encode())
    p = tmp_path / "c" / "16_99.amc"
    p.write_bytes(("\r\n".join(lines) + "\r\n").encode())
    np.testing.assert_array_equal(mocap.load_world(p).joints, a)


@pytest.mark.realdata
def test_amc_truncated(tmp_path, small_amc):
    lines = small_amc[1][:-10]  # the last frame loses its last bones
    p = _amc_case(tmp_path, small_amc, lines)
    with pytest.raises(ValueError, match=_msg(p, 3 + 2 * 30 + 1) + ".*frame 3: missing bone.*truncated"):
        mocap.load(p)


@pytest.mark.realdata
def test_amc_truncated_mid_line(tmp_path, small_amc):
    lines = list(small_amc[1])
    lines[-1] = lines[-1].split()[0] + " " + lines[-1].split()[1]  # ltoes keeps 1 value: fine
    lines[4] = "root 1.0 2.0"  # root cut after two values
    p = _amc_case(tmp_path, small_amc, lines)
    with pytest.raises(ValueError, match=_msg(p, 5) + " bone 'root': expected 6 value"):
        mocap.load(p)


@pytest.mark.realdata
def test_amc_wrong_value_count(tmp_path, small_amc):
    lines = list(small_amc[1])
    i = next(k for k, l in enumerate(lines) if l.startswith("rtibia"))
    lines[i] = "rtibia 18.8 1.0"
    p = _amc_case(tmp_path, small_amc, lines)
    with pytest.raises(ValueError, match=_msg(p, i + 1) + " bone 'rtibia': expected 1 value.*got 2"):
        mocap.load(p)


@pytest.mark.realdata
def test_amc_non_numeric(tmp_path, small_amc):
    lines = list(small_amc[1])
    i = next(k for k, l in enumerate(lines) if l.startswith("lfemur"))
    lines[i] = "lfemur 1.0 abc 2.0"
    p = _amc_case(tmp_path, small_amc, lines)
    with pytest.raises(ValueError, match=_msg(p, i + 1) + " bone 'lfemur': non-numeric value 'abc'"):
        mocap.load(p)


@pytest.mark.realdata
@pytest.mark.parametrize(
    "value,kind", [("nan", "non-finite"), ("inf", "non-finite"), ("-inf", "non-finite"), ("1e300", "absurd")]
)
def test_amc_non_finite_or_absurd(tmp_path, small_amc, value, kind):
    """A corrupted value never loads: nan, inf or 1e300 in a bone's values is an error
    naming the file and line (float() accepts all three)."""
    lines = list(small_amc[1])
    i = next(k for k, l in enumerate(lines) if l.startswith("lfemur"))
    lines[i] = f"lfemur 1.0 {value} 2.0"
    p = _amc_case(tmp_path, small_amc, lines)
    with pytest.raises(ValueError, match=_msg(p, i + 1) + f" bone 'lfemur': {kind} value '{value}'"):
        mocap.load(p)


@pytest.mark.realdata
def test_amc_no_frames(tmp_path, small_amc):
    p = _amc_case(tmp_path, small_amc, small_amc[1][:3])
    with pytest.raises(ValueError, match=re.escape(str(p)) + r":\d+: motion: no frames"):
        mocap.load(p)


@pytest.mark.realdata
def test_amc_unknown_bone(tmp_path, small_amc):
    lines = list(small_amc[1])
    lines.insert(6, "lknee 1.0")
    p = _amc_case(tmp_path, small_amc, lines)
    with pytest.raises(ValueError, match=_msg(p, 7) + " bone 'lknee': unknown bone"):
        mocap.load(p)


@pytest.mark.realdata
def test_amc_frame_number_gap(tmp_path, small_amc):
    lines = list(small_amc[1])
    lines[3 + 30] = "5"
    p = _amc_case(tmp_path, small_amc, lines)
    with pytest.raises(ValueError, match=_msg(p, 34) + " frame number: expected 2, got 5"):
        mocap.load(p)


@pytest.mark.realdata
def test_asf_missing_required_bone(tmp_path, small_amc):
    asf, lines = small_amc
    bad = re.sub(r"\bhead\b", "skull", asf)
    p = _amc_case(tmp_path, small_amc, lines, bad)
    with pytest.raises(ValueError, match=re.escape(str(tmp_path / "16.asf")) + ".*missing bone.*head"):
        mocap.load(p)


@pytest.mark.realdata
def test_asf_hierarchy_unknown_bone(tmp_path, small_amc):
    asf, lines = small_amc
    bad = asf.replace("upperneck head", "upperneck hed")
    line = bad.split("\n").index(next(l for l in bad.split("\n") if "upperneck hed" in l)) + 1
    p = _amc_case(tmp_path, small_amc, lines, bad)
    with pytest.raises(ValueError, match=_msg(tmp_path / "16.asf", line) + " hierarchy: unknown bone 'hed'"):
        mocap.load(p)


@pytest.mark.realdata
def test_asf_bad_number(tmp_path, small_amc):
    asf, lines = small_amc
    bad = asf.replace("length 7.03469", "length 7.0x3469", 1)
    line = next(i for i, l in enumerate(bad.split("\n"), 1) if "7.0x3469" in l)
    p = _amc_case(tmp_path, small_amc, lines, bad)
    with pytest.raises(ValueError, match=_msg(tmp_path / "16.asf", line) + " bone length: non-numeric"):
        mocap.load(p)


def test_amc_missing_skeleton(tmp_path):
    p = tmp_path / "77_01.amc"
    p.write_text(":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\n")
    with pytest.raises(FileNotFoundError, match=r"77\.asf"):
        mocap.load(p)


def test_unknown_extension(tmp_path):
    p = tmp_path / "x.fbx"
    p.write_text("")
    with pytest.raises(ValueError, match=r"x\.fbx.*unknown motion file type"):
        mocap.load(p)


def _bvh_case(tmp_path, text):
    return _write(tmp_path, "bad.bvh", text)


def test_bvh_frame_count_mismatch(tmp_path):
    text = TINY + _tiny_frames({}, {}, {}).replace("Frames: 3", "Frames: 5")
    p = _bvh_case(tmp_path, text)
    with pytest.raises(
        ValueError,
        match=re.escape(str(p)) + r":\d+: Frames: header \(line \d+\) says 5 frames but the file has 3.*truncated",
    ):
        mocap.load(p)


def test_bvh_wrong_value_count(tmp_path):
    text = TINY + _tiny_frames({}, {})
    lines = text.split("\n")
    lines[-2] = lines[-2] + " 1.0"
    p = _bvh_case(tmp_path, "\n".join(lines))
    with pytest.raises(
        ValueError, match=_msg(p, len(lines) - 1) + f" frame values: expected {N_CH} values, got {N_CH + 1}"
    ):
        mocap.load(p)


def test_bvh_non_numeric(tmp_path):
    text = TINY + _tiny_frames({}, {})
    lines = text.split("\n")
    lines[-2] = lines[-2].replace("10", "1O", 1)
    p = _bvh_case(tmp_path, "\n".join(lines))
    with pytest.raises(ValueError, match=_msg(p, len(lines) - 1) + " frame values: non-numeric value '1O' in column 2"):
        mocap.load(p)


@pytest.mark.parametrize("value,kind", [("nan", "non-finite"), ("inf", "non-finite"), ("1e300", "absurd")])
def test_bvh_non_finite_or_absurd(tmp_path, value, kind):
    text = TINY + _tiny_frames({}, {})
    lines = text.split("\n")
    vals = lines[-2].split()
    vals[1] = value
    lines[-2] = " ".join(vals)
    p = _bvh_case(tmp_path, "\n".join(lines))
    with pytest.raises(
        ValueError, match=_msg(p, len(lines) - 1) + f" frame values: {kind} value '{value}' in column 2"
    ):
        mocap.load(p)


def test_bvh_no_frames(tmp_path):
    p = _bvh_case(tmp_path, TINY + "Frames: 0\nFrame Time: 0.01\n")
    n = TINY.count("\n") + 1
    with pytest.raises(ValueError, match=_msg(p, n) + " Frames: no frames"):
        mocap.load(p)


def test_bvh_truncated_hierarchy(tmp_path):
    cut = TINY[: TINY.index("JOINT RightUpLeg")]
    p = _bvh_case(tmp_path, cut)
    with pytest.raises(ValueError, match=re.escape(str(p)) + r":\d+: MOTION: section missing \(file truncated\?\)"):
        mocap.load(p)
    p = _bvh_case(tmp_path, cut + "MOTION\n")
    with pytest.raises(ValueError, match=re.escape(str(p)) + r":\d+: HIERARCHY: file truncated"):
        mocap.load(p)


def test_bvh_unknown_channel(tmp_path):
    text = TINY.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 3 Zrotation Xrot Yrotation", 1)
    line = next(i for i, l in enumerate(text.split("\n"), 1) if "Xrot " in l)
    p = _bvh_case(tmp_path, text + _tiny_frames({}))
    with pytest.raises(ValueError, match=_msg(p, line) + " LeftUpLeg CHANNELS: unknown channel 'Xrot'"):
        mocap.load(p)


def test_bvh_unknown_keyword(tmp_path):
    text = TINY.replace("JOINT RightUpLeg", "JIONT RightUpLeg")
    line = next(i for i, l in enumerate(text.split("\n"), 1) if "JIONT" in l)
    p = _bvh_case(tmp_path, text + _tiny_frames({}))
    with pytest.raises(ValueError, match=_msg(p, line) + " Hips: unexpected token 'JIONT'"):
        mocap.load(p)


def test_bvh_missing_joint(tmp_path):
    text = TINY.replace("LeftForeArm", "LeftElbow")
    p = _bvh_case(tmp_path, text + _tiny_frames({}))
    with pytest.raises(ValueError, match=_msg(p, 2) + " HIERARCHY: missing joint.*LeftForeArm"):
        mocap.load(p)


# ---------------------------------------------------------------- body model on real data


# limbs on the path pelvis -> joint, with the share of each limb's length in the step
_CHAIN = {
    "pelvis": [],
    "l_hip": [("hip", 0.5)],
    "r_hip": [("hip", 0.5)],
    "neck": [("torso", 1)],
    "head": [("torso", 1), ("neck", 1)],
    "l_shoulder": [("torso", 1), ("shoulder", 0.5)],
    "r_shoulder": [("torso", 1), ("shoulder", 0.5)],
    "l_elbow": [("torso", 1), ("shoulder", 0.5), ("l_arm", 1)],
    "r_elbow": [("torso", 1), ("shoulder", 0.5), ("r_arm", 1)],
    "l_wrist": [("torso", 1), ("shoulder", 0.5), ("l_arm", 1), ("l_forearm", 1)],
    "r_wrist": [("torso", 1), ("shoulder", 0.5), ("r_arm", 1), ("r_forearm", 1)],
    "l_knee": [("hip", 0.5), ("l_thigh", 1)],
    "l_heel": [("hip", 0.5), ("l_thigh", 1), ("l_leg", 1)],
    "r_knee": [("hip", 0.5), ("r_thigh", 1)],
    "r_heel": [("hip", 0.5), ("r_thigh", 1), ("r_leg", 1)],
}


@pytest.mark.realdata
def test_fk_of_ik_reproduces_cmu_joints(walks):
    """|fk(ik(X)) − X| per joint ≤ Σ along its chain of share·|ℓ_t − ℓ̄| (triangle inequality:
    each limb differs from the truth only by its length deviation along the same direction)."""
    # all trials in one call (per-frame lengths broadcast), so JAX compiles once
    Xs = [perf.joints for _, perf in walks.values()]
    Ls = [np.asarray(body.limb_lengths(X)) for X in Xs]
    X = np.concatenate(Xs)
    L = np.concatenate([np.broadcast_to(l, (len(x), 12)) for l, x in zip(Ls, Xs)])
    Y = np.asarray(body.forward(body.directions(X), L, X[:, body.PELVIS]))
    err = np.linalg.norm(Y - X, axis=-1)  # (T,15)
    dev = np.abs(np.linalg.norm(np.asarray(body.limb_vectors(X)), axis=-1) - L)  # (T,12)
    for j, name in enumerate(body.JOINTS):
        bound = sum(s * dev[:, body.LIMB_INDEX[l]] for l, s in _CHAIN[name]) if _CHAIN[name] else 0.0
        assert np.all(err[:, j] <= bound + 1e-9), name
    # legs are rigid bones: the heel error is only the hip's half-length deviation
    assert np.all(err[:, body.L_HEEL] <= 0.5 * dev[:, 0] + 1e-9)
    assert err.max() < 0.02  # metres; measured ≤ 11.7 mm, at the head (torso, neck and
    # shoulder "limbs" span several ASF bones, so their lengths vary)


@pytest.mark.realdata
def test_limb_lengths_plausible_every_subject(data_root, cat):
    """Every subject of the data folder (walkers and the others), from one of its trials."""
    subjects = {}
    for t in sorted(cat.entries):
        subjects.setdefault(cat.entries[t].subject, t)
    on_disk = {
        p.name for p in (data_root / "cmu").iterdir() if p.is_dir() and (any(p.glob("*.amc")) or any(p.glob("*.bvh")))
    }
    assert (
        set(subjects) == on_disk
        and {"02", "05", "06", "07", "08", "09", "10", "13", "14", "16", "26", "29", "35", "49"} <= on_disk
    )
    for s, t in subjects.items():
        L = np.asarray(body.limb_lengths(mocap.load(_trial(data_root, t)).joints))
        for limb in ("l_thigh", "r_thigh", "l_leg", "r_leg"):
            assert 0.3 < L[body.LIMB_INDEX[limb]] < 0.6, (s, limb)
        # the cgspeed BVH skeleton has no thorax bone: its torso is about 0.12 m shorter
        assert (0.3 if _trial(data_root, t).suffix == ".bvh" else 0.4) < L[body.LIMB_INDEX["torso"]] < 0.65, s
        assert 0.1 < L[body.LIMB_INDEX["hip"]] < 0.3, s


# ---------------------------------------------------------------- performance frame


@pytest.mark.realdata
def test_performance_frame(walks):
    for tid, (world, perf) in walks.items():
        X = perf.joints
        np.testing.assert_allclose(X[0, body.PELVIS], 0.0, atol=1e-12)
        hip = X[0, body.R_HIP] - X[0, body.L_HIP]
        assert abs(hip[0]) < 1e-12 and hip[2] > 0.1, tid  # hip axis along +z′
        d = X[-1, body.PELVIS] - X[0, body.PELVIS]
        assert d[0] / np.linalg.norm(d) > 0.95, tid  # straight walk goes along +x′ (facing)
        # heights are world heights shifted by the first pelvis: vertical untouched
        np.testing.assert_allclose(X[..., 1], world.joints[..., 1] - world.joints[0, 0, 1], atol=1e-12)
        # pelvis = mean of the hip joints (ends of the hip bones), about 0.1 m below the
        # ASF root: 0.85-0.91 m on these subjects
        assert 0.75 < world.joints[:, body.PELVIS, 1].mean() < 1.05, tid
        assert 0.7 < mocap.mean_speed(world.joints, world.fps) < 1.8, tid
        # distances are invariant
        np.testing.assert_allclose(
            np.asarray(body.limb_lengths(X)), np.asarray(body.limb_lengths(world.joints)), atol=1e-12
        )


def test_performance_frame_synthetic():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(5, 15, 3))
    X[:, body.L_HIP] = [0.0, 1.0, 0.0]
    X[:, body.R_HIP] = [0.0, 1.2, -0.2]  # hip axis (0, 0.2, -0.2): on the ground, -z
    P = mocap.to_performance_frame(X)
    np.testing.assert_allclose(P[0, body.PELVIS], 0, atol=1e-12)
    # z′ = (0,0,-1) -> x′ = y × z′ = (-1,0,0)
    np.testing.assert_allclose(P[:, 3, 0], -(X[:, 3, 0] - X[0, 0, 0]), atol=1e-12)
    with pytest.raises(ValueError, match="shape"):
        mocap.to_performance_frame(X[0])


# ---------------------------------------------------------------- cycles


@pytest.mark.realdata
def test_cycles_on_straight_walks(walks):
    counts = {}
    for tid, (_, perf) in walks.items():
        cyc = mocap.cycles(perf)
        counts[tid] = len(cyc)
        angle = mocap.heading_thigh_angle(perf.joints)
        for a, b in cyc:
            assert 0.8 <= (b - a) / perf.fps <= 1.4, (tid, a, b)
            assert angle[a] > 0.3, (tid, a)  # left leg behind by > 17°
            assert mocap.frames.thigh_angle_np(perf.joints[a]) > 0.2  # also in the fixed frame
        assert all(c1[1] == c2[0] for c1, c2 in zip(cyc[:-1], cyc[1:])), tid
    assert counts["16_16"] == 3 and counts["10_04"] == 2 and counts["05_01"] == 3 and counts["08_06"] == 2
    # 15 cycles of the Table 4.2 trials of 02, 16 and 35, 2 of 10_04, 28 of 05, 06, 07 and 08
    t42 = [t for t in counts if t.split("_")[0] in ("02", "16", "35") and t != "10_04"]
    assert sum(counts[t] for t in t42) == 15 and sum(counts.values()) == 15 + 2 + 28  # + 05, 06, 07, 08


def test_thigh_angle_twin():
    X = np.random.default_rng(1).normal(size=(7, 15, 3))
    np.testing.assert_allclose(mocap.frames.thigh_angle_np(X), np.asarray(body.thigh_angle(X)), atol=1e-12)


def test_cycles_synthetic():
    fps = 100.0
    t = np.arange(400) / fps
    X = np.zeros((400, 15, 3))
    X[:, body.L_HIP] = [0, 1, -0.1]
    X[:, body.R_HIP] = [0, 1, 0.1]
    phase = 2 * np.pi * t / 1.0  # 1 s cycles, maxima at t = 0.25 + k
    swing = 0.4 * np.sin(phase)
    X[:, body.L_KNEE] = X[:, body.L_HIP] + 0.4 * np.stack([-np.sin(swing / 2), -np.cos(swing / 2), 0 * t], -1)
    X[:, body.R_KNEE] = X[:, body.R_HIP] + 0.4 * np.stack([np.sin(swing / 2), -np.cos(swing / 2), 0 * t], -1)
    cyc = mocap.cycles(X, fps=fps)
    assert cyc == [(25, 125), (125, 225), (225, 325)]
    with pytest.raises(ValueError, match="fps"):
        mocap.cycles(X)


# ---------------------------------------------------------------- CLI


@pytest.mark.realdata
def test_cli_info(data_root, capsys):
    path = _trial(data_root, WALK)
    assert cli.main(["info", str(path), "--json"]) == 0
    captured = capsys.readouterr()
    out = captured.out.strip().split("\n")
    # the cut frames are said as one line of the command's own
    assert "aspace-jax info: warning: " in captured.err and "first 2 frame(s) cut" in captured.err
    assert "UserWarning" not in captured.err
    # 16_15's first two frames hold a glitch of the left wrist (85 m/s) and are cut
    assert "frames 469" in out[1] and "cycles 2" in out[1]
    info = json.loads(out[-1])["files"][0]
    assert info["frames"] == 469 and info["fps"] == 120.0 and info["cycles"] == 2
    assert info["duration_s"] == pytest.approx(469 / 120)
    assert 380 < info["limb_lengths_mm"]["l_thigh"] < 420
    assert any(l.startswith("l_thigh") for l in out)


def test_cli_info_error(tmp_path, capsys):
    assert cli.main(["info", str(tmp_path / "none.amc")]) == 2
    assert "none.amc" in capsys.readouterr().err


@pytest.mark.realdata
def test_amc_cut_mid_line_says_truncated(tmp_path, small_amc):
    lines = list(small_amc[1])
    i = next(k for k, l in enumerate(lines) if l.startswith("rfemur"))
    lines = lines[:i] + [lines[i].rsplit(" ", 1)[0]]  # the file ends inside rfemur's line
    p = _amc_case(tmp_path, small_amc, lines)
    p.write_text(p.read_text().rstrip("\n"))
    with pytest.raises(
        ValueError,
        match=_msg(p, i + 1)
        + r" bone 'rfemur': expected 3 value\(s\) \(its dof line in .*16\.asf\), got 2 \(file truncated mid-line\)",
    ):
        mocap.load(p)


def test_a_directory_is_not_a_motion_file(tmp_path):
    d = tmp_path / "walk.amc"
    d.mkdir()
    with pytest.raises(ValueError, match=re.escape(str(d)) + ": is a directory"):
        mocap.load(d)


# ---------------------------------------------------------------- holes found by tests/test_fuzz.py


@pytest.mark.parametrize(
    "edit,match",
    [
        # str.isdigit() accepts Latin-1 superscripts, which int() refuses
        (lambda t: t.replace("CHANNELS 6", "CHANNELS \xb2", 1), r"Hips CHANNELS: count '\xb2' is not an integer"),
        (lambda t: t.replace("Frames: 1", "Frames: \xb3"), r"Frames: '\xb3' is not a non-negative integer"),
        # a frame time so small that the frame rate is infinite, or not finite itself
        (lambda t: t.replace("Frame Time: 0.0333333", "Frame Time: 1e-320"), r"Frame Time: must be a positive number"),
        (lambda t: t.replace("Frame Time: 0.0333333", "Frame Time: inf"), r"Frame Time: non-finite value 'inf'"),
        (lambda t: t.replace("Frame Time: 0.0333333", "Frame Time: 0.03 0.04"), r"Frame Time: expected one number"),
    ],
)
def test_bvh_header_numbers_python_would_misread(tmp_path, edit, match):
    """Header numbers that passed the old checks and then crashed (int('²')) or loaded
    as an infinite frame rate: a ValueError naming file and line."""
    p = tmp_path / "odd.bvh"
    p.write_bytes(edit(TINY + _tiny_frames({})).encode("latin-1"))  # one byte per character, as the reader reads
    with pytest.raises(ValueError, match=re.escape(str(p)) + r":\d+: " + match):
        mocap.load(p)


def _synthetic_pair(tmp_path, asf=None, amc=None):
    from tests.test_fuzz import synthetic_amc, synthetic_asf

    (tmp_path / "16.asf").write_bytes((asf or synthetic_asf()).encode("latin-1"))
    p = tmp_path / "16_99.amc"
    p.write_bytes((amc or synthetic_amc()).encode("latin-1"))
    return p


def test_amc_superscript_frame_number(tmp_path):
    from tests.test_fuzz import synthetic_amc

    p = _synthetic_pair(tmp_path, amc=synthetic_amc().replace("\n2\n", "\n\xb2\n"))
    with pytest.raises(ValueError, match=re.escape(str(p)) + r":\d+: bone '\xb2': unknown bone"):
        mocap.load(p)


@pytest.mark.parametrize("value", ["1e-300", "1e-9"])
def test_asf_tiny_length_unit(tmp_path, value):
    """A unit so small that every length overflows to inf is refused, like a huge one."""
    from tests.test_fuzz import synthetic_asf

    p = _synthetic_pair(tmp_path, asf=synthetic_asf().replace("length 0.45", f"length {value}"))
    with pytest.raises(ValueError, match=re.escape(str(tmp_path / "16.asf")) + r":\d+: units length: must be"):
        mocap.load(p)


def test_amc_value_count_names_the_skeleton(tmp_path):
    """A dof line dropped from the ASF shows up as a wrong value count in the AMC: the
    message names both files, the fault may be in either."""
    from tests.test_fuzz import synthetic_asf

    p = _synthetic_pair(tmp_path, asf=synthetic_asf().replace("    dof rx\n", "", 1))
    with pytest.raises(
        ValueError,
        match=re.escape(str(p)) + r":\d+: bone 'ltibia': expected 0 value\(s\) "
        r"\(its dof line in " + re.escape(str(tmp_path / "16.asf")) + r"\), got 1",
    ):
        mocap.load(p)


def test_pose_without_a_heading_names_the_file(tmp_path):
    """A first frame whose hip axis is vertical defines no performance frame: the error
    says which file (it used to name none)."""
    p = _write(tmp_path, "up.bvh", TINY + _tiny_frames({3: 90.0}))  # Hips Zrotation 90°: hips one above the other
    with pytest.raises(ValueError, match=re.escape(str(p)) + ": performance frame: the hip axis is vertical"):
        mocap.load(p)


# ---------------------------------------------------------------- frames that are not motion


def _smooth_walk(T=60, fps=120.0):
    m = synthetic.walker(seed=1, n_subjects=1, n_cycles=1, trials_per_subject=1)[0]
    return np.asarray(m.joints[:T], float), fps


def test_motion_span_cuts_a_t_pose_and_zero_frames_at_the_ends():
    X, fps = _smooth_walk()
    tpose = X[0].copy()
    for side, wrist, elbow, shoulder in (
        (-1, body.L_WRIST, body.L_ELBOW, body.L_SHOULDER),
        (1, body.R_WRIST, body.R_ELBOW, body.R_SHOULDER),
    ):
        tpose[elbow] = tpose[shoulder] + [0, 0, side * 0.3]
        tpose[wrist] = tpose[shoulder] + [0, 0, side * 0.55]
    Y = np.concatenate([tpose[None], np.zeros((1, 15, 3)), X, np.zeros((2, 15, 3))])
    span = mocap.motion_span(Y, fps)
    assert (span.start, span.stop) == (2, 2 + len(X))
    assert "first 2 frame(s)" in span.reasons[0] and "T-pose" in span.reasons[0]
    assert "last 2 frame(s)" in span.reasons[1] and "all-zero" in span.reasons[1]
    assert mocap.motion_span(X, fps) == (0, len(X), ())  # a clean take is whole


def test_motion_span_leaves_inner_jumps_and_rough_takes_alone():
    X, fps = _smooth_walk()
    Y = X.copy()
    Y[30:] += [1.0, 0.0, 0.0]  # a root jump in the middle: not an end artefact
    assert mocap.motion_span(Y, fps) == (0, len(Y), ())
    rough = np.random.default_rng(0).normal(size=(8, 15, 3))  # no smooth motion to tell from
    assert mocap.motion_span(rough, fps) == (0, 8, ())


def test_load_warns_and_cuts_a_converter_t_pose(tmp_path):
    """A BVH whose first frame is far from the rest (the cgspeed converter's T-pose) is
    read without it, with a warning naming the file; trim=False reads every frame."""
    X, fps = _smooth_walk(40)
    path = tmp_path / "walk.bvh"
    from aspace_jax.io.mocap import bvh_write

    Y = np.concatenate([X[:1] + [0.0, 0.5, 0.0], X])  # the whole body half a metre up for one frame
    bvh_write.write_bvh(path, Y, fps)
    with pytest.warns(UserWarning, match=r"walk\.bvh: first 1 frame\(s\) cut"):
        m = mocap.load_world(path)
    assert len(m.joints) == len(X)
    assert len(mocap.load_world(path, trim=False).joints) == len(Y)


@pytest.mark.realdata
def test_trial_path_finds_the_bvh_of_a_trial(data_root):
    assert datasets.trial_path(data_root, "05_01").name == "05_01.bvh"
    assert datasets.trial_path(data_root, "07_01").name == "07_01.amc"  # the AMC where both kinds exist
    assert datasets.trial_path(data_root, "07_02").name == "07_02.bvh"
    with pytest.warns(UserWarning, match="T-pose"):
        m = mocap.load(datasets.trial_path(data_root, "07_12"))
    assert len(m.joints) == 262  # 07_12.bvh: a T-pose and an all-zero frame before the motion
