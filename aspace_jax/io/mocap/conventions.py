"""Joint-naming conventions, length units and up axes of motion files (BVH, markers).

A convention says, for each of the 13 measured joints of the body model (`body`; the
pelvis and neck are the midpoints of the hips and of the shoulders), which BVH joint
has its origin there; the head is the origin of its joint plus ``head_fraction`` of
that joint's End Site (or first child) offset.  Built in:

- ``cmu``: LeftUpLeg, LeftLeg, LeftFoot, LeftArm, LeftForeArm, LeftHand, Head: the CMU
  "cgspeed" conversions, and also LAFAN1, HumanIK / MotionBuilder and Mixamo rigs;
- ``mixamo``: the same names with Mixamo's ``mixamorig:`` prefix;
- ``asf``: the Acclaim ASF bone names of the CMU skeletons (lfemur, ltibia, lfoot,
  lhumerus, lradius, lwrist or lhand, head), a BVH joint being its bone's start;
- ``xsens``: Xsens MVN (LeftUpperLeg, LeftLowerLeg, LeftFoot, LeftUpperArm, LeftForeArm, LeftHand);
- ``thigh``: the LeftThigh family: LeftThigh / LThigh / lThigh / thigh_l, the shin or
  calf, the upper arm (LUArm, lShldr, upperarm_l …): OptiTrack Motive, Daz / Poser,
  Unreal Engine rigs.
- ``3dsmax``: the 3ds Max Biped (Character Studio) names of cgspeed's "3dsMax-friendly"
  CMU release: LeftHip, LeftKnee, LeftAnkle, LeftShoulder (the upper arm; LeftCollar is
  the clavicle), LeftElbow, LeftWrist, Head, or Biped's alternatives (LeftUpLeg,
  LeftLowLeg, LeftFoot, LeftUpArm, LeftLowArm, LeftHand);
- ``bandai``: the Bandai Namco Research motion dataset: UpperLeg_L, LowerLeg_L, Foot_L,
  UpperArm_L, LowerArm_L, Hand_L, Head.  Its Head's End Site is at the Head joint, so
  its head is the top of the neck.

Names match without regard to case, behind one prefix shared by every mapped joint
and ending in ':', '_' or '|' (``Character1_LeftUpLeg``, ``mixamorig:Hips``).  Any
other skeleton needs a joint map (`joint_map`: a dict or a TOML file).

Units: a BVH file does not declare its length unit, so it is given (`UNITS`) or
inferred from the leg length (`infer_units`); up axis: Y or Z, given or inferred from
which axis the legs and the trunk follow (`infer_up`).
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import NamedTuple

import numpy as np

from aspace_jax.core import body
from aspace_jax.core.files import read_toml
from aspace_jax.io.mocap.asf_amc import INCH

#: CMU/cgspeed BVH unit: the ASF length unit of the CMU skeletons (1/0.45 inch)
CGSPEED_SCALE = INCH / 0.45

#: metres per file unit
UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": INCH, "cgspeed": CGSPEED_SCALE}
_UNIT_ALIASES = {
    alias: unit
    for unit, aliases in {
        "m": ("m", "meter", "meters", "metre", "metres"),
        "cm": ("cm", "centimeter", "centimeters", "centimetre", "centimetres"),
        "mm": ("mm", "millimeter", "millimeters", "millimetre", "millimetres"),
        "in": ("in", "inch", "inches"),
        "cgspeed": ("cgspeed", "cmu"),
    }.items()
    for alias in aliases
}

#: typical adult hip-to-ankle length (m); the unit that brings a file's leg closest to it
#: (in ratio) is the inferred one.  cgspeed and inches differ by 2.2x only: a child's leg
#: in inches (< 0.57 m) reads as cgspeed units, so give units= for children
NOMINAL_LEG = 0.8

#: the 13 joints a convention names (the pelvis and neck are midpoints)
MAPPED_JOINTS: tuple[str, ...] = tuple(j for j in body.JOINTS if j not in ("pelvis", "neck"))

_SEPARATORS = (":", "_", "|")


class Convention(NamedTuple):
    """A naming convention: joints[j] = accepted names of the BVH joint at body joint j,
    tried in order (the first is the one a message names); write_names renames the
    writer's own (cmu) joints; prefix: a regex the shared prefix must match (None: any)."""

    name: str
    description: str
    joints: dict[str, tuple[str, ...]]
    head_fraction: float
    prefix: str | None
    write_names: dict[str, str]
    write_prefix: str = ""


