"""Fuzzing of the readers: motion files (ASF/AMC, BVH) and TOML configs cut short, with
bytes overwritten, numbers replaced (nan, inf, 1e300, letters, nothing), tokens and
lines dropped or repeated.  Every case must either load a finite result (a `Motion`
whose joints and frame rate are finite numbers; a config whose every number is finite)
or fail with ValueError / FileNotFoundError whose message names the damaged file:
never another exception, never a NaN.

The synthetic files (an ASF/AMC pair and a BVH, written here) need no data; the real
files are small excerpts of CMU trial 16_15 (its first 3 frames, its subject's ASF, and
a BVH of the same frames).  Fixed seed; a few hundred cases, a few seconds."""

import dataclasses
import math
import random
import re
import warnings

import numpy as np
import pytest

from aspace_jax.core.files import REPO_ROOT
from aspace_jax.datasets import catalogue
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.experiments import config
from aspace_jax.io import mocap
from aspace_jax.io.mocap import asf_amc
from tests.io.test_mocap import TINY, _tiny_frames
from tests.reference import fk_ref

SEED = 15
#: what replaces a number: non-finite, absurd, tiny, not a number, nothing at all
INJECT = ["nan", "inf", "-inf", "1e300", "-1e300", "1e-300", "abc", "1.2.3", "", "\xb2", "0x1f", "1_0", "--1", "1e"]
#: what gets inserted: structure tokens of the three formats and control bytes
INSERT = [
    "{",
    "}",
    "JOINT",
    "End Site",
    "begin",
    "end",
    ":DEGREES",
    ":RADIANS",
    ":bonedata",
    "root",
    "7",
    "\x00",
    "\r",
    "\n",
    "[",
    "]",
    "=",
    '"',
    "\xff",
]
_NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def _mutants(data: bytes, rng: random.Random, n: int):
    """n damaged copies of ``data``: -> [(description, bytes)], the kinds in turn."""
    out = []
    for i in range(n):
        kind = ("truncate", "flip", "inject", "replace_token", "drop_token", "drop_line", "repeat_line", "insert")[
            i % 8
        ]
        b = bytearray(data)
        if kind == "truncate":
            k = rng.randrange(len(b))
            b = b[:k]
            desc = f"truncated at byte {k}"
        elif kind == "flip":
            at = sorted(rng.randrange(len(b)) for _ in range(rng.randint(1, 3)))
            for k in at:
                b[k] = rng.randrange(256)
            desc = f"bytes {at} overwritten"
        elif kind == "inject":
            nums = list(_NUMBER.finditer(data))
            m = rng.choice(nums)
            new = rng.choice(INJECT)
            b = data[: m.start()] + new.encode("latin-1") + data[m.end() :]
            desc = f"number {m.group().decode()!r} at byte {m.start()} -> {new!r}"
        elif kind == "replace_token":
            toks = list(re.finditer(rb"\S+", data))
            m = rng.choice(toks)
            new = rng.choice(INJECT + INSERT)
            b = data[: m.start()] + new.encode("latin-1") + data[m.end() :]
            desc = f"token {m.group()[:20]!r} at byte {m.start()} -> {new!r}"
        elif kind == "drop_token":
            toks = list(re.finditer(rb"\S+", data))
            m = rng.choice(toks)
            b = data[: m.start()] + data[m.end() :]
            desc = f"token {m.group()[:20]!r} at byte {m.start()} removed"
        elif kind in ("drop_line", "repeat_line"):
            lines = data.split(b"\n")
            k = rng.randrange(len(lines))
            lines[k : k + 1] = [] if kind == "drop_line" else [lines[k], lines[k]]
            b = b"\n".join(lines)
            desc = f"line {k + 1} {'removed' if kind == 'drop_line' else 'repeated'}"
        else:
            k = rng.randrange(len(b) + 1)
            tok = rng.choice(INSERT)
            b = b[:k] + f" {tok} ".encode("latin-1") + b[k:]
            desc = f"{tok!r} inserted at byte {k}"
        out.append((desc, bytes(b)))
    return out


def _finite_motion(m) -> bool:
    j = np.asarray(m.joints)
    return (
        j.ndim == 3
        and j.shape[0] >= 1
        and j.shape[1:] == (15, 3)
        and bool(np.all(np.isfinite(j)))
        and math.isfinite(m.fps)
        and m.fps > 0
    )


