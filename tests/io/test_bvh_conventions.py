"""BVH naming conventions, units and up axes: files written by `bvh_write` in every
convention read back to the same joints; hand-written files in the ASF naming; CMU files
renamed as cgspeed's 3dsMax-friendly release names them; the Bandai Namco files; joint
maps; the error for an unknown skeleton; `aspace-jax info` on a BVH."""

import json
import re

import numpy as np
import pytest

from aspace_jax import cli
from aspace_jax.core import body
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.io import mocap
from aspace_jax.io.mocap import conventions
from aspace_jax.io.mocap.bvh_write import write_bvh
from tests.helpers import walker_joints

CONVENTIONS = ["cmu", "mixamo", "asf", "xsens", "thigh", "3dsmax", "bandai"]
# metres per unit, written out here rather than taken from the module under test
METRES = {"cm": 0.01, "m": 1.0, "mm": 0.001, "in": 0.0254, "cgspeed": 0.0254 / 0.45}


@pytest.fixture(scope="module")
def walker():
    """A synthetic walker (rigid limbs, Y up), 1 s at 120 Hz: joints (T,15,3) m."""
    return walker_joints(7, 1.0, 120)


def _random_postures(seed=0, T=20):
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(T, body.N_LIMBS, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    lengths = np.array([0.24, 0.52, 0.36, 0.22, 0.44, 0.45, 0.43, 0.42, 0.29, 0.30, 0.27, 0.26])
    return np.asarray(body.forward(u.reshape(T, -1), lengths, rng.normal(size=(T, 3))))


def _joint_names(path):
    return re.findall(r"(?:ROOT|JOINT)\s+(\S+)", open(path).read())


@pytest.mark.parametrize("convention", CONVENTIONS)
@pytest.mark.parametrize("units", ["cgspeed", "cm", "m", "in"])
@pytest.mark.parametrize("up", ["y", "z"])
def test_round_trip_inferred(tmp_path, walker, convention, units, up):
    """Written in a convention, unit and up axis, read back with nothing given: the same
    joints to 1e-6 m, and the convention, unit and axis are the ones written."""
    p = tmp_path / "walk.bvh"
    write_bvh(p, walker, fps=120, convention=convention, units=units, up=up)
    pr = mocap.probe(p)
    assert pr.convention == convention
    assert (pr.units, pr.units_inferred, pr.up, pr.up_inferred) == (units, True, up, True)
    assert pr.missing == () and pr.motion.fps == 120.0
    np.testing.assert_allclose(pr.motion.joints, walker, atol=1e-6, rtol=0)


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_names_really_differ(tmp_path, walker, convention):
    """The files hold the convention's own names (the hip joints, say)."""
    p = tmp_path / "walk.bvh"
    write_bvh(p, walker, fps=120, convention=convention)
    names = _joint_names(p)
    expect = {
        "cmu": "LeftUpLeg",
        "mixamo": "mixamorig:LeftUpLeg",
        "asf": "lfemur",
        "xsens": "LeftUpperLeg",
        "thigh": "LeftThigh",
        "3dsmax": "LeftHip",
        "bandai": "UpperLeg_L",
    }[convention]
    assert expect in names
    if convention != "cmu":
        assert "LeftUpLeg" not in names


@pytest.mark.parametrize("prefix", ["Character1_", "rig:", "mixamorig2:"])
@pytest.mark.parametrize("convention", ["cmu", "asf", "xsens"])
def test_prefixed_names(tmp_path, walker, prefix, convention):
    p = tmp_path / "walk.bvh"
    write_bvh(p, walker, fps=120, convention=convention, prefix=prefix, units="cm", up="z")
    assert all(n.startswith(prefix) for n in _joint_names(p))
    pr = mocap.probe(p)
    if prefix == "mixamorig2:" and convention == "cmu":
        assert pr.convention == "mixamo"
    else:
        assert pr.convention.startswith(convention) and repr(prefix) in pr.convention
    np.testing.assert_allclose(pr.motion.joints, walker, atol=1e-6, rtol=0)


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_random_postures_given_units_and_axis(tmp_path, convention):
    """Postures of every orientation (no up axis to infer) with the unit and axis given."""
    J = _random_postures()
    p = tmp_path / "r.bvh"
    write_bvh(p, J, fps=30, convention=convention, units="mm", up="z")
    got = mocap.load_world(p, units="mm", up="z").joints
    np.testing.assert_allclose(got, J, atol=1e-6, rtol=0)
    got = mocap.load_world(p, scale=0.001, up="z").joints
    np.testing.assert_allclose(got, J, atol=1e-6, rtol=0)
    # Z-up really is Z up: the file's root Z channel is the pelvis height (world Y)
    lines = open(p).read().split("\n")
    first = lines[lines.index("MOTION") + 3].split()
    assert float(first[2]) * 0.001 == pytest.approx(J[0, body.PELVIS, 1], abs=1e-8)


@pytest.mark.parametrize("units", ["cm", "in", "mm", "m", "cgspeed"])
def test_unit_inferred_from_leg_length(tmp_path, walker, units):
    p = tmp_path / "w.bvh"
    write_bvh(p, walker, fps=120, units=units)
    offsets = [float(v) for line in open(p) if "OFFSET" in line for v in line.split()[1:]]
    thigh = np.linalg.norm(walker[0, body.L_KNEE] - walker[0, body.L_HIP])
    # the file is in that unit: the knee's rest offset is the thigh length along -Y
    assert min(abs(v + thigh / METRES[units]) for v in offsets) < 1e-6
    pr = mocap.probe(p)
    assert pr.units == units and pr.units_inferred


# a BVH as public ASF-to-BVH conversions name it: one joint per ASF bone at the bone's
# start, here without lwrist (the hand bone starts at the wrist), in centimetres
ASF_NAMED = """HIERARCHY
ROOT root
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT lhipjoint
  {
    OFFSET 0 0 0
    CHANNELS 0
    JOINT lfemur
    {
      OFFSET 10 -5 0
      CHANNELS 3 Zrotation Yrotation Xrotation
      JOINT ltibia
      {
        OFFSET 0 -42 0
        CHANNELS 3 Zrotation Yrotation Xrotation
        JOINT lfoot
        {
          OFFSET 0 -40 0
          CHANNELS 3 Zrotation Yrotation Xrotation
          End Site
          {
            OFFSET 0 0 12
          }
        }
      }
    }
  }
  JOINT rhipjoint
  {
    OFFSET 0 0 0
    CHANNELS 0
    JOINT rfemur
    {
      OFFSET -10 -5 0
      CHANNELS 3 Zrotation Yrotation Xrotation
      JOINT rtibia
      {
        OFFSET 0 -42 0
        CHANNELS 3 Zrotation Yrotation Xrotation
        JOINT rfoot
        {
          OFFSET 0 -40 0
          CHANNELS 3 Zrotation Yrotation Xrotation
          End Site
          {
            OFFSET 0 0 12
          }
        }
      }
    }
  }
  JOINT lowerback
  {
    OFFSET 0 2 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    JOINT upperback
    {
      OFFSET 0 20 0
      CHANNELS 3 Zrotation Yrotation Xrotation
      JOINT thorax
      {
        OFFSET 0 25 0
        CHANNELS 3 Zrotation Yrotation Xrotation
        JOINT lowerneck
        {
          OFFSET 0 5 0
          CHANNELS 3 Zrotation Yrotation Xrotation
          JOINT head
          {
            OFFSET 0 8 0
            CHANNELS 3 Zrotation Yrotation Xrotation
            End Site
            {
              OFFSET 0 20 0
            }
          }
        }
        JOINT lclavicle
        {
          OFFSET 0 5 0
          CHANNELS 3 Zrotation Yrotation Xrotation
          JOINT lhumerus
          {
            OFFSET 18 0 0
            CHANNELS 3 Zrotation Yrotation Xrotation
            JOINT lradius
            {
              OFFSET 28 0 0
              CHANNELS 3 Zrotation Yrotation Xrotation
              JOINT lhand
              {
                OFFSET 25 0 0
                CHANNELS 3 Zrotation Yrotation Xrotation
                End Site
                {
                  OFFSET 8 0 0
                }
              }
            }
          }
        }
        JOINT rclavicle
        {
          OFFSET 0 5 0
          CHANNELS 3 Zrotation Yrotation Xrotation
          JOINT rhumerus
          {
            OFFSET -18 0 0
            CHANNELS 3 Zrotation Yrotation Xrotation
            JOINT rradius
            {
              OFFSET -28 0 0
              CHANNELS 3 Zrotation Yrotation Xrotation
              JOINT rhand
              {
                OFFSET -25 0 0
                CHANNELS 3 Zrotation Yrotation Xrotation
                End Site
                {
                  OFFSET -8 0 0
                }
              }
            }
          }
        }
      }
    }
  }
}
MOTION
"""
# channel columns: root 0-5; lfemur 6-8, ltibia 9-11, lfoot 12-14; rfemur 15-17, ...
N_ASF_CH = 6 + 3 * (3 + 3 + 5 + 4 + 4)


def _asf_named(tmp_path, rows):
    text = ASF_NAMED + f"Frames: {len(rows)}\nFrame Time: 0.01\n"
    text += "\n".join(" ".join(f"{v:g}" for v in r) for r in rows) + "\n"
    p = tmp_path / "asf_named.bvh"
    p.write_text(text)
    return p


def test_asf_named_bvh_hand_written(tmp_path):
    """The issue's case: a BVH whose joints carry the ASF bone names is read (it used to
    be refused), in centimetres (leg 0.82 m), positions by hand from the offsets."""
    rest = [0.0] * N_ASF_CH
    rest[1] = 95.0  # root height, cm
    bent = list(rest)
    bent[9 + 2] = 90.0  # ltibia Xrotation 90°: the shank turns from -Y to -Z (Rx(90°) takes -y to -z)
    p = _asf_named(tmp_path, [rest, bent])
    pr = mocap.probe(p)
    assert (pr.convention, pr.units, pr.up) == ("asf", "cm", "y")
    J = pr.motion.joints
    ix = body.JOINT_INDEX
    np.testing.assert_allclose(J[0, ix["l_hip"]], [0.10, 0.90, 0], atol=1e-12)
    np.testing.assert_allclose(J[0, ix["l_knee"]], [0.10, 0.48, 0], atol=1e-12)
    np.testing.assert_allclose(J[0, ix["l_heel"]], [0.10, 0.08, 0], atol=1e-12)
    np.testing.assert_allclose(J[0, ix["pelvis"]], [0, 0.90, 0], atol=1e-12)
    np.testing.assert_allclose(J[0, ix["l_shoulder"]], [0.18, 1.47, 0], atol=1e-12)
    np.testing.assert_allclose(J[0, ix["l_elbow"]], [0.46, 1.47, 0], atol=1e-12)
    np.testing.assert_allclose(J[0, ix["l_wrist"]], [0.71, 1.47, 0], atol=1e-12)  # lhand: no lwrist joint
    np.testing.assert_allclose(J[0, ix["r_wrist"]], [-0.71, 1.47, 0], atol=1e-12)
    np.testing.assert_allclose(J[0, ix["head"]], [0, 1.55 + 0.10, 0], atol=1e-12)  # head + half its End Site
    np.testing.assert_allclose(J[1, ix["l_heel"]], [0.10, 0.48, -0.40], atol=1e-12)


def test_joint_map_file_and_dict(tmp_path, walker):
    """A skeleton of no built-in convention reads through a joint map (TOML or dict);
    joints the map leaves out are NaN and listed as missing."""
    p = tmp_path / "odd.bvh"
    write_bvh(p, walker, fps=120, units="cm")
    ren = {
        "LeftUpLeg": "HipL",
        "RightUpLeg": "HipR",
        "LeftLeg": "KneeL",
        "RightLeg": "KneeR",
        "LeftFoot": "AnkleL",
        "RightFoot": "AnkleR",
        "LeftArm": "ShoulderL",
        "RightArm": "ShoulderR",
        "LeftForeArm": "ElbowL",
        "RightForeArm": "ElbowR",
        "LeftHand": "WristL",
        "RightHand": "WristR",
        "Head": "Skull",
    }
    text = open(p).read()
    for a, b in ren.items():
        text = re.sub(rf"\b{a}\b", b, text)
    p.write_text(text)
    with pytest.raises(
        ValueError,
        match=r"HIERARCHY: missing joint\(s\).*nearest convention.*Joints in the file: "
        r"Hips, LHipJoint, HipL",
    ):
        mocap.load(p)
    full = {
        "l_hip": "HipL",
        "r_hip": "HipR",
        "l_knee": "KneeL",
        "r_knee": "KneeR",
        "l_heel": "AnkleL",
        "r_heel": "AnkleR",
        "l_shoulder": "ShoulderL",
        "r_shoulder": "ShoulderR",
        "l_elbow": "ElbowL",
        "r_elbow": "ElbowR",
        "l_wrist": "WristL",
        "r_wrist": "WristR",
        "head": "Skull",
    }
    toml = tmp_path / "map.toml"
    toml.write_text(
        'name = "my rig"\nhead_fraction = 0.5\n[joints]\n' + "".join(f'{k} = "{v}"\n' for k, v in full.items())
    )
    pr = mocap.probe(p, joint_map=toml)
    assert pr.convention == "my rig" and pr.units == "cm" and pr.missing == ()
    np.testing.assert_allclose(pr.motion.joints, walker, atol=1e-6, rtol=0)
    part = {k: v for k, v in full.items() if not k.endswith("wrist")}
    pr = mocap.probe(p, joint_map=part)
    assert pr.missing == ("l_wrist", "r_wrist")
    keep = [i for i, j in enumerate(body.JOINTS) if not j.endswith("wrist")]
    np.testing.assert_allclose(pr.motion.joints[:, keep], walker[:, keep], atol=1e-6, rtol=0)
    assert np.isnan(pr.motion.joints[:, [body.L_WRIST, body.R_WRIST]]).all()
    # the performance frame keeps the missing joints missing
    assert np.isnan(mocap.load(p, joint_map=part).joints[:, body.L_WRIST]).all()


def test_joint_map_errors(tmp_path, walker):
    p = tmp_path / "w.bvh"
    write_bvh(p, walker, fps=120)
    with pytest.raises(ValueError, match=r"joint_map: 'l_ankle': not a joint of the body model"):
        mocap.load(p, joint_map={"l_hip": "LeftUpLeg", "r_hip": "RightUpLeg", "l_ankle": "LeftFoot"})
    with pytest.raises(
        ValueError,
        match=re.escape(
            f"{p}:2: HIERARCHY: joint map joint_map: l_knee = 'LeftKnee' "
            "is not a joint of the file (joints: Hips, LHipJoint"
        ),
    ):
        mocap.load(p, joint_map={"l_hip": "LeftUpLeg", "r_hip": "RightUpLeg", "l_knee": "LeftKnee"})
    with pytest.raises(ValueError, match="r_hip: missing; both hips are needed"):
        mocap.load(p, joint_map={"l_hip": "LeftUpLeg"})
    bad = tmp_path / "bad.toml"
    bad.write_text("[joints\nl_hip = 1\n")
    with pytest.raises(ValueError, match=re.escape(str(bad)) + ": not valid TOML"):
        mocap.load(p, joint_map=bad)
    with pytest.raises(FileNotFoundError, match="no such file"):
        mocap.load(p, joint_map=tmp_path / "none.toml")


def test_option_errors(tmp_path, walker):
    p = tmp_path / "w.bvh"
    write_bvh(p, walker, fps=120)
    with pytest.raises(ValueError, match="scale=.*or units=, not both"):
        mocap.load(p, scale=0.01, units="cm")
    with pytest.raises(ValueError, match=r"units: unknown unit 'furlong'"):
        mocap.load(p, units="furlong")
    with pytest.raises(ValueError, match=r"up: expected 'y' or 'z', got 'x'"):
        mocap.load(p, up="x")
    with pytest.raises(ValueError, match=r"markerset=.*do\(es\) not apply to \.bvh"):
        mocap.load(p, markerset="rajagopal2016")
    with pytest.raises(ValueError, match="convention: unknown 'maya'"):
        write_bvh(tmp_path / "x.bvh", walker, fps=120, convention="maya")
    with pytest.raises(ValueError, match="not both"):
        write_bvh(tmp_path / "x.bvh", walker, fps=120, scale=0.01, units="cm")


def test_detect_names_directly():
    """Detection on name lists alone: case does not matter, a shared prefix is needed."""
    cmu = ["Hips"] + [n for names in conventions.CONVENTIONS["cmu"].joints.values() for n in names]
    m = conventions.detect([n.upper() for n in cmu])
    assert m.convention == "cmu" and m.missing == ()
    mixed = ["a:" + n for n in cmu[:7]] + ["b:" + n for n in cmu[7:]]  # two prefixes: no convention
    with pytest.raises(ValueError, match="nearest convention, 'cmu'"):
        conventions.detect(mixed)
    assert conventions.infer_units(0.85 / 0.01) == ("cm", 0.01)
    assert conventions.infer_units(0.85 / 0.0254)[0] == "in"
    assert conventions.infer_units(float("nan"))[0] == "cgspeed"


@pytest.mark.realdata
@pytest.mark.parametrize("convention, units, up", [("asf", "cm", "z"), ("mixamo", "cm", "y"), ("xsens", "m", "z")])
def test_cmu_trial_in_other_conventions(data_root, tmp_path, convention, units, up):
    """A real CMU walk written in another convention, unit and axis reads back to the
    AMC reader's joints to 1e-6 m with nothing given."""
    m = mocap.load_world(datasets.trial_path(data_root, "16_15"))
    J = m.joints[:240]
    p = tmp_path / "16_15.bvh"
    write_bvh(p, J, fps=m.fps, convention=convention, units=units, up=up)
    pr = mocap.probe(p)
    assert (pr.convention, pr.units, pr.up) == (convention, units, up)
    np.testing.assert_allclose(pr.motion.joints, J, atol=1e-6, rtol=0)


def test_info_on_bvh(tmp_path, walker, capsys):
    p = tmp_path / "walk.bvh"
    write_bvh(p, walker, fps=120, convention="xsens", units="cm", up="z")
    assert cli.main(["info", str(p), "--json"]) == 0
    out = capsys.readouterr().out
    assert "convention xsens" in out and "units cm (inferred)" in out and "up z (inferred)" in out
    s = json.loads(out.strip().split("\n")[-1])["files"][0]
    assert s["convention"] == "xsens" and s["units"] == "cm" and s["up"] == "z"
    assert s["joints_missing"] == [] and len(s["joints_found"]) == 15
    assert s["fps"] == 120.0 and s["frames"] == len(walker)


# cgspeed's renaming of the CMU (MotionBuilder-friendly) joints in its 3dsMax-friendly
# release (3ds Max Biped names), written out here; the right side likewise
MAX_NAMES = {
    f"{side}{a}": f"{side}{b}"
    for side in ("Left", "Right")
    for a, b in (
        ("UpLeg", "Hip"),
        ("Leg", "Knee"),
        ("Foot", "Ankle"),
        ("ToeBase", "Toe"),
        ("Shoulder", "Collar"),
        ("Arm", "Shoulder"),
        ("ForeArm", "Elbow"),
        ("Hand", "Wrist"),
    )
} | {"Spine": "Chest", "Spine1": "Chest2"}


def _renamed(src, dst, names):
    """``src`` with the joints of its hierarchy renamed by ``names`` (all at once) -> ``dst``."""
    text = open(src, "rb").read().decode("latin-1")
    head, motion = text.split("MOTION", 1)
    head = re.sub(r"\b(ROOT|JOINT)(\s+)(\S+)", lambda m: m[1] + m[2] + names.get(m[3], m[3]), head)
    dst.write_bytes((head + "MOTION" + motion).encode("latin-1"))
    return dst


def test_3dsmax_names_renamed_by_hand(tmp_path, walker):
    """A cmu-named file renamed as the 3dsMax-friendly release names its joints (LeftArm
    becomes LeftShoulder, the clavicle LeftCollar) is read as '3dsmax', to the same joints."""
    p = tmp_path / "walk.bvh"
    write_bvh(p, walker, fps=120, units="cm")
    q = _renamed(p, tmp_path / "max.bvh", MAX_NAMES)
    assert {"LeftHip", "LeftCollar", "LeftShoulder", "LeftWrist", "Chest"} <= set(_joint_names(q))
    assert not {"LeftUpLeg", "LeftArm", "LeftHand"} & set(_joint_names(q))
    pr = mocap.probe(q)
    assert (pr.convention, pr.units, pr.missing) == ("3dsmax", "cm", ())
    np.testing.assert_allclose(pr.motion.joints, mocap.load_world(p).joints, atol=1e-12, rtol=0)
    np.testing.assert_allclose(pr.motion.joints, walker, atol=1e-6, rtol=0)


@pytest.mark.realdata
def test_cmu_bvh_renamed_3dsmax(data_root, tmp_path):
    """A real cgspeed CMU BVH (07_02) with its hierarchy renamed to the 3dsMax-friendly
    names gives the joints of the original file."""
    src = data_root / "cmu" / "07" / "07_02.bvh"
    q = _renamed(src, tmp_path / "07_02.bvh", MAX_NAMES)
    assert "LeftCollar" in _joint_names(q) and "Chest2" in _joint_names(q)
    pr = mocap.probe(q, trim=False)
    assert (pr.convention, pr.units, pr.missing) == ("3dsmax", "cgspeed", ())
    np.testing.assert_allclose(pr.motion.joints, mocap.load_world(src, trim=False).joints, atol=1e-12, rtol=0)


@pytest.mark.realdata
def test_info_on_every_bandai_file(data_root, capsys):
    """`aspace-jax info` on each Bandai Namco file: the bandai convention, in cm, Y up, all
    15 joints; thigh and shank 0.3-0.55 m, left and right within 5 %."""
    files = sorted((data_root / "other" / "bandai_namco").glob("*.bvh"))
    assert len(files) == 35
    capsys.readouterr()
    assert cli.main(["info", *map(str, files), "--json"]) == 0
    summaries = json.loads(capsys.readouterr().out.strip().split("\n")[-1])["files"]
    assert len(summaries) == len(files)
    for s in summaries:
        assert (s["convention"], s["units"], s["up"]) == ("bandai", "cm", "y"), s["file"]
        assert len(s["joints_found"]) == 15 and s["joints_missing"] == [], s["file"]
        L = s["limb_lengths_mm"]
        for limb in ("thigh", "leg"):
            left, right = L[f"l_{limb}"], L[f"r_{limb}"]
            assert 300 < left < 550 and 300 < right < 550, (s["file"], limb, left, right)
            assert abs(left - right) < 0.05 * max(left, right), (s["file"], limb, left, right)
