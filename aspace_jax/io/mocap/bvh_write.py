"""BVH export of the 15-joint body: `write_bvh`.

The file is one that `mocap.load_world` / `mocap.load` (the `bvh` reader) reads back to
the same joints.  By default it uses the CMU "cgspeed" joint names (LeftUpLeg,
LeftLeg, LeftFoot, LeftArm, LeftForeArm, LeftHand, Head and their right twins) and,
since a BVH joint has one rotation for all its children, a joint of its own for every
limb leaving a branching point, with zero offset from it, as the CMU conversions have:

    Hips (root: pelvis)
      LHipJoint -> LeftUpLeg (l_hip) -> LeftLeg (l_knee) -> LeftFoot (l_heel)
      RHipJoint -> RightUpLeg -> RightLeg -> RightFoot
      LowerBack -> Spine (neck)
                     Neck -> Head (half-way along the neck limb; End Site one neck
                             length beyond it, so its middle — the reader's head — is
                             the head joint)
                     LeftShoulder -> LeftArm (l_shoulder) -> LeftForeArm -> LeftHand
                     RightShoulder -> RightArm -> RightForeArm -> RightHand

The rest pose is a T-pose facing +Z with Y up and the subject's left along +X, as in
the CMU conversions; each offset is the corresponding distance in the first frame
along its fixed rest axis.  In every frame the joint at a limb's start is rotated, in
its parent's frame, by the smallest rotation that turns the rest offset onto the
current limb (channels ``Zrotation Yrotation Xrotation``, degrees, R = Rz·Ry·Rx), and the
root (6 channels) carries the pelvis position; every other joint has rotation channels
only, its OFFSET carrying its bone vector.  A limb whose length changes during the
sequence (in motion capture the spine flexes, so pelvis-to-neck and neck-to-head are
not rigid) also has ``Xposition Yposition Zposition`` channels on its end joint holding
that joint's whole translation from its parent in each frame (the rest offset plus the
change of length along it), since position channels take the place of the OFFSET in
the BVH readers (MotionBuilder, Blender, bvhio, and `bvh`); ``rigid=True`` leaves them out.

What is kept: every joint position (to the printed precision, far below 1 mm), with
the pelvis and neck as the midpoints of the hips and of the shoulders — how the reader
(and the body model) defines them; an input whose pelvis or neck lies elsewhere reads
back with the midpoints.  With ``rigid=True`` each limb keeps the first frame's length
and its own direction.

Units: positions and offsets are by default in the CMU/cgspeed unit of
`bvh.CGSPEED_SCALE` metres, which the reader infers from the leg length of an adult
(a BVH file has no field to declare its unit); ``units=`` ('cm', 'm', 'mm', 'in',
'cgspeed') or ``scale=`` (metres per unit) writes another.

Conventions: ``convention=`` writes the joint names of another naming convention of
`conventions` (asf: root, lfemur, ltibia …; xsens: LeftUpperLeg …; thigh: LeftThigh …;
mixamo: the cmu names behind ``mixamorig:``), ``prefix=`` puts a prefix before every
name (``Character1_``), and ``up="z"`` writes a Z-up file (the whole hierarchy turned
by the change of basis (x, y, z) -> (x, −z, y), so the rest pose stands along +Z).
The reader detects each of them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from aspace_jax.core import body
from aspace_jax.core.files import atomic_write
from aspace_jax.io.mocap import conventions
from aspace_jax.io.mocap.bvh import CGSPEED_SCALE
from aspace_jax.io.text import ABSURD

# Shortest limb (m) that still has a direction; shorter ones cannot be aimed.
MIN_LIMB = 1e-9
# A limb whose length changes by more than this (m) over the sequence gets position
# channels on its end joint (see `write_bvh`); rigid skeletons stay rotation-only.
LENGTH_TOL = 1e-7

_X, _Y = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])


class _Joint(NamedTuple):
    name: str
    parent: str | None
    at: str  # the skeleton point the joint sits at
    rest_axis: np.ndarray  # direction of its offset from the parent in the rest pose
    aim: str | None  # where the limb it turns ends (None: no rotation of its own); its one
    # child with a non-zero rest offset is the one that moves with it
    end_site: str | None = None  # 'zero' or 'neck' (Head): its End Site offset


# File (depth-first) order.  Points: the 15 joints plus 'pelvis' / 'neck' re-derived as
# midpoints and 'head_base' half-way from the neck to the head.
_SKELETON: tuple[_Joint, ...] = (
    _Joint("Hips", None, "pelvis", np.zeros(3), None),
    _Joint("LHipJoint", "Hips", "pelvis", np.zeros(3), "l_hip"),
    _Joint("LeftUpLeg", "LHipJoint", "l_hip", _X, "l_knee"),
    _Joint("LeftLeg", "LeftUpLeg", "l_knee", -_Y, "l_heel"),
    _Joint("LeftFoot", "LeftLeg", "l_heel", -_Y, None, "zero"),
    _Joint("RHipJoint", "Hips", "pelvis", np.zeros(3), "r_hip"),
    _Joint("RightUpLeg", "RHipJoint", "r_hip", -_X, "r_knee"),
    _Joint("RightLeg", "RightUpLeg", "r_knee", -_Y, "r_heel"),
    _Joint("RightFoot", "RightLeg", "r_heel", -_Y, None, "zero"),
    _Joint("LowerBack", "Hips", "pelvis", np.zeros(3), "neck"),
    _Joint("Spine", "LowerBack", "neck", _Y, None),
    _Joint("Neck", "Spine", "neck", np.zeros(3), "head"),
    _Joint("Head", "Neck", "head_base", _Y, None, "neck"),
    _Joint("LeftShoulder", "Spine", "neck", np.zeros(3), "l_shoulder"),
    _Joint("LeftArm", "LeftShoulder", "l_shoulder", _X, "l_elbow"),
    _Joint("LeftForeArm", "LeftArm", "l_elbow", _X, "l_wrist"),
    _Joint("LeftHand", "LeftForeArm", "l_wrist", _X, None, "zero"),
    _Joint("RightShoulder", "Spine", "neck", np.zeros(3), "r_shoulder"),
    _Joint("RightArm", "RightShoulder", "r_shoulder", -_X, "r_elbow"),
    _Joint("RightForeArm", "RightArm", "r_elbow", -_X, "r_wrist"),
    _Joint("RightHand", "RightForeArm", "r_wrist", -_X, None, "zero"),
)

# The limb (body.LIMB_NAMES, or a half limb) a joint aims, for error messages.
_AIM_LIMB = {
    "LHipJoint": "hip (pelvis to l_hip)",
    "RHipJoint": "hip (pelvis to r_hip)",
    "LeftUpLeg": "l_thigh",
    "LeftLeg": "l_leg",
    "RightUpLeg": "r_thigh",
    "RightLeg": "r_leg",
    "LowerBack": "torso",
    "Neck": "neck",
    "LeftShoulder": "shoulder (neck to l_shoulder)",
    "RightShoulder": "shoulder (neck to r_shoulder)",
    "LeftArm": "l_arm",
    "LeftForeArm": "l_forearm",
    "RightArm": "r_arm",
    "RightForeArm": "r_forearm",
}


def _points(joints):
    """Named skeleton points (T,3) of joints (T,15,3)."""
    pts = {name: joints[:, i] for i, name in enumerate(body.JOINTS)}
    pts["pelvis"] = 0.5 * (pts["l_hip"] + pts["r_hip"])
    pts["neck"] = 0.5 * (pts["l_shoulder"] + pts["r_shoulder"])
    pts["head_base"] = 0.5 * (pts["neck"] + pts["head"])
    return pts


def _align(a, b):
    """Smallest rotations turning unit vector a (3,) onto unit vectors b (T,3) -> (T,3,3).

    The product of two reflections: across the plane normal to a (a -> −a), then across
    the plane normal to h = a + b (−a -> b).  It stays accurate up to b = −a, where h
    vanishes and any h normal to a does (a half turn about it)."""
    h = a[None, :] + b
    n = np.linalg.norm(h, axis=-1, keepdims=True)
    e = np.eye(3)[np.argmin(np.abs(a))]  # the axis least aligned with a
    perp = np.cross(a, e)
    perp /= np.linalg.norm(perp)
    h = np.where(n > 1e-6, h / np.maximum(n, 1e-300), perp)
    ref_h = np.eye(3) - 2.0 * h[:, :, None] * h[:, None, :]
    ref_a = np.eye(3) - 2.0 * np.outer(a, a)
    return ref_h @ ref_a


def _euler_zyx(R):
    """Angles (T,3) degrees (z, y, x) with R = Rz(z)·Ry(y)·Rx(x).  R (T,3,3)."""
    cy = np.hypot(R[:, 0, 0], R[:, 1, 0])
    y = np.arctan2(-R[:, 2, 0], cy)
    lock = cy < 1e-9  # y = ±90°: only z ± x is defined; take z = 0
    z = np.where(lock, 0.0, np.arctan2(R[:, 1, 0], R[:, 0, 0]))
    x = np.where(lock, np.arctan2(-R[:, 1, 2], R[:, 1, 1]), np.arctan2(R[:, 2, 1], R[:, 2, 2]))
    return np.rad2deg(np.stack([z, y, x], axis=-1))


def _check(joints, fps, scale):
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (body.N_JOINTS, 3) or j.shape[0] == 0:
        raise ValueError(f"write_bvh: joints must have shape (T,15,3) with T >= 1, got {j.shape}")
    if not np.isfinite(j).all():
        t = int(np.argwhere(~np.isfinite(j))[0, 0])
        raise ValueError(f"write_bvh: joints: frame {t} has non-finite values (a BVH has no missing joints)")
    for name, v in (("fps", fps), ("scale", scale)):
        if (
            isinstance(v, bool)
            or not isinstance(v, (int, float, np.integer, np.floating))
            or not math.isfinite(float(v))
            or not float(v) > 0
        ):
            raise ValueError(f"write_bvh: {name} must be a positive number, got {v!r}")
    big = float(np.abs(j).max()) / float(scale)
    if big > ABSURD:
        raise ValueError(
            f"write_bvh: joints reach {big:.3g} file units (scale {scale} m per unit); the "
            f"reader refuses values beyond {ABSURD:g}"
        )
    return j


def _fmt(v) -> str:
    # 8 decimals: below 1e-9 m per cgspeed unit and 1e-10 rad per degree, far under 1 mm;
    # + 0.0 so that a rounded -0.0 prints as 0
    return f"{round(float(v), 8) + 0.0:.8f}"


def _file_scale(scale, units) -> float:
    """Metres per file unit from ``scale`` or ``units`` (default the cgspeed unit)."""
    if scale is not None and units is not None:
        raise ValueError("write_bvh: give scale= (metres per unit) or units=, not both")
    if units is not None:
        scale = conventions.unit_scale(units, "write_bvh: ")[1]
    elif scale is None:
        scale = CGSPEED_SCALE
    return scale


def _naming(convention: str, prefix):
    """(the convention's renaming of the writer's joint names, the prefix) to write."""
    if convention not in conventions.CONVENTIONS:
        raise ValueError(
            f"write_bvh: convention: unknown {convention!r} (expected {', '.join(conventions.CONVENTIONS)})"
        )
    conv = conventions.CONVENTIONS[convention]
    pre = conv.write_prefix if prefix is None else prefix
    if not isinstance(pre, str) or any(c.isspace() or c in "{}" for c in pre):
        raise ValueError(f"write_bvh: prefix: expected a string without spaces or braces, got {pre!r}")
    return conv.write_names, pre


def _length_tol(joints, j) -> float:
    """The change of length (m) that makes a limb stretch: `LENGTH_TOL`, or for joints of
    less precision than float64 (float32, as JAX computes them) 16 roundings of the
    largest coordinate, |Δl| ≤ 16·eps·max|x| (2e-6 m at 1 m), which rigid limbs stay within."""
    dt = np.asarray(joints).dtype
    eps = float(np.finfo(dt).eps) if np.issubdtype(dt, np.floating) else 0.0
    return max(LENGTH_TOL, 16.0 * eps * float(np.abs(j).max()))


def _rest_offsets(pts, scale: float, rigid: bool, tol: float = LENGTH_TOL):
    """Rest offsets (3,) of every joint (file units): the first frame's distance from its
    parent's point along its rest axis; and the position channels (T,3) of the joints
    ending a limb whose length changes (none when ``rigid``): the rest offset plus the
    change of the limb's length along it, the joint's whole translation in each frame.
    A limb changes length when it does so by more than ``tol`` m (`_length_tol`)."""
    by_name = {jt.name: jt for jt in _SKELETON}
    offsets = {}
    stretch = {}  # joint -> (T,3) position channels (file units, in place of the OFFSET)
    for jt in _SKELETON:
        offsets[jt.name] = np.zeros(3)
        if jt.parent is None or not jt.rest_axis.any():
            continue
        par = by_name[jt.parent]
        d0 = float(np.linalg.norm(pts[jt.at][0] - pts[par.at][0]))
        if d0 < MIN_LIMB:
            raise ValueError(
                f"write_bvh: frame 0: limb {_AIM_LIMB[par.name]} has zero length; its rest offset has no direction"
            )
        offsets[jt.name] = jt.rest_axis * d0 / scale
        # the length that matters is the whole aimed limb's (for Head: neck to head, of
        # which Head sits half-way in the rest pose)
        L = np.linalg.norm(pts[par.aim] - pts[par.at], axis=-1)
        if not rigid and float(np.abs(L - L[0]).max()) > tol:
            stretch[jt.name] = offsets[jt.name] + (L - L[0])[:, None] * jt.rest_axis / scale
    return offsets, stretch


def _end_sites(pts, scale: float) -> dict:
    """End Site offsets (3,) (file units) of the joints that end the hierarchy."""
    end_sites = {}
    for jt in _SKELETON:
        if jt.end_site == "zero":
            end_sites[jt.name] = np.zeros(3)  # the body has no toes or fingers
        elif jt.end_site == "neck":
            # Head sits half-way along the neck limb; the reader's head is Head plus half
            # the End Site offset, so the End Site is one neck length further up
            end_sites[jt.name] = _Y * float(np.linalg.norm(pts["head"][0] - pts["neck"][0])) / scale
    return end_sites


def _local_rotations(pts, T: int) -> dict:
    """Every joint's rotation (T,3,3) in its parent's frame, parent before child: a joint
    with an aim turns its moving child's rest offset onto the current limb."""
    children = {jt.name: [c for c in _SKELETON if c.parent == jt.name] for jt in _SKELETON}
    moving = {jt.name: next(c for c in children[jt.name] if c.rest_axis.any()) for jt in _SKELETON if jt.aim}
    world = {}
    local = {}
    eye = np.broadcast_to(np.eye(3), (T, 3, 3))
    for jt in _SKELETON:
        Wp = world[jt.parent] if jt.parent else eye
        if jt.aim is None:
            R = eye
        else:
            d = pts[jt.aim] - pts[jt.at]
            n = np.linalg.norm(d, axis=-1)
            if np.any(n < MIN_LIMB):
                t = int(np.argmax(n < MIN_LIMB))
                raise ValueError(
                    f"write_bvh: frame {t}: limb {_AIM_LIMB[jt.name]} has zero length; it has no direction"
                )
            target = np.einsum("tji,tj->ti", Wp, d / n[:, None])  # Wpᵀ d: in the parent's frame
            R = _align(moving[jt.name].rest_axis, target)
        local[jt.name] = R
        world[jt.name] = Wp @ R
    return local