def _finite_config(obj) -> bool:
    if dataclasses.is_dataclass(obj):
        return all(_finite_config(getattr(obj, f.name)) for f in dataclasses.fields(obj))
    if isinstance(obj, (tuple, list)):
        return all(_finite_config(v) for v in obj)
    if hasattr(obj, "items"):  # the [quick] overrides
        return all(_finite_config(v) for v in obj.values())
    return not isinstance(obj, float) or math.isfinite(obj)


def _run_cases(cases, load, finite, name) -> dict:
    """Load every case; -> {outcome: count}.  Fails listing the cases that broke the rule."""
    bad, counts = [], {"loaded": 0, "refused": 0}
    for desc, write in cases:
        path = write()
        try:
            with warnings.catch_warnings():
                # an overflow or invalid operation inside a reader is a hole, not noise
                warnings.simplefilter("error", RuntimeWarning)
                result = load(path)
        except (ValueError, FileNotFoundError) as exc:
            counts["refused"] += 1
            if str(name(path)) not in str(exc):
                bad.append(f"{desc}: the message does not name {name(path)}: {exc}")
            continue
        except Exception as exc:  # noqa: BLE001 - the point of the test
            bad.append(f"{desc}: {type(exc).__name__}: {exc}")
            continue
        counts["loaded"] += 1
        if not finite(result):
            bad.append(f"{desc}: loaded with non-finite values")
    assert not bad, f"{len(bad)} of {len(cases)} cases broke the rule:\n" + "\n".join(bad[:10])
    return counts


# ----------------------------------------------------------------------------- motion files

#: a small skeleton with the bones of the 15-joint mapping: name, parent, direction, length, dof
_BONES = [
    ("lhipjoint", "root", (0.6, -0.7, 0.3), 2.5, ""),
    ("lfemur", "lhipjoint", (0.3, -0.9, 0), 7.0, "rx ry rz"),
    ("ltibia", "lfemur", (0.3, -0.9, 0), 7.8, "rx"),
    ("rhipjoint", "root", (-0.6, -0.7, 0.3), 2.5, ""),
    ("rfemur", "rhipjoint", (-0.3, -0.9, 0), 7.0, "rx ry rz"),
    ("rtibia", "rfemur", (-0.3, -0.9, 0), 7.8, "rx"),
    ("lowerback", "root", (0, 1, 0), 4.0, "rx ry rz"),
    ("head", "lowerback", (0, 1, 0), 3.0, "rx ry rz"),
    ("lclavicle", "lowerback", (0.9, 0.4, 0), 3.5, "ry rz"),
    ("lhumerus", "lclavicle", (1, 0, 0), 5.0, "rx ry rz"),
    ("lradius", "lhumerus", (1, 0, 0), 3.5, "rx"),
    ("rclavicle", "lowerback", (-0.9, 0.4, 0), 3.5, "ry rz"),
    ("rhumerus", "rclavicle", (-1, 0, 0), 5.0, "rx ry rz"),
    ("rradius", "rhumerus", (-1, 0, 0), 3.5, "rx"),
]


def synthetic_asf() -> str:
    """An ASF in CMU's layout with the bones of `_BONES`."""
    out = [
        "# synthetic skeleton",
        ":version 1.10",
        ":name synthetic",
        ":units",
        "  mass 1.0",
        "  length 0.45",
        "  angle deg",
        ":root",
        "   order TX TY TZ RX RY RZ",
        "   axis XYZ",
        "   position 0 0 0",
        "   orientation 0 0 0",
        ":bonedata",
    ]
    for i, (name, _, direction, length, dof) in enumerate(_BONES, 1):
        out += (
            [
                "  begin",
                f"     id {i}",
                f"     name {name}",
                "     direction " + " ".join(map(str, direction)),
                f"     length {length}",
                "     axis 0 0 10 XYZ",
            ]
            + ([f"    dof {dof}"] if dof else [])
            + ["  end"]
        )
    children = {}
    for name, parent, *_ in _BONES:
        children.setdefault(parent, []).append(name)
    out += [":hierarchy", "  begin"] + [f"    {p} {' '.join(c)}" for p, c in children.items()] + ["  end"]
    return "\n".join(out) + "\n"


