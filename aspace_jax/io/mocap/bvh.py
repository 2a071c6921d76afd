"""BVH (Biovision hierarchy) reader and forward kinematics (§3.4).

Conventions (those of the common BVH readers and of the CMU "cgspeed" conversions):
- a joint's local transform is a translation t followed by its rotation channels
  composed in the order they are listed, as intrinsic rotations (``Zrotation Yrotation
  Xrotation`` -> R = Rz·Ry·Rx); world = parent_world · local.  t is the OFFSET, except
  that a position channel, when the joint has one, *replaces* the matching component of
  the OFFSET (``Xposition`` gives t_x, and so on), for the root and for every other
  joint, as MotionBuilder, Blender and bvhio read them: files exported from game tools
  (the Bandai Namco dataset) repeat each joint's offset in its position channels, and
  adding the two would double every bone.  The CMU/cgspeed files carry position
  channels on the root only, whose OFFSET is zero, so both readings agree there;
- a joint's position is the origin of its world transform; angles are degrees;
- joint names: one of the built-in conventions of `conventions` (CMU LeftUpLeg …, ASF
  lfemur …, Mixamo, Xsens, the LeftThigh family, 3ds Max Biped LeftHip …, Bandai Namco
  UpperLeg_L …), detected from the names, or a user
  joint map; the body joint is the origin of its mapped joint (LeftUpLeg: l_hip,
  LeftLeg: l_knee, LeftFoot: the ankle l_heel, LeftArm, LeftForeArm, LeftHand: shoulder,
  elbow, wrist), the head is Head + half the offset of its End Site (or first child);
- units: a BVH does not declare one; given (``units=``: 'cm', 'm', 'mm', 'in',
  'cgspeed', or ``scale=`` metres per unit) or inferred from the leg length
  (`conventions.infer_units`; the CMU conversions are in the cgspeed unit, the CMU ASF
  length unit, 2.54/100/0.45 ≈ 0.056444 m, the same factor as the ASF/AMC reader);
- up axis: Y (the BVH norm) or Z, given (``up=``) or inferred from the legs and trunk
  (`conventions.infer_up`); the joints come out in the Y-up world frame.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

from aspace_jax.core import body
from aspace_jax.io.mocap import conventions
from aspace_jax.io.mocap.conventions import CGSPEED_SCALE
from aspace_jax.io.mocap.rotations import rotation
from aspace_jax.io.text import ABSURD, NON_FINITE, NON_NUMERIC, TOO_LARGE, cut_hint, floats, parse_number, read_lines

#: the CMU cgspeed names (`conventions.CONVENTIONS` holds every convention)
JOINT_NAMES: dict[str, str] = {
    "l_hip": "LeftUpLeg",
    "r_hip": "RightUpLeg",
    "l_knee": "LeftLeg",
    "r_knee": "RightLeg",
    "l_heel": "LeftFoot",
    "r_heel": "RightFoot",
    "l_shoulder": "LeftArm",
    "r_shoulder": "RightArm",
    "l_elbow": "LeftForeArm",
    "r_elbow": "RightForeArm",
    "l_wrist": "LeftHand",
    "r_wrist": "RightHand",
    "head": "Head",
}

_CHANNELS = {
    "xposition": ("t", 0),
    "yposition": ("t", 1),
    "zposition": ("t", 2),
    "xrotation": ("r", "x"),
    "yrotation": ("r", "y"),
    "zrotation": ("r", "z"),
}


class Hierarchy(NamedTuple):
    """A BVH hierarchy; joints in file (parent-before-child) order.

    offsets (J,3) file units; channels[j] = channel names of joint j; first_channel[j] its
    first column in a frame line; end_offset[j] = offset of its End Site or first child
    (None for a joint with neither)."""

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    first_channel: tuple[int, ...]
    end_offset: tuple
    n_channels: int
    root_line: int


def _tokens(lines, start, stop):
    out = []
    for lineno in range(start, stop):
        for t in lines[lineno].replace("{", " { ").replace("}", " } ").split():
            out.append((t, lineno + 1))
    return out


class _Cursor:
    """The hierarchy's (token, line) pairs with a read position, for `_parse_hierarchy`."""

    def __init__(self, path, lines, motion_idx):
        self.path, self.lines, self.motion_idx = path, lines, motion_idx
        self.toks = _tokens(lines, 0, motion_idx)
        self.pos = 0

    def err(self, msg, k=None) -> ValueError:
        """A ValueError naming the line of token ``k`` (default: the next one)."""
        toks = self.toks
        lineno = toks[min(k if k is not None else self.pos, len(toks) - 1)][1] if toks else 1
        return ValueError(f"{self.path}:{lineno}: {msg}")

    def take(self, expect=None, desc=None):
        """Next (token, line); ``expect`` is a keyword it must equal, ``desc`` names it."""
        if self.pos >= len(self.toks):
            ln = self.motion_idx + 1 if self.motion_idx < len(self.lines) else len(self.lines)
            raise ValueError(f"{self.path}:{ln}: HIERARCHY: file truncated (expected {expect or desc or 'more'})")
        t = self.toks[self.pos]
        if expect is not None and t[0].upper() != expect.upper():
            raise self.err(f"HIERARCHY: expected {expect!r}, got {t[0]!r}")
        self.pos += 1
        return t

    def floats(self, n, field):
        """The next ``n`` tokens as numbers (`text.floats`)."""
        out = []
        for _ in range(n):
            t, ln = self.take(desc=field)
            out.append(floats(self.path, ln, field, [t])[0])
        return out