def _sides(left: dict[str, tuple[str, ...]], swap) -> dict[str, tuple[str, ...]]:
    out = {}
    for j, names in left.items():
        out[j] = names
        out[body.twin(j)] = tuple(swap(n) for n in names)
    return out


def _twins(left: dict[str, str]) -> dict[str, str]:
    """Writer renames of left joints with their right twins (`_lr` of both names)."""
    return {k: v for a, b in left.items() for k, v in ((a, b), (_lr(a), _lr(b)))}


def _lr(n: str) -> str:
    """Left name -> right name in every spelling used here (LeftX, LX, lX, x_l, lx)."""
    for a, b in (("Left", "Right"), ("_l", "_r"), ("_L", "_R")):
        if a in n:
            return n.replace(a, b)
    if n[0] in "lL":
        return ("r" if n[0] == "l" else "R") + n[1:]
    raise AssertionError(n)  # pragma: no cover


_CMU_JOINTS = _sides(
    {
        "l_hip": ("LeftUpLeg",),
        "l_knee": ("LeftLeg",),
        "l_heel": ("LeftFoot",),
        "l_shoulder": ("LeftArm",),
        "l_elbow": ("LeftForeArm",),
        "l_wrist": ("LeftHand",),
    },
    _lr,
) | {"head": ("Head",)}

_CMU_WRITE = {}  # the writer's names are cmu's

