"""Motion-capture import (§3.4): ASF/AMC and BVH files -> `Motion` (15 joints, metres).

`load` returns the performance frame of fig. 4.2; `load_world` the capture's
own world frame (Y up). Both raise ValueError naming file and line on malformed input and
never return a partial motion.
"""

from __future__ import annotations

import os
from pathlib import Path

from . import asf_amc, bvh
from .frames import (Motion, cycle_peaks, cycle_performances, cycles, heading_thigh_angle, mean_speed, mirror,
                     to_performance_frame)

__all__ = [
    "Motion", "load", "load_world", "to_performance_frame", "cycles", "cycle_performances", "cycle_peaks",
    "heading_thigh_angle", "mean_speed",
]

AMC_FPS = 120.0  # CMU's capture rate; AMC files do not store one


def load_world(path: str | os.PathLike, skeleton: str | os.PathLike | None = None, *,
               fps: float | None = None, scale: float | None = None) -> Motion:
    """Read a ``.amc`` (with its ASF) or ``.bvh`` file into world-frame joints (T,15,3) m.

    AMC: the skeleton is ``skeleton`` or ``<subject>.asf`` beside the file (subject = name
    before the first '_'); fps defaults to 120 (CMU). BVH: fps from ``Frame Time``;
    ``scale`` metres per unit (default: cgspeed/CMU units, see `bvh`)."""
    p = Path(path)
    ext = p.suffix.lower()
    if p.is_dir():
        raise ValueError(f"{p}: is a directory, not a motion file (.amc, .bvh)")
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such file")
    if ext == ".amc":
        if scale is not None:
            raise ValueError(f"{p}: scale= applies to BVH files; AMC units come from the ASF")
        joints = asf_amc.load_world_joints(p, skeleton)
        rate = AMC_FPS if fps is None else float(fps)
    elif ext == ".bvh":
        if skeleton is not None:
            raise ValueError(f"{p}: skeleton= applies to AMC files; a BVH holds its own")
        b = bvh.read_bvh(p)
        joints = bvh.joints_from_bvh(b, bvh.CGSPEED_SCALE if scale is None else scale)
        rate = bvh.fps_of(b.frame_time) if fps is None else float(fps)
    else:
        raise ValueError(f"{p}: unknown motion file type {ext!r} (expected .amc or .bvh)")
    return Motion(joints=joints, fps=rate, name=p.stem, source=str(p))


def load(path: str | os.PathLike, skeleton: str | os.PathLike | None = None, **kw) -> Motion:
    """Like `load_world`, with the joints in the performance frame (fig. 4.2)."""
    m = load_world(path, skeleton, **kw)
    try:
        return m._replace(joints=to_performance_frame(m.joints))
    except ValueError as exc:  # a pose that defines no frame: say whose
        raise ValueError(f"{path}: {exc}") from None