class _Joints:
    """The joints parsed so far, in file order, and the frame columns they take."""

    def __init__(self):
        self.names, self.parents, self.offsets, self.channels, self.first, self.end = [], [], [], [], [], []
        self.ncol = 0


def _channels(cur: _Cursor, name_tok: str) -> tuple:
    """A joint's ``CHANNELS n name…`` line: the channel names, lower case."""
    path = cur.path
    t, ln = cur.take(desc="CHANNELS")
    if t.upper() != "CHANNELS":
        raise ValueError(f"{path}:{ln}: {name_tok}: expected 'CHANNELS', got {t!r}")
    nt, ln = cur.take(desc="channel count")
    if not (nt.isascii() and nt.isdigit()):  # str.isdigit alone takes '²', which int() refuses
        raise ValueError(f"{path}:{ln}: {name_tok} CHANNELS: count {nt!r} is not an integer")
    chans = []
    for _ in range(int(nt)):
        c, ln = cur.take(desc="channel name")
        if c.lower() not in _CHANNELS:
            raise ValueError(f"{path}:{ln}: {name_tok} CHANNELS: unknown channel {c!r}")
        chans.append(c.lower())
    if len(set(chans)) != len(chans):
        raise ValueError(f"{path}:{ln}: {name_tok} CHANNELS: repeated channel")
    return tuple(chans)


def _parse_joint(cur: _Cursor, js: _Joints, parent: int) -> None:
    """One ``ROOT`` / ``JOINT`` block (its name next), with its children, into ``js``."""
    path = cur.path
    name_tok, ln = cur.take(desc="joint name")
    if name_tok in js.names:
        raise ValueError(f"{path}:{ln}: joint name: duplicate joint {name_tok!r}")
    j = len(js.names)
    js.names.append(name_tok)
    js.parents.append(parent)
    cur.take("{")
    cur.take("OFFSET")
    js.offsets.append(cur.floats(3, f"{name_tok} OFFSET"))
    chans = _channels(cur, name_tok)
    js.channels.append(chans)
    js.first.append(js.ncol)
    js.ncol += len(chans)
    js.end.append(None)
    while True:
        t, ln = cur.take(desc="'}', 'JOINT' or 'End Site'")
        up = t.upper()
        if up == "}":
            return
        if up == "JOINT":
            child = len(js.names)
            _parse_joint(cur, js, j)
            if js.end[j] is None:
                js.end[j] = js.offsets[child]
        elif up == "END":
            cur.take("Site")
            cur.take("{")
            cur.take("OFFSET")
            off = cur.floats(3, f"{name_tok} End Site OFFSET")
            cur.take("}")
            if js.end[j] is None:
                js.end[j] = off
        else:
            raise ValueError(f"{path}:{ln}: {name_tok}: unexpected token {t!r}")


def _parse_hierarchy(path, lines, motion_idx) -> Hierarchy:
    """The ``HIERARCHY`` section, lines [0, motion_idx) of the file."""
    cur = _Cursor(path, lines, motion_idx)
    cur.take("HIERARCHY")
    _, root_line = cur.take("ROOT")
    js = _Joints()
    _parse_joint(cur, js, -1)
    if cur.pos != len(cur.toks):
        raise cur.err(f"HIERARCHY: unexpected {cur.toks[cur.pos][0]!r} after the root joint")
    return Hierarchy(
        names=tuple(js.names),
        parents=tuple(js.parents),
        offsets=np.array(js.offsets, dtype=np.float64),
        channels=tuple(js.channels),
        first_channel=tuple(js.first),
        end_offset=tuple(js.end),
        n_channels=js.ncol,
        root_line=root_line,
    )