CONVENTIONS: dict[str, Convention] = {
    "mixamo": Convention(
        "mixamo",
        "Mixamo (LeftUpLeg … with the mixamorig: prefix)",
        _CMU_JOINTS,
        0.5,
        r"mixamorig\d*:",
        _CMU_WRITE,
        "mixamorig:",
    ),
    "cmu": Convention(
        "cmu",
        "CMU cgspeed conversions, LAFAN1, HumanIK (LeftUpLeg, LeftLeg, LeftFoot, LeftArm, LeftForeArm, LeftHand, Head)",
        _CMU_JOINTS,
        0.5,
        None,
        _CMU_WRITE,
    ),
    "asf": Convention(
        "asf",
        "ASF bone names of the CMU skeletons (lfemur, ltibia, lfoot, lhumerus, lradius, lwrist, head)",
        _sides(
            {
                "l_hip": ("lfemur",),
                "l_knee": ("ltibia",),
                "l_heel": ("lfoot",),
                "l_shoulder": ("lhumerus",),
                "l_elbow": ("lradius",),
                "l_wrist": ("lwrist", "lhand"),
            },
            _lr,
        )
        | {"head": ("head",)},
        0.5,
        None,
        _twins(
            {
                "LHipJoint": "lhipjoint",
                "LeftUpLeg": "lfemur",
                "LeftLeg": "ltibia",
                "LeftFoot": "lfoot",
                "LeftShoulder": "lclavicle",
                "LeftArm": "lhumerus",
                "LeftForeArm": "lradius",
                "LeftHand": "lwrist",
            }
        )
        | {"Hips": "root", "LowerBack": "lowerback", "Spine": "thorax", "Neck": "lowerneck", "Head": "head"},
    ),
    "xsens": Convention(
        "xsens",
        "Xsens MVN (LeftUpperLeg, LeftLowerLeg, LeftFoot, LeftUpperArm, LeftForeArm, LeftHand, Head)",
        _sides(
            {
                "l_hip": ("LeftUpperLeg",),
                "l_knee": ("LeftLowerLeg",),
                "l_heel": ("LeftFoot",),
                "l_shoulder": ("LeftUpperArm",),
                "l_elbow": ("LeftForeArm",),
                "l_wrist": ("LeftHand",),
            },
            _lr,
        )
        | {"head": ("Head",)},
        0.5,
        None,
        _twins(
            {
                "LHipJoint": "LeftPelvis",
                "LeftUpLeg": "LeftUpperLeg",
                "LeftLeg": "LeftLowerLeg",
                "LeftArm": "LeftUpperArm",
            }
        )
        | {"LowerBack": "L5", "Spine": "T8"},
    ),
    "thigh": Convention(
        "thigh",
        "LeftThigh family: OptiTrack Motive (LThigh, LShin, LUArm, LFArm), Daz/Poser (lThigh, lShin, "
        "lShldr, lForeArm), Unreal (thigh_l, calf_l, upperarm_l, lowerarm_l)",
        _sides(
            {
                "l_hip": ("LeftThigh", "LThigh", "thigh_l"),
                "l_knee": ("LeftShin", "LeftCalf", "LShin", "LCalf", "calf_l"),
                "l_heel": ("LeftFoot", "LFoot", "foot_l"),
                "l_shoulder": ("LeftUpperArm", "LUArm", "LShldr", "upperarm_l"),
                "l_elbow": ("LeftForeArm", "LeftLowerArm", "LFArm", "LForeArm", "lowerarm_l"),
                "l_wrist": ("LeftHand", "LHand", "hand_l"),
            },
            _lr,
        )
        | {"head": ("Head",)},
        0.5,
        None,
        _twins({"LHipJoint": "LeftHip", "LeftUpLeg": "LeftThigh", "LeftLeg": "LeftShin", "LeftArm": "LeftUpperArm"})
        | {"LowerBack": "Ab", "Spine": "Chest"},
    ),
    "3dsmax": Convention(
        "3dsmax",
        "3ds Max Biped / Character Studio names, as in cgspeed's 3dsMax-friendly CMU release (LeftHip, "
        "LeftKnee, LeftAnkle, LeftShoulder, LeftElbow, LeftWrist, Head; LeftCollar the clavicle; also "
        "Biped's alternatives LeftUpLeg, LeftLowLeg, LeftFoot, LeftUpArm, LeftLowArm, LeftHand)",
        _sides(
            {
                "l_hip": ("LeftHip", "LeftUpLeg"),
                "l_knee": ("LeftKnee", "LeftLowLeg"),
                "l_heel": ("LeftAnkle", "LeftFoot"),
                # LeftUpArm first: beside it a LeftShoulder would be the clavicle (CMU's use)
                "l_shoulder": ("LeftUpArm", "LeftShoulder"),
                "l_elbow": ("LeftElbow", "LeftLowArm"),
                "l_wrist": ("LeftWrist", "LeftHand"),
            },
            _lr,
        )
        | {"head": ("Head",)},
        0.5,
        None,
        _twins(
            {
                "LeftUpLeg": "LeftHip",
                "LeftLeg": "LeftKnee",
                "LeftFoot": "LeftAnkle",
                "LeftShoulder": "LeftCollar",
                "LeftArm": "LeftShoulder",
                "LeftForeArm": "LeftElbow",
                "LeftHand": "LeftWrist",
            }
        )
        | {"Spine": "Chest"},
    ),
    "bandai": Convention(
        "bandai",
        "Bandai Namco Research motion dataset (UpperLeg_L, LowerLeg_L, Foot_L, UpperArm_L, LowerArm_L, "
        "Hand_L, Head; Shoulder_L the clavicle)",
        _sides(
            {
                "l_hip": ("UpperLeg_L",),
                "l_knee": ("LowerLeg_L",),
                "l_heel": ("Foot_L",),
                "l_shoulder": ("UpperArm_L",),
                "l_elbow": ("LowerArm_L",),
                "l_wrist": ("Hand_L",),
            },
            _lr,
        )
        | {"head": ("Head",)},
        0.5,
        None,
        _twins(
            {
                "LHipJoint": "Pelvis_L",
                "LeftUpLeg": "UpperLeg_L",
                "LeftLeg": "LowerLeg_L",
                "LeftFoot": "Foot_L",
                "LeftShoulder": "Shoulder_L",
                "LeftArm": "UpperArm_L",
                "LeftForeArm": "LowerArm_L",
                "LeftHand": "Hand_L",
            }
        )
        | {"LowerBack": "Spine", "Spine": "Chest"},
    ),
}


class Match(NamedTuple):
    """How a skeleton's joint names map: convention name, the shared prefix, names[j] =
    file joint at body joint j (absent: missing), head_fraction, the joints missing."""

    convention: str
    prefix: str
    names: dict[str, str]
    head_fraction: float
    missing: tuple[str, ...]


