"""Acclaim ASF (skeleton) / AMC (motion) reader and forward kinematics (§3.4).

Acclaim semantics, column-vector convention:
- a bone's local frame is ``C = R(axis)``, the ``axis ax ay az ORDER`` angles composed in
  ORDER, first letter applied first (``XYZ`` -> C = Rz·Ry·Rx);
- its motion ``M`` composes the AMC values in the order of the bone's ``dof`` line, first
  applied first (``rx ry rz`` -> M = Rz·Ry·Rx);
- the bone's rotation relative to its parent is L = C·M·C⁻¹ and world rotations
  accumulate parent -> child, W = W_parent·L;
- a bone starts where its parent ends (root children start at the root translation) and
  ends at start + W·(direction·length), ``direction`` being given in the world frame of
  the rest pose;
- the root: translation = the AMC ``TX TY TZ`` values (the ASF ``position`` is ignored,
  the AMC root values being absolute, as CMU writes them); rotation C·M·C⁻¹ with M from
  the ``RX RY RZ`` values in ``order`` order and C from ``orientation`` in ``axis`` order.
Lengths are scaled to metres by (1/length)·2.54/100, ``length`` being the ASF's
``:units length`` value (0.45 for CMU, giving ≈0.056444 m per unit).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from aspace_jax.core import body
from aspace_jax.io.mocap.asf_paths import skeleton_path
from aspace_jax.io.mocap.rotations import compose_extrinsic
from aspace_jax.io.text import ABSURD, cut_hint, floats, read_lines

INCH = 0.0254

#: 15-joint mapping of the body model (`body`): joint -> (bone, fraction along the bone); hips, knees,
#: ankles, shoulders, elbows and wrists are bone ends, the head is its bone's midpoint.
JOINT_BONES: dict[str, tuple[str, float]] = {
    "l_hip": ("lhipjoint", 1.0),
    "r_hip": ("rhipjoint", 1.0),
    "head": ("head", 0.5),
    "l_shoulder": ("lclavicle", 1.0),
    "l_elbow": ("lhumerus", 1.0),
    "l_wrist": ("lradius", 1.0),
    "r_shoulder": ("rclavicle", 1.0),
    "r_elbow": ("rhumerus", 1.0),
    "r_wrist": ("rradius", 1.0),
    "l_knee": ("lfemur", 1.0),
    "l_heel": ("ltibia", 1.0),
    "r_knee": ("rfemur", 1.0),
    "r_heel": ("rtibia", 1.0),
}


class Skeleton(NamedTuple):
    """An ASF skeleton.  Bones are in parent-before-child order; parents[i] = -1 for a
    child of the root.  directions (B,3) unit, lengths (B,) file units, axes (B,3,3) = C."""

    name: str
    bones: tuple[str, ...]
    parents: tuple[int, ...]
    directions: np.ndarray
    lengths: np.ndarray
    axes: np.ndarray
    dofs: tuple[tuple[str, ...], ...]
    root_order: tuple[str, ...]
    root_axis: np.ndarray
    unit: float  # metres per file length unit
    radians: bool  # angles of the ASF axis lines are radians
    source: str


@dataclasses.dataclass
class _AsfParse:
    """What `read_asf` has read so far: the current section and bone block, the units,
    the root's lines, the bones by name and the hierarchy's child lists."""

    path: str
    section: str | None = None
    unit_len: float = 1.0
    radians: bool = False
    root_order: tuple | None = None
    root_axis_order: str = "XYZ"
    root_orient: list = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    bones: dict = dataclasses.field(default_factory=dict)
    bone: dict | None = None
    children: dict = dataclasses.field(default_factory=dict)
    hier_open: bool = False


def _units_line(st: _AsfParse, lineno: int, tok: list) -> None:
    """A ``:units`` line: ``length`` (file units per inch) or ``angle`` (deg / rad)."""
    path, key = st.path, tok[0]
    if key == "length":
        (st.unit_len,) = floats(path, lineno, "units length", tok[1:2]) or [None]
        # a tiny unit is as corrupt as a huge one: lengths / unit_len would overflow
        if st.unit_len is None or not 1.0 / ABSURD <= st.unit_len:
            raise ValueError(
                f"{path}:{lineno}: units length: must be a positive number of at least "
                f"{1.0 / ABSURD:g}, got {' '.join(tok[1:2]) or 'nothing'}"
            )
    elif key == "angle":
        if len(tok) < 2 or tok[1].lower() not in ("deg", "rad"):
            raise ValueError(f"{path}:{lineno}: units angle: expected 'deg' or 'rad'")
        st.radians = tok[1].lower() == "rad"


def _root_line(st: _AsfParse, lineno: int, tok: list) -> None:
    """A ``:root`` line: the channel ``order``, the ``axis`` order, the ``orientation``."""
    path, key = st.path, tok[0]
    if key == "order":
        st.root_order = tuple(t.lower() for t in tok[1:])
        bad = [t for t in st.root_order if t not in ("tx", "ty", "tz", "rx", "ry", "rz")]
        if bad or len(set(st.root_order)) != len(st.root_order):
            raise ValueError(f"{path}:{lineno}: root order: bad channel list {' '.join(tok[1:])!r}")
    elif key == "axis":
        if len(tok) != 2 or sorted(tok[1].upper()) != ["X", "Y", "Z"]:
            raise ValueError(f"{path}:{lineno}: root axis: expected a permutation of XYZ")
        st.root_axis_order = tok[1].upper()
    elif key == "orientation":
        st.root_orient = floats(path, lineno, "root orientation", tok[1:])
        if len(st.root_orient) != 3:
            raise ValueError(f"{path}:{lineno}: root orientation: expected 3 values, got {len(st.root_orient)}")


def _bone_line(st: _AsfParse, lineno: int, tok: list) -> None:
    """A ``:bonedata`` line: ``begin`` / ``end`` of a bone block, or one of its fields."""
    path, key, bone = st.path, tok[0], st.bone
    if key == "begin":
        if bone is not None:
            raise ValueError(f"{path}:{lineno}: bonedata: 'begin' inside a bone block")
        st.bone = {"line": lineno}
    elif key == "end":
        if bone is None:
            raise ValueError(f"{path}:{lineno}: bonedata: 'end' without 'begin'")
        for req in ("name", "direction", "length", "axis"):
            if req not in bone:
                raise ValueError(f"{path}:{bone['line']}: bone {bone.get('name', '?')!r}: missing '{req}'")
        if bone["name"] in st.bones or bone["name"] == "root":
            raise ValueError(f"{path}:{bone['line']}: bone name: duplicate bone {bone['name']!r}")
        st.bones[bone["name"]] = bone
        st.bone = None
    elif bone is None:
        raise ValueError(f"{path}:{lineno}: bonedata: {key!r} outside a begin/end block")
    elif key == "name":
        if len(tok) != 2:
            raise ValueError(f"{path}:{lineno}: bone name: expected one name")
        bone["name"] = tok[1]
    elif key == "direction":
        d = floats(path, lineno, "bone direction", tok[1:])
        n = np.linalg.norm(d) if len(d) == 3 else 0.0
        if len(d) != 3 or n == 0.0:
            raise ValueError(f"{path}:{lineno}: bone direction: expected a non-zero 3-vector")
        bone["direction"] = np.array(d) / n
    elif key == "length":
        v = floats(path, lineno, "bone length", tok[1:])
        if len(v) != 1 or v[0] < 0:
            raise ValueError(f"{path}:{lineno}: bone length: expected one non-negative number")
        bone["length"] = v[0]
    elif key == "axis":
        if len(tok) != 5 or sorted(tok[4].upper()) != ["X", "Y", "Z"]:
            raise ValueError(f"{path}:{lineno}: bone axis: expected 'axis ax ay az XYZ'")
        bone["axis"] = (floats(path, lineno, "bone axis", tok[1:4]), tok[4].upper())
    elif key == "dof":
        d = tuple(t.lower() for t in tok[1:])
        if any(t not in ("rx", "ry", "rz", "tx", "ty", "tz", "l") for t in d):
            raise ValueError(f"{path}:{lineno}: bone dof: unknown channel in {' '.join(tok[1:])!r}")
        if any(t not in ("rx", "ry", "rz") for t in d):
            raise ValueError(f"{path}:{lineno}: bone dof: only rotation channels are supported")
        bone["dof"] = d
    # 'limits', 'id', 'bodymass', 'cofmass' and limit continuation lines are not
    # needed for forward kinematics.


def _hierarchy_line(st: _AsfParse, lineno: int, tok: list) -> None:
    """A ``:hierarchy`` line: ``begin``, ``end`` or ``parent child …``."""
    key = tok[0]
    if key == "begin":
        st.hier_open = True
    elif key == "end":
        st.hier_open = False
    elif st.hier_open:
        for name in tok:
            if name != "root" and name not in st.bones:
                raise ValueError(f"{st.path}:{lineno}: hierarchy: unknown bone {name!r}")
        st.children.setdefault(tok[0], []).extend(tok[1:])


#: the reader of each ASF section's lines (other sections, such as ``:name``, are skipped)
_SECTION_LINES = {"units": _units_line, "root": _root_line, "bonedata": _bone_line, "hierarchy": _hierarchy_line}


def _bone_order(path: str, bones: dict, children: dict) -> tuple[list, list]:
    """Bones in topological order from the root and their parents' indices (-1: the
    root); ValueError for a bone with two parents, a cycle or one not reachable."""
    order: list[str] = []
    parents: list[int] = []
    stack = [(c, -1) for c in reversed(children.get("root", []))]
    while stack:
        name, par = stack.pop()
        if name in order:
            raise ValueError(f"{path}: hierarchy: bone {name!r} has two parents or a cycle")
        order.append(name)
        parents.append(par)
        idx = len(order) - 1
        stack.extend((c, idx) for c in reversed(children.get(name, [])))
    missing = [b for b in bones if b not in order]
    if missing:
        raise ValueError(f"{path}: hierarchy: bones not connected to the root: {', '.join(missing)}")
    return order, parents


def read_asf(path: str | os.PathLike) -> Skeleton:
    """Parse an ASF file.  Raises ValueError naming the file, line and field on bad input."""
    path = str(path)
    lines = read_lines(path)
    st = _AsfParse(path)
    for lineno, raw in enumerate(lines, 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        tok = line.split()
        if tok[0].startswith(":"):
            if st.bone is not None:
                raise ValueError(f"{path}:{lineno}: bone {st.bone.get('name', '?')!r}: 'begin' without 'end'")
            st.section = tok[0][1:]
            if st.section == "units" and len(tok) > 1:
                tok = tok[1:]  # ':units length 0.45' on one line is legal too
            else:
                continue
        if st.section in _SECTION_LINES:
            _SECTION_LINES[st.section](st, lineno, tok)
    if st.bone is not None:
        raise ValueError(f"{path}:{len(lines)}: bone {st.bone.get('name', '?')!r}: file truncated inside a bone block")
    if not st.bones:
        raise ValueError(f"{path}:{len(lines)}: bonedata: no bones found")
    if st.root_order is None:
        raise ValueError(f"{path}:{len(lines)}: root order: missing ':root' 'order' line")
    order, parents = _bone_order(path, st.bones, st.children)
    bones = st.bones
    ang = 1.0 if st.radians else np.pi / 180.0
    axes = []
    for name in order:
        vals, ax_order = bones[name]["axis"]
        axes.append(compose_extrinsic(ax_order.lower(), np.array(vals) * ang))
    root_axis = compose_extrinsic(st.root_axis_order.lower(), np.array(st.root_orient) * ang)
    return Skeleton(
        name=Path(path).stem,
        bones=tuple(order),
        parents=tuple(parents),
        directions=np.array([bones[n]["direction"] for n in order]),
        lengths=np.array([bones[n]["length"] for n in order]),
        axes=np.array(axes),
        dofs=tuple(bones[n].get("dof", ()) for n in order),
        root_order=st.root_order,
        root_axis=root_axis,
        unit=INCH / st.unit_len,
        radians=st.radians,
        source=path,
    )


def check_joint_bones(skel: Skeleton):
    """Raise ValueError naming the file if a bone the 15-joint mapping needs is absent."""
    missing = sorted({b for b, _ in JOINT_BONES.values()} - set(skel.bones))
    if missing:
        raise ValueError(
            f"{skel.source}: bonedata: missing bone(s) {', '.join(missing)} needed for the 15-joint mapping"
        )


class AMC(NamedTuple):
    """Raw AMC values: root (T,len(root_order)), bones {name: (T,n_dof)}, angles in rad."""

    root: np.ndarray
    values: dict[str, np.ndarray]
    source: str


@dataclasses.dataclass
class _AmcParse:
    """What `read_amc` has read so far: the values of every frame (bone -> values), the
    line each frame starts on, the frame being read, the bones of the first frame, the
    first frame's number and the angle unit."""

    path: str
    skel: Skeleton
    ndof: dict
    degrees: bool
    frames: list = dataclasses.field(default_factory=list)
    frame_line: list = dataclasses.field(default_factory=list)
    current: dict | None = None
    bone_set: set | None = None
    first_num: int | None = None