class BVH(NamedTuple):
    """A parsed BVH file: hierarchy, frames (T, n_channels) raw values, frame time (s)."""

    hierarchy: Hierarchy
    frames: np.ndarray
    frame_time: float
    source: str


def read_bvh(path: str | os.PathLike) -> BVH:
    """Parse a BVH file.  Raises ValueError naming the file, line and field on bad input."""
    path = str(path)
    lines = read_lines(path)
    motion_idx = next((i for i, l in enumerate(lines) if l.strip().upper() == "MOTION"), None)
    if motion_idx is None:
        raise ValueError(f"{path}:{len(lines)}: MOTION: section missing (file truncated?)")
    hier = _parse_hierarchy(path, lines, motion_idx)
    rest = [(i + 1, l.strip()) for i, l in enumerate(lines) if i > motion_idx and l.strip()]
    if len(rest) < 2:
        raise ValueError(f"{path}:{len(lines)}: MOTION: missing 'Frames:' / 'Frame Time:' lines")
    (ln_f, l_f), (ln_t, l_t) = rest[0], rest[1]
    if not l_f.lower().startswith("frames:"):
        raise ValueError(f"{path}:{ln_f}: Frames: expected 'Frames: N', got {l_f[:40]!r}")
    nf = l_f.split(":", 1)[1].strip()
    if not (nf.isascii() and nf.isdigit()):
        raise ValueError(f"{path}:{ln_f}: Frames: {nf!r} is not a non-negative integer")
    n_frames = int(nf)
    if n_frames == 0:
        raise ValueError(f"{path}:{ln_f}: Frames: no frames")
    if not l_t.lower().startswith("frame time:"):
        raise ValueError(f"{path}:{ln_t}: Frame Time: expected 'Frame Time: dt', got {l_t[:40]!r}")
    dt_tok = l_t.split(":", 1)[1].split()
    if len(dt_tok) != 1:
        raise ValueError(f"{path}:{ln_t}: Frame Time: expected one number, got {len(dt_tok)} values")
    (dt,) = floats(path, ln_t, "Frame Time", dt_tok)
    if not dt > 0 or not np.isfinite(1.0 / dt):
        raise ValueError(f"{path}:{ln_t}: Frame Time: must be a positive number of seconds, got {dt_tok[0]!r}")
    data = rest[2:]
    if len(data) != n_frames:
        last = data[-1][0] if data else ln_t
        raise ValueError(
            f"{path}:{last}: Frames: header (line {ln_f}) says {n_frames} frames but the file "
            f"has {len(data)} frame lines" + (" (file truncated?)" if len(data) < n_frames else "")
        )
    split = [l.split() for _, l in data]
    for (ln, _), s in zip(data, split):
        if len(s) != hier.n_channels:
            raise ValueError(
                f"{path}:{ln}: frame values: expected {hier.n_channels} values, got {len(s)}" + cut_hint(lines, ln)
            )
    try:
        frames = np.array(split, dtype=np.float64)  # all frames at once; `parse_number` names a fault
    except ValueError:
        for (ln, _), s in zip(data, split):
            for k, t in enumerate(s):
                if parse_number(t, limit=None)[1] == NON_NUMERIC:
                    raise ValueError(
                        f"{path}:{ln}: frame values: {NON_NUMERIC} value {t!r} in column {k + 1}" + cut_hint(lines, ln)
                    ) from None
        raise  # pragma: no cover
    bad = ~np.isfinite(frames) | (np.abs(frames) > ABSURD)
    if bad.any():
        r, k = (int(i) for i in np.argwhere(bad)[0])
        kind = NON_FINITE if not np.isfinite(frames[r, k]) else TOO_LARGE
        raise ValueError(f"{path}:{data[r][0]}: frame values: {kind} value {split[r][k]!r} in column {k + 1}")
    return BVH(hierarchy=hier, frames=frames, frame_time=dt, source=path)


def joint_transforms(bvh: BVH, scale: float = CGSPEED_SCALE):
    """World rotations (T,J,3,3) and origins (T,J,3) (metres) of every joint, all frames.

    Joint j: t_j = OFFSET_j with each component that a position channel gives replaced by
    that channel's value; W_j = W_parent · R_j (R_j its rotation channels, intrinsic, in
    file order), P_j = P_parent + W_parent · t_j · scale (the root: W = R, P = t · scale)."""
    h = bvh.hierarchy
    F = bvh.frames
    T, J = F.shape[0], len(h.names)
    R = np.empty((T, J, 3, 3))
    P = np.empty((T, J, 3))
    for j in range(J):
        t = np.broadcast_to(h.offsets[j], (T, 3)).copy()
        rot = np.broadcast_to(np.eye(3), (T, 3, 3))
        for k, c in enumerate(h.channels[j]):
            kind, ax = _CHANNELS[c]
            col = F[:, h.first_channel[j] + k]
            if kind == "t":
                t[:, ax] = col  # the channel replaces the OFFSET's component (module docstring)
            else:
                rot = rot @ rotation(ax, np.deg2rad(col))  # intrinsic: post-multiply
        t *= scale
        par = h.parents[j]
        if par < 0:
            R[:, j], P[:, j] = rot, t
        else:
            R[:, j] = R[:, par] @ rot
            P[:, j] = P[:, par] + np.einsum("tij,tj->ti", R[:, par], t)
    return R, P


