"""Motion-capture import (§3.4): ASF/AMC, BVH, TRC and C3D files -> `Motion` (15 joints, metres).

`load` returns the performance frame of fig. 4.2; `load_world` the capture's
own world frame (Y up); `probe` the world-frame motion with how it was read (BVH naming
convention, marker set, units, up axis, joints found and missing).  All raise
ValueError naming file and line on malformed input and never return a partial motion;
a joint a file cannot give (a marker set without head markers) is NaN and listed by `probe`.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

from aspace_jax.core import body
from aspace_jax.io.mocap import asf_amc, bvh, conventions, marker_joints
from aspace_jax.io.mocap.frames import (
    Motion,
    Span,
    cycle_peaks,
    cycle_performances,
    cycles,
    heading_thigh_angle,
    mean_speed,
    mirror,
    motion_span,
    resample,
    to_performance_frame,
)
from aspace_jax.io.mocap.marker_joints import joints_from_markers
from aspace_jax.io.mocap.markers import Markers, load_markers

__all__ = [
    "Motion",
    "Markers",
    "Probe",
    "load",
    "load_world",
    "probe",
    "load_markers",
    "joints_from_markers",
    "to_performance_frame",
    "cycles",
    "cycle_performances",
    "cycle_peaks",
    "heading_thigh_angle",
    "mean_speed",
    "motion_span",
    "Span",
    "MOTION_TYPES",
    "conventions",
    "mirror",
    "resample",
]

AMC_FPS = 120.0  # CMU's capture rate; AMC files do not store one

#: the motion file types `load` reads
MOTION_TYPES = (".amc", ".bvh", ".trc", ".c3d")


class Probe(NamedTuple):
    """A motion file read with its description: motion (world frame, Y up); format
    ('amc', 'bvh', 'trc', 'c3d'); convention (BVH naming convention or joint map) or
    markerset (marker files), None otherwise; units (the file's unit) and whether it was
    inferred; up ('y'/'z') and whether inferred; found / missing (body joints);
    methods (joint -> how a marker file gives it); static (the calibration trial used)."""

    motion: Motion
    format: str
    convention: str | None
    markerset: str | None
    units: str
    units_inferred: bool
    up: str
    up_inferred: bool
    found: tuple
    missing: tuple
    methods: dict
    static: str | None


def _split(joints):

    have = np.isfinite(joints).all(axis=-1).any(axis=0)
    return (tuple(j for j, h in zip(body.JOINTS, have) if h), tuple(j for j, h in zip(body.JOINTS, have) if not h))


def find_static(path: str | os.PathLike) -> Path | None:
    """The one other file of the same type beside ``path`` whose name contains 'static'
    (the gait-lab habit of keeping the calibration trial with the walks), else None."""
    p = Path(path)
    cand = [q for q in sorted(p.parent.glob(f"*{p.suffix}")) if "static" in q.stem.lower() and q != p]
    return cand[0] if len(cand) == 1 else None


def _motion_only(joints, fps: float, path, trim: bool = True) -> np.ndarray:
    """The frames of a skeleton take that are motion (`frames.motion_span`), with a
    warning naming the file when end frames are cut (all of them when not ``trim``)."""
    if not trim:
        return joints
    span = motion_span(joints, fps)
    if span.reasons:
        warnings.warn(f"{path}: {'; '.join(span.reasons)}; reading frames {span.start}-{span.stop}", stacklevel=3)
    return joints[span.start : span.stop]


#: the options of `probe` each motion file type takes
_TAKES = {
    ".amc": {"skeleton"},
    ".bvh": {"scale", "units", "up", "joint_map"},
    ".trc": {"up", "markerset", "static"},
    ".c3d": {"up", "markerset", "static"},
}


def _motion_file(path) -> tuple[Path, str]:
    """(the path, its lower-case extension) of an existing motion file of `MOTION_TYPES`."""
    p = Path(path)
    ext = p.suffix.lower()
    if p.is_dir():
        raise ValueError(f"{p}: is a directory, not a motion file ({', '.join(MOTION_TYPES)})")
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such file")
    if ext not in MOTION_TYPES:
        raise ValueError(f"{p}: unknown motion file type {ext!r} (expected {', '.join(MOTION_TYPES)})")
    return p, ext


def _check_options(p: Path, ext: str, given: dict) -> None:
    """ValueError naming the options given (not None) that files of type ``ext`` do not take."""
    takes = _TAKES[ext]
    wrong = [k for k, v in given.items() if v is not None and k not in takes]
    if wrong:
        raise ValueError(
            f"{p}: {', '.join(f'{k}=' for k in wrong)} do(es) not apply to {ext} files "
            f"(they take {', '.join(sorted(takes))})"
        )


def _probe_markers(p: Path, ext: str, fps, up, markerset, static) -> Probe:
    """`probe` of a TRC or C3D file: its markers, the static trial, the joints solved."""
    mk = load_markers(p)
    static_mk = None
    beside = find_static(p) if static is None else None
    if markerset is None:
        # the set is chosen once, knowing whether a static trial can calibrate its clusters
        markerset = marker_joints.choose_markerset(mk, static not in (None, False) or beside is not None)
    if static not in (None, False):
        static_mk = load_markers(static)
    elif beside is not None and marker_joints.needs_static(mk, markerset):
        static_mk = load_markers(beside)
    r = marker_joints.solve_joints(mk, markerset, static_mk, up=up)
    hips = [j for j in ("l_hip", "r_hip") if j in r.missing]
    if hips:
        # the hips define the body's frame: say why they are missing before anything needs them
        raise ValueError(
            f"{p}: {' and '.join(hips)} missing with marker set {r.markerset}: "
            + "; ".join(f"{j} {r.methods[j]}" for j in hips)
        )
    m = Motion(joints=r.joints, fps=mk.rate if fps is None else float(fps), name=p.stem, source=str(p))
    found, missing = _split(r.joints)
    return Probe(
        m, ext[1:], None, r.markerset, mk.units, False, r.up, r.up_inferred, found, missing, dict(r.methods), r.static
    )


def probe(
    path: str | os.PathLike,
    skeleton: str | os.PathLike | None = None,
    *,
    fps: float | None = None,
    scale: float | None = None,
    units: str | None = None,
    up: str | None = None,
    joint_map=None,
    markerset=None,
    static=None,
    trim: bool = True,
) -> Probe:
    """Read a motion file into world-frame joints (T,15,3) m with its description (`Probe`).

    AMC: the skeleton is ``skeleton`` or the ASF beside the file (`asf_paths.skeleton_path`:
    ``<subject>.asf``, subject = name before the first '_', else the ``.asf`` with the
    longest name that begins the file's); fps defaults to 120 (CMU).  BVH: fps from ``Frame Time``; the
    naming convention detected or given by ``joint_map`` (dict or TOML path); ``scale``
    (metres per unit) or ``units`` ('cm', 'm', 'mm', 'in', 'cgspeed') else inferred from
    the leg length; ``up`` ('y'/'z') else inferred.  TRC/C3D: the marker set detected or
    given (``markerset``: shipped name or TOML path), ``static`` the static calibration
    trial (a path; None: the one file beside it named '*static*', if the set needs one;
    False: none), ``up`` as for BVH.  trim: cut the frames at either end of an AMC or BVH
    take that are not motion (a converter's T-pose, all-zero frames, a glitch of the
    pose; `frames.motion_span`), with a warning naming the file; False reads every frame."""
    p, ext = _motion_file(path)
    given = {"skeleton": skeleton, "scale": scale, "units": units, "up": up}
    given.update(joint_map=joint_map, markerset=markerset, static=static)
    _check_options(p, ext, given)
    # the AMC and BVH branches call _motion_only here: its warning names probe's caller
    if ext == ".amc":
        rate = AMC_FPS if fps is None else float(fps)
        joints = _motion_only(asf_amc.load_world_joints(p, skeleton), rate, p, trim)
        m = Motion(joints=joints, fps=rate, name=p.stem, source=str(p))
        found, missing = _split(joints)
        return Probe(m, "amc", None, None, "asf", False, "y", False, found, missing, {}, None)
    if ext == ".bvh":
        b = bvh.read_bvh(p)
        r = bvh.read_joints(b, scale=scale, units=units, up=up, joint_map=joint_map)
        rate = bvh.fps_of(b.frame_time) if fps is None else float(fps)
        r = r._replace(joints=_motion_only(r.joints, rate, p, trim))
        m = Motion(joints=r.joints, fps=rate, name=p.stem, source=str(p))
        conv = r.convention + (f" (prefix {r.prefix!r})" if r.prefix and r.convention != "mixamo" else "")
        found, missing = _split(r.joints)
        return Probe(m, "bvh", conv, None, r.units, r.units_inferred, r.up, r.up_inferred, found, missing, {}, None)
    return _probe_markers(p, ext, fps, up, markerset, static)


def load_world(path: str | os.PathLike, skeleton: str | os.PathLike | None = None, **kw) -> Motion:
    """Read a ``.amc`` (with its ASF), ``.bvh``, ``.trc`` or ``.c3d`` file into world-frame
    joints (T,15,3) m (`probe` for the options)."""
    return probe(path, skeleton, **kw).motion


def load(path: str | os.PathLike, skeleton: str | os.PathLike | None = None, **kw) -> Motion:
    """Like `load_world`, with the joints in the performance frame (fig. 4.2)."""
    m = load_world(path, skeleton, **kw)
    try:
        return m._replace(joints=to_performance_frame(m.joints))
    except ValueError as exc:  # a pose that defines no frame: say whose
        raise ValueError(f"{path}: {exc}") from None