def _close_frame(st: _AmcParse, end_line) -> None:
    """Check the frame just read lists the bones of the first frame (the first: that it
    has a root line); end_line None: it ends the file."""
    if st.current is None:
        return
    path, frames = st.path, st.frames
    have = set(st.current)
    if st.bone_set is None:
        if "root" not in have:
            raise ValueError(f"{path}:{st.frame_line[-1]}: frame {len(frames)}: no 'root' line")
        st.bone_set = have
    elif have != st.bone_set:
        lack = sorted(st.bone_set - have)
        extra = sorted(have - st.bone_set)
        what = f"missing bone(s) {', '.join(lack)}" if lack else f"bone(s) {', '.join(extra)} not in frame 1"
        trunc = " (file truncated?)" if end_line is None else ""
        raise ValueError(f"{path}:{st.frame_line[-1]}: frame {len(frames)}: {what}{trunc}")


def _amc_line(st: _AmcParse, lineno: int, line: str) -> None:
    """One stripped AMC line: a comment, a header keyword, a frame number or a bone's values."""
    path, skel, ndof = st.path, st.skel, st.ndof
    if not line or line.startswith("#"):
        return
    if line.startswith(":"):
        if st.current is not None:
            raise ValueError(f"{path}:{lineno}: header: keyword {line.split()[0]!r} after the first frame")
        kw = line.split()[0].upper()
        if kw == ":RADIANS":
            st.degrees = False
        elif kw == ":DEGREES":
            st.degrees = True
        return
    tok = line.split()
    if len(tok) == 1 and tok[0].isascii() and tok[0].isdigit():  # str.isdigit alone takes '²'
        _close_frame(st, lineno)
        num = int(tok[0])
        expect = len(st.frames) + (st.first_num if st.first_num is not None else num)
        if st.first_num is None:
            st.first_num = num
        if num != expect:
            raise ValueError(f"{path}:{lineno}: frame number: expected {expect}, got {num}")
        st.current = {}
        st.frames.append(st.current)
        st.frame_line.append(lineno)
        return
    name = tok[0]
    if st.current is None:
        raise ValueError(f"{path}:{lineno}: frame number: expected a frame number before {name!r}")
    if name not in ndof:
        raise ValueError(f"{path}:{lineno}: bone {name!r}: unknown bone (not in {skel.source})")
    if name in st.current:
        raise ValueError(f"{path}:{lineno}: bone {name!r}: listed twice in frame {len(st.frames)}")
    if len(tok) - 1 != ndof[name]:
        # the count comes from the skeleton: name it, the fault may be in either file
        raise ValueError(
            f"{path}:{lineno}: bone {name!r}: expected {ndof[name]} value(s) (its "
            f"{'root order' if name == 'root' else 'dof'} line in {skel.source}), "
            f"got {len(tok) - 1}"
        )
    st.current[name] = floats(path, lineno, f"bone {name!r}", tok[1:])