class BVHJoints(NamedTuple):
    """The 15 joints of a BVH and how they were found: joints (T,15,3) metres, Y-up
    world frame (NaN for a joint a user joint map leaves out); convention, prefix and
    names (body joint -> file joint) from `conventions`; units (name) and scale (metres
    per unit) with units_inferred; up ('y' or 'z') with up_inferred; missing joints."""

    joints: np.ndarray
    convention: str
    prefix: str
    names: dict
    units: str
    scale: float
    units_inferred: bool
    up: str
    up_inferred: bool
    missing: tuple


def match_names(bvh: BVH, joint_map=None) -> conventions.Match:
    """The convention (or ``joint_map``: dict or TOML path) mapping this file's joints."""
    h = bvh.hierarchy
    where = f"{bvh.source}:{h.root_line}: HIERARCHY: "
    if joint_map is not None:
        return conventions.user_match(h.names, joint_map, where)
    return conventions.detect(h.names, where)


def read_joints(
    bvh: BVH, *, scale: float | None = None, units: str | None = None, up: str | None = None, joint_map=None
) -> BVHJoints:
    """The 15 joints of a parsed BVH (see `BVHJoints`, module docstring for the rules).

    scale (metres per unit) or units (a name of `conventions.UNITS`) fix the unit, else
    it is inferred from the leg length; up ('y'/'z') fixes the up axis, else inferred."""
    h = bvh.hierarchy
    where = f"{bvh.source}:{h.root_line}: "
    if scale is not None and units is not None:
        raise ValueError(f"{bvh.source}: give scale= (metres per unit) or units=, not both")
    m = match_names(bvh, joint_map)
    idx = {n: i for i, n in enumerate(h.names)}
    head_name = m.names.get("head")
    if head_name is not None and h.end_offset[idx[head_name]] is None:
        raise ValueError(f"{where}HIERARCHY: joint {head_name!r} has no End Site or child")
    R, P = joint_transforms(bvh, 1.0)  # file units: positions scale linearly with the unit
    out = np.full((P.shape[0], body.N_JOINTS, 3), np.nan)
    for joint, name in m.names.items():
        out[:, body.JOINT_INDEX[joint]] = P[:, idx[name]]
    if head_name is not None:
        k = idx[head_name]
        out[:, body.HEAD] = P[:, k] + R[:, k] @ (m.head_fraction * np.asarray(h.end_offset[k]))
    out[:, body.PELVIS] = 0.5 * (out[:, body.L_HIP] + out[:, body.R_HIP])
    out[:, body.NECK] = 0.5 * (out[:, body.L_SHOULDER] + out[:, body.R_SHOULDER])
    if scale is not None:
        if isinstance(scale, bool) or not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"{bvh.source}: scale: expected a positive number of metres per unit, got {scale!r}")
        unit, s, inferred = f"{float(scale):g} m", float(scale), False
    elif units is not None:
        (unit, s), inferred = conventions.unit_scale(units, f"{bvh.source}: "), False
    else:
        (unit, s), inferred = conventions.infer_units(conventions.leg_length(out)), True
    out *= s
    if up is None:
        up_axis, up_inferred = conventions.infer_up(out), True
    else:
        up_axis, up_inferred = conventions.check_up(up, f"{bvh.source}: "), False
    out = conventions.to_y_up(out, up_axis)
    return BVHJoints(out, m.convention, m.prefix, dict(m.names), unit, s, inferred, up_axis, up_inferred, m.missing)


def joints_from_bvh(bvh: BVH, scale: float | None = None, **kw):
    """The 15 joints (T,15,3) metres, Y-up world frame, of a parsed BVH (`read_joints`)."""
    return read_joints(bvh, scale=scale, **kw).joints


def fps_of(frame_time: float) -> float:
    """Frames per second; BVH frame times are printed rounded (0.008333 for 120 Hz), so a
    rate within 0.01 of an integer is taken as that integer."""
    fps = 1.0 / frame_time
    return float(round(fps)) if abs(fps - round(fps)) < 0.01 else fps