def _match(names: tuple[str, ...], conv: Convention) -> Match:
    """The best prefix for ``conv`` over file joint ``names``: the one mapping most joints."""
    lower = {}
    for n in names:
        lower.setdefault(n.lower(), n)
    prefixes = {""}
    for aliases in conv.joints.values():
        for a in aliases:
            al = a.lower()
            for n in lower:
                if n.endswith(al) and len(n) > len(al) and n[len(n) - len(al) - 1] in _SEPARATORS:
                    prefixes.add(n[: len(n) - len(al)])
    if conv.prefix is not None:
        prefixes = {p for p in prefixes if re.fullmatch(conv.prefix, p, flags=re.IGNORECASE)}
    best = None
    for p in sorted(prefixes):
        got = {}
        for j, aliases in conv.joints.items():
            for a in aliases:
                n = lower.get(p + a.lower())
                if n is not None:
                    got[j] = n
                    break
        if best is None or len(got) > len(best[1]):
            best = (p, got)
    if best is None:
        return Match(conv.name, "", {}, conv.head_fraction, MAPPED_JOINTS)
    p, got = best
    prefix = next((lower[k][: len(p)] for k in lower if k.startswith(p)), p) if p else ""
    return Match(conv.name, prefix, got, conv.head_fraction, tuple(j for j in MAPPED_JOINTS if j not in got))


def detect(names, where: str = "") -> Match:
    """The built-in convention naming all 13 joints among file joint ``names``.

    ValueError (prefixed by ``where``) listing the joints found and the nearest
    convention (most joints mapped) with the names it lacks when none does."""
    names = tuple(names)
    matches = [_match(names, c) for c in CONVENTIONS.values()]
    full = [m for m in matches if not m.missing]
    if full:
        return full[0]
    near = max(matches, key=lambda m: len(m.names))
    conv = CONVENTIONS[near.convention]
    lack = ", ".join(f"{near.prefix}{conv.joints[j][0]} ({j})" for j in near.missing)
    raise ValueError(
        f"{where}missing joint(s) {lack} of the nearest convention, {near.convention!r} "
        f"({len(near.names)} of {len(MAPPED_JOINTS)} joints found); no built-in convention "
        f"({', '.join(CONVENTIONS)}) names all 13 joints the body model needs. Joints in the file: "
        f"{', '.join(names)}. Pass a joint map (joint_map=FILE.toml: "
        f'[joints] l_hip = "…" for each of {", ".join(MAPPED_JOINTS)})'
    )


def read_joint_map(spec) -> tuple[dict, str]:
    """A joint map from a dict or a TOML file -> (its table, its name for messages).

    The table: ``[joints]`` (or top-level) entries ``l_hip = "LeftUpLeg"`` for joints of
    `MAPPED_JOINTS`; optional ``name``, ``prefix`` and ``head_fraction``."""
    if isinstance(spec, dict):
        return dict(spec), "joint_map"
    p = Path(os.fspath(spec))
    if not p.is_file():
        raise FileNotFoundError(f"joint map {p}: no such file")
    return read_toml(p, "joint map"), str(p)


def user_match(names, spec, where: str = "") -> Match:
    """The `Match` a user joint map (`read_joint_map`) gives over file joint ``names``.

    Joints the map leaves out are missing (NaN); both hips are required.  ValueError
    naming the map and the key for an unknown joint, a name not in the file or a bad field."""
    table, src = read_joint_map(spec)
    allowed = {"joints", "name", "prefix", "head_fraction"}
    joints = table.get("joints", {k: v for k, v in table.items() if k not in allowed})
    if not isinstance(joints, dict):
        raise ValueError(f'{src}: joints: expected a table of joint = "name"')
    extra = [k for k in table if k not in allowed and k not in joints]
    if "joints" in table and extra:
        raise ValueError(f"{src}: unknown key(s) {', '.join(extra)} (expected joints, name, prefix, head_fraction)")
    prefix = table.get("prefix", "")
    frac = table.get("head_fraction", 0.5)
    if not isinstance(prefix, str):
        raise ValueError(f"{src}: prefix: expected a string, got {prefix!r}")
    if isinstance(frac, bool) or not isinstance(frac, (int, float)) or not math.isfinite(frac):
        raise ValueError(f"{src}: head_fraction: expected a number, got {frac!r}")
    have = set(names)
    got = {}
    for j, n in joints.items():
        if j in ("pelvis", "neck"):
            raise ValueError(
                f"{src}: {j}: the {j} is the midpoint of the "
                f"{'hips' if j == 'pelvis' else 'shoulders'}; map those instead"
            )
        if j not in MAPPED_JOINTS:
            raise ValueError(f"{src}: {j!r}: not a joint of the body model (expected {', '.join(MAPPED_JOINTS)})")
        if not isinstance(n, str) or not n:
            raise ValueError(f"{src}: {j}: expected a joint name, got {n!r}")
        if prefix + n not in have:
            raise ValueError(
                f"{where}joint map {src}: {j} = {prefix + n!r} is not a joint of the file (joints: {', '.join(names)})"
            )
        got[j] = prefix + n
    for j in ("l_hip", "r_hip"):
        if j not in got:
            raise ValueError(f"{src}: {j}: missing; both hips are needed (they define the pelvis and the heading)")
    return Match(str(table.get("name", src)), prefix, got, float(frac), tuple(j for j in MAPPED_JOINTS if j not in got))