def read_amc(path: str | os.PathLike, skel: Skeleton) -> AMC:
    """Parse an AMC file for ``skel``.  Raises ValueError naming file, line and field.

    Every frame must be numbered one more than the previous and list the same bones as
    the first frame, each with as many values as its ``dof`` line; bones with DOFs that
    the file never lists stay at zero."""
    path = str(path)
    lines = read_lines(path)
    ndof = {b: len(d) for b, d in zip(skel.bones, skel.dofs)}
    ndof["root"] = len(skel.root_order)
    st = _AmcParse(path, skel, ndof, degrees=not skel.radians)
    for lineno, raw in enumerate(lines, 1):
        try:
            _amc_line(st, lineno, raw.strip())
        except ValueError as exc:  # about the last line of a file without its final line break: say it may be cut
            hint = cut_hint(lines, lineno)
            if hint and f":{lineno}:" in str(exc) and "truncated" not in str(exc):
                raise ValueError(f"{exc}{hint}") from None
            raise
    frames = st.frames
    if not frames:
        raise ValueError(f"{path}:{len(lines)}: motion: no frames")
    _close_frame(st, None)
    scale = np.pi / 180.0 if st.degrees else 1.0
    root = np.array([f["root"] for f in frames], dtype=np.float64)
    rot_cols = [i for i, c in enumerate(skel.root_order) if c.startswith("r")]
    root[:, rot_cols] *= scale
    values = {}
    for b, n in zip(skel.bones, skel.dofs):
        if not n:
            continue
        if b in st.bone_set:
            values[b] = np.array([f[b] for f in frames], dtype=np.float64) * scale
        else:
            values[b] = np.zeros((len(frames), len(n)))
    return AMC(root=root, values=values, source=path)