class _Layout(NamedTuple):
    """What `_emit` writes: the file's names of the joints, the change of basis C (world
    Y-up -> file axes), metres per unit, the skeleton points (T,3), rest offsets, position
    channels, End Sites and local rotations of every joint; children by parent."""

    names: dict
    C: np.ndarray
    scale: float
    pts: dict
    offsets: dict
    stretch: dict
    end_sites: dict
    local: dict
    children: dict


def _emit(jt: _Joint, depth: int, lay: _Layout, lines: list, cols: list) -> None:
    """The hierarchy lines of ``jt`` and its children, appended to ``lines``; their frame
    columns (T,k), in file order, appended to ``cols``."""
    ind = "  " * depth
    C = lay.C
    # a change of basis C turns every vector (v -> C v) and rotation (R -> C R Cᵀ)
    if jt.parent is None:
        lines.append(f"{ind}ROOT {lay.names[jt.name]}")
        chans = "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"
        cols.append(lay.pts[jt.at] @ C.T / lay.scale)
    elif jt.name in lay.stretch:
        lines.append(f"{ind}JOINT {lay.names[jt.name]}")
        chans = "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"
        cols.append(lay.stretch[jt.name] @ C.T)
    else:
        lines.append(f"{ind}JOINT {lay.names[jt.name]}")
        chans = "CHANNELS 3 Zrotation Yrotation Xrotation"
    cols.append(_euler_zyx(C @ lay.local[jt.name] @ C.T))
    lines.extend([ind + "{", f"{ind}  OFFSET {' '.join(map(_fmt, C @ lay.offsets[jt.name]))}", f"{ind}  {chans}"])
    for c in lay.children[jt.name]:
        _emit(c, depth + 1, lay, lines, cols)
    if jt.name in lay.end_sites:
        lines.extend(
            [
                f"{ind}  End Site",
                f"{ind}  {{",
                f"{ind}    OFFSET {' '.join(map(_fmt, C @ lay.end_sites[jt.name]))}",
                f"{ind}  }}",
            ]
        )
    lines.append(ind + "}")