# ---------------------------------------------------------------- units and up axis


def unit_scale(units, where: str = "") -> tuple[str, float]:
    """(canonical name, metres per unit) of a unit name ('cm', 'in', 'cgspeed', …)."""
    key = _UNIT_ALIASES.get(str(units).strip().lower())
    if key is None:
        raise ValueError(f"{where}units: unknown unit {units!r} (expected one of {', '.join(UNITS)})")
    return key, UNITS[key]


def infer_units(leg: float) -> tuple[str, float]:
    """The unit (name, metres per unit) that makes a hip-to-ankle length of ``leg`` file
    units closest in ratio to `NOMINAL_LEG`."""
    if not (math.isfinite(leg) and leg > 0):
        return "cgspeed", CGSPEED_SCALE
    name = min(UNITS, key=lambda u: abs(math.log(leg * UNITS[u] / NOMINAL_LEG)))
    return name, UNITS[name]


def leg_length(joints) -> float:
    """Mean hip-to-knee plus knee-to-ankle distance (input units) of joints (T,15,3),
    over the legs and frames that have them (NaN when none)."""
    j = np.asarray(joints, float)
    out = []
    for hip, knee, ankle in ((body.L_HIP, body.L_KNEE, body.L_HEEL), (body.R_HIP, body.R_KNEE, body.R_HEEL)):
        d = np.linalg.norm(j[:, knee] - j[:, hip], axis=-1) + np.linalg.norm(j[:, ankle] - j[:, knee], axis=-1)
        out.append(d)
    d = np.concatenate(out)
    d = d[np.isfinite(d)]
    return float(d.mean()) if d.size else float("nan")


#: the mean unit "up" vector of the legs and trunk must lie this much along Z (and more
#: than along Y) for a file to be taken as Z-up: random or lying postures stay Y-up
Z_UP_MIN = 0.5

#: change of basis of a Z-up frame to the Y-up world frame: (x, y, z) -> (x, z, -y)
Z_TO_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def up_vector(joints) -> np.ndarray:
    """Mean unit direction (3,) of ankle->hip and pelvis->neck over every frame and limb
    that has them: the direction opposite gravity in a standing or walking motion."""
    j = np.asarray(joints, float)
    vs = [
        j[:, body.L_HIP] - j[:, body.L_HEEL],
        j[:, body.R_HIP] - j[:, body.R_HEEL],
        j[:, body.NECK] - j[:, body.PELVIS],
    ]
    v = np.concatenate(vs)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    ok = np.isfinite(n[:, 0]) & (n[:, 0] > 1e-9)
    if not ok.any():
        return np.full(3, np.nan)
    return (v[ok] / n[ok]).mean(axis=0)


def infer_up(joints) -> str:
    """'z' when the legs and trunk of joints (T,15,3) follow +Z (`Z_UP_MIN`), else 'y'."""
    u = up_vector(joints)
    return "z" if np.isfinite(u).all() and u[2] > Z_UP_MIN and u[2] > abs(u[1]) else "y"


def check_up(up, where: str = "") -> str:
    """'y' or 'z' from an up-axis option ('y', 'Y', 'z', …)."""
    u = str(up).strip().lower()
    if u not in ("y", "z"):
        raise ValueError(f"{where}up: expected 'y' or 'z', got {up!r}")
    return u


def to_y_up(points, up: str):
    """Points (…,3) of a frame with ``up`` ('y' or 'z') in the Y-up world frame."""
    p = np.asarray(points, float)
    return p if up == "y" else p @ Z_TO_Y.T