def bone_transforms(skel: Skeleton, amc: AMC):
    """Forward kinematics over all frames at once (Acclaim semantics, module docstring).

    Returns (rotations (T,B,3,3) world rotation W of every bone, starts (T,B,3),
    ends (T,B,3), root translation (T,3)), positions in metres, world frame (Y up)."""
    T = amc.root.shape[0]
    order = skel.root_order
    trans = np.zeros((T, 3))
    for i, c in enumerate(order):
        if c.startswith("t"):
            trans[:, "xyz".index(c[1])] = amc.root[:, i] * skel.unit
    r_axes = [c[1] for c in order if c.startswith("r")]
    r_vals = amc.root[:, [i for i, c in enumerate(order) if c.startswith("r")]]
    C = skel.root_axis
    root_rot = C @ compose_extrinsic(r_axes, r_vals) @ C.T
    B = len(skel.bones)
    W = np.empty((T, B, 3, 3))
    starts = np.empty((T, B, 3))
    ends = np.empty((T, B, 3))
    for b, (name, par) in enumerate(zip(skel.bones, skel.parents)):
        C = skel.axes[b]
        dof = skel.dofs[b]
        if dof:
            M = compose_extrinsic([d[1] for d in dof], amc.values[name])
            L = C @ M @ C.T  # C is a rotation: C⁻¹ = Cᵀ
        else:
            L = np.broadcast_to(np.eye(3), (T, 3, 3))
        if par < 0:
            W[:, b] = root_rot @ L
            starts[:, b] = trans
        else:
            W[:, b] = W[:, par] @ L
            starts[:, b] = ends[:, par]
        seg = skel.directions[b] * skel.lengths[b] * skel.unit
        ends[:, b] = starts[:, b] + W[:, b] @ seg
    return W, starts, ends, trans