def write_bvh(
    path,
    joints,
    fps: float,
    scale: float | None = None,
    rigid: bool = False,
    *,
    convention: str = "cmu",
    prefix: str | None = None,
    units: str | None = None,
    up: str = "y",
) -> None:
    """Write joints (T,15,3) metres (world frame, Y up, order `body.JOINTS`) at ``fps``
    frames per second as a BVH file (module docstring: skeleton, rest pose, units).

    The root has 6 channels; limbs of constant length are rotation-only, their OFFSETs
    the bone vectors.  A limb whose length changes over the sequence by more than
    `LENGTH_TOL` m (float32 joints: by more than their rounding, 16·eps·max|x|; motion
    capture: the spine flexes, so pelvis-to-neck is not rigid, nor is neck-to-head)
    also gets ``Xposition Yposition Zposition`` channels on its end joint, holding its
    whole translation from its parent (which replaces the OFFSET in a BVH reader), so
    the joints read back exactly whatever the input.
    rigid=True leaves those channels out: every limb keeps the first frame's length
    and its own direction.

    scale: metres per file unit, or units: a unit name of `conventions.UNITS` (default
    the cgspeed unit, `bvh.CGSPEED_SCALE`).  convention: joint names of that convention
    (`conventions.CONVENTIONS`), prefix: before every name (default the convention's,
    'mixamorig:' for mixamo), up: 'y' or 'z' (module docstring).  ValueError for a wrong
    shape, non-finite joints, a non-positive fps or scale, an unknown unit, convention
    or up axis, or a limb of zero length (< `MIN_LIMB`, no direction; frame and limb
    named).  Written all at once (`files.atomic_write`).
    """

    scale = _file_scale(scale, units)
    renames, pre = _naming(convention, prefix)
    up = conventions.check_up(up, "write_bvh: ")
    C = np.eye(3) if up == "y" else conventions.Z_TO_Y.T  # world Y-up -> file axes
    j = _check(joints, fps, scale)
    T = j.shape[0]
    pts = _points(j)
    offsets, stretch = _rest_offsets(pts, scale, rigid, _length_tol(joints, j))
    end_sites = _end_sites(pts, scale)
    local = _local_rotations(pts, T)
    lay = _Layout(
        names={jt.name: pre + renames.get(jt.name, jt.name) for jt in _SKELETON},
        C=C,
        scale=scale,
        pts=pts,
        offsets=offsets,
        stretch=stretch,
        end_sites=end_sites,
        local=local,
        children={jt.name: [c for c in _SKELETON if c.parent == jt.name] for jt in _SKELETON},
    )
    lines = ["HIERARCHY"]
    cols = []
    _emit(_SKELETON[0], 0, lay, lines, cols)
    values = np.concatenate(cols, axis=1)  # (T, channels) in file order
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {1.0 / float(fps):.10f}"]
    lines += [" ".join(map(_fmt, row)) for row in values]
    text = "\n".join(lines) + "\n"
    atomic_write(path, lambda fh: fh.write(text.encode("ascii")))