def synthetic_amc(frames: int = 3) -> str:
    """An AMC of `synthetic_asf` with a few frames of small rotations."""
    out = [":FULLY-SPECIFIED", ":DEGREES"]
    for f in range(1, frames + 1):
        out += [str(f), f"root {0.5 * f} 17.0 -26.5 {2.0 * f} -4.5 3.25"]
        out += [
            f"{name} " + " ".join(f"{5.0 * f - 3.0 * k:.2f}" for k in range(len(dof.split())))
            for name, _, _, _, dof in _BONES
            if dof
        ]
    return "\n".join(out) + "\n"


def _amc_pair_cases(tmp_path, asf: bytes, amc: bytes, rng, n: int, which: str):
    """Cases damaging one file of an ASF/AMC pair (``which``: "amc" or "asf"), each pair
    in its own folder.  -> [(description, write)], write() -> the AMC path."""
    cases = []
    for i, (desc, data) in enumerate(_mutants(amc if which == "amc" else asf, rng, n)):

        def write(i=i, data=data):
            d = tmp_path / f"{which}{i}"
            d.mkdir()
            (d / "16.asf").write_bytes(data if which == "asf" else asf)
            (d / "16_99.amc").write_bytes(data if which == "amc" else amc)
            return d / "16_99.amc"

        cases.append((f"{which} {desc}", write))
    return cases


def _file_cases(tmp_path, data: bytes, rng, n: int, name: str):
    cases = []
    for i, (desc, mutant) in enumerate(_mutants(data, rng, n)):

        def write(i=i, mutant=mutant):
            p = tmp_path / f"{i}_{name}"
            p.write_bytes(mutant)
            return p

        cases.append((f"{name} {desc}", write))
    return cases


def _named(which):
    """The file a case's message must name: the damaged one of the pair."""
    return (lambda p: p) if which == "amc" else (lambda p: asf_amc.skeleton_path(p))


def test_synthetic_files_load_unchanged(tmp_path):
    """The fuzz starts from files that load: the synthetic pair and BVH are valid."""
    (tmp_path / "16.asf").write_text(synthetic_asf())
    (tmp_path / "16_99.amc").write_text(synthetic_amc())
    assert _finite_motion(mocap.load(tmp_path / "16_99.amc"))
    (tmp_path / "t.bvh").write_text(TINY + _tiny_frames({}, {4: 30.0}))
    assert _finite_motion(mocap.load(tmp_path / "t.bvh"))


@pytest.mark.parametrize("which", ["amc", "asf"])
def test_fuzz_synthetic_asf_amc(tmp_path, which):
    rng = random.Random(f"{SEED}-syn-{which}")
    cases = _amc_pair_cases(tmp_path, synthetic_asf().encode(), synthetic_amc().encode(), rng, 100, which)
    counts = _run_cases(cases, mocap.load, _finite_motion, _named(which))
    assert counts["refused"] and counts["loaded"]  # the damage is neither always fatal nor always harmless


def test_fuzz_synthetic_bvh(tmp_path):
    rng = random.Random(f"{SEED}-syn-bvh")
    text = TINY + _tiny_frames({}, {4: 30.0, 7: 20.0}, {30: 45.0, 31: -10.0})
    counts = _run_cases(
        _file_cases(tmp_path, text.encode(), rng, 100, "tiny.bvh"), mocap.load, _finite_motion, lambda p: p
    )
    assert counts["refused"] and counts["loaded"]


@pytest.fixture(scope="module")
def real_excerpt(data_root, tmp_path_factory):
    """16_15's first 3 frames: (its subject's ASF, the AMC excerpt, a BVH of the same frames)."""
    src = datasets.trial_path(data_root, "16_15")
    asf = asf_amc.skeleton_path(src).read_bytes()
    lines = src.read_bytes().split(b"\n")
    amc = b"\n".join(lines[: 3 + 3 * 30]) + b"\n"  # header (3 lines) + 3 frames of 1 + 29 lines
    bvh = tmp_path_factory.mktemp("bvh") / "16_15.bvh"
    fk_ref.write_cgspeed_bvh(asf_amc.skeleton_path(src), src, bvh, [1, 2, 3])
    return asf, amc, bvh.read_bytes()


@pytest.mark.realdata
@pytest.mark.parametrize("which", ["amc", "asf"])
def test_fuzz_real_asf_amc(tmp_path, real_excerpt, which):
    asf, amc, _ = real_excerpt
    rng = random.Random(f"{SEED}-real-{which}")
    counts = _run_cases(_amc_pair_cases(tmp_path, asf, amc, rng, 100, which), mocap.load, _finite_motion, _named(which))
    assert counts["refused"] and counts["loaded"]