def joints_from_bones(skel: Skeleton, starts, ends):
    """The 15 joints of the body model from bone starts/ends (T,B,3) -> (T,15,3)."""
    check_joint_bones(skel)
    idx = {n: i for i, n in enumerate(skel.bones)}
    T = starts.shape[0]
    out = np.empty((T, body.N_JOINTS, 3))
    for joint, (bone, frac) in JOINT_BONES.items():
        b = idx[bone]
        out[:, body.JOINT_INDEX[joint]] = (1.0 - frac) * starts[:, b] + frac * ends[:, b]
    out[:, body.PELVIS] = 0.5 * (out[:, body.L_HIP] + out[:, body.R_HIP])
    out[:, body.NECK] = 0.5 * (out[:, body.L_SHOULDER] + out[:, body.R_SHOULDER])
    return out


def load_world_joints(path, skeleton=None):
    """World-frame joints (T,15,3) metres of an AMC file and its skeleton (a path; None:
    the one beside it, `asf_paths.skeleton_path`)."""
    asf = Path(skeleton) if skeleton is not None else skeleton_path(path)
    if asf.is_dir():
        raise ValueError(f"{path}: skeleton {asf} is a directory, not an ASF file")
    if not asf.is_file():
        raise FileNotFoundError(f"{path}: skeleton {asf}: no such ASF file")
    skel = read_asf(asf)
    check_joint_bones(skel)
    amc = read_amc(path, skel)
    _, starts, ends, _ = bone_transforms(skel, amc)
    return joints_from_bones(skel, starts, ends)