@pytest.mark.realdata
def test_fuzz_real_bvh(tmp_path, real_excerpt):
    rng = random.Random(f"{SEED}-real-bvh")
    counts = _run_cases(
        _file_cases(tmp_path, real_excerpt[2], rng, 100, "16_15.bvh"), mocap.load, _finite_motion, lambda p: p
    )
    assert counts["refused"] and counts["loaded"]


# ----------------------------------------------------------------------------- TOML

CONFIGS = sorted(p for p in (REPO_ROOT / "configs").glob("*.toml") if p.name != "cmu.toml")


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.stem)
def test_fuzz_experiment_configs(tmp_path, path):
    rng = random.Random(f"{SEED}-{path.name}")
    counts = _run_cases(
        _file_cases(tmp_path, path.read_bytes(), rng, 30, path.name), config.load, _finite_config, lambda p: p
    )
    assert counts["refused"]


def test_fuzz_catalogue(tmp_path):
    rng = random.Random(f"{SEED}-cmu.toml")
    path = REPO_ROOT / "configs" / "cmu.toml"
    counts = _run_cases(
        _file_cases(tmp_path, path.read_bytes(), rng, 40, "cmu.toml"),
        catalogue.load,
        lambda cat: math.isfinite(cat.fps) and cat.fps > 0,
        lambda p: p,
    )
    assert counts["refused"]


# ----------------------------------------------------------------------------- keypoint and camera files


def _keypoint_files(tmp_path):
    """A small keypoint record (CSV and COCO) and a camera file, written by the project."""
    from aspace_jax.core import body, camera
    from aspace_jax.io import keypoints

    rng = np.random.default_rng(SEED)
    T = 4
    pts = rng.uniform(100, 900, size=(T, 15, 2))
    conf = rng.uniform(0.3, 1.0, size=(T, 15))
    conf[1, 3] = 0.0
    pts[1, 3] = np.nan
    # the COCO mapping keeps only what it can derive: round-trip the record through it first
    kp = keypoints.Keypoints(pts, conf, np.arange(T), "fuzz")
    keypoints.write_csv(tmp_path / "kp.csv", kp)
    keypoints.write_coco(tmp_path / "kp.json", kp)
    cam = camera.look_at([0.0, 1.2, 6.0], [0.0, 0.9, 0.0])
    camera.save_toml(tmp_path / "cam.toml", camera.CameraSpec(cam, 1280.0, 720.0, 1.0))
    assert body.N_JOINTS == 15
    return {name: (tmp_path / name).read_bytes() for name in ("kp.csv", "kp.json", "cam.toml")}


def _finite_keypoints(kp) -> bool:
    pts, conf = np.asarray(kp.points), np.asarray(kp.confidence)
    seen = conf > 0
    return (
        pts.ndim == 3
        and pts.shape[1:] == (15, 2)
        and conf.shape == pts.shape[:2]
        and bool(np.all(np.isfinite(pts[seen])))
        and bool(np.all((conf >= 0) & (conf <= 1)))
    )


def _finite_camera(spec) -> bool:
    cam = spec.camera
    R = np.asarray(cam.R, float)
    return (
        all(bool(np.all(np.isfinite(np.asarray(a, float)))) for a in cam)
        and float(cam.f) > 0
        and np.allclose(R @ R.T, np.eye(3), atol=1e-5)
    )


@pytest.mark.parametrize("name", ["kp.csv", "kp.json", "cam.toml"])
def test_fuzz_keypoint_and_camera_files(tmp_path, name):
    """Damaged keypoint files (both layouts) and camera files: loaded finite (a rotation
    for R) or refused naming the file."""
    from aspace_jax.core import camera
    from aspace_jax.io import keypoints

    src = tmp_path / "src"
    src.mkdir()
    data = _keypoint_files(src)[name]
    load, finite = (camera.load_toml, _finite_camera) if name.endswith(".toml") else (keypoints.read, _finite_keypoints)
    assert finite(load(src / name))
    rng = random.Random(f"{SEED}-{name}")
    counts = _run_cases(_file_cases(tmp_path, data, rng, 80, name), load, finite, lambda p: p)
    assert counts["refused"] and counts["loaded"]
