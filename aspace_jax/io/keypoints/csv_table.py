"""Keypoint CSV files: header ``frame,joint,x,y,confidence``, one row per keypoint,
joint names from `body.JOINTS`; a keypoint without a row is missing, and so is a row
with confidence 0 (whose x and y may then be empty).
"""

from __future__ import annotations

import csv
import io
import math
import re

import numpy as np

from aspace_jax.core import body
from aspace_jax.core.files import atomic_write
from aspace_jax.io.keypoints.record import Keypoints, check, frame_range, keypoint_path, read_text
from aspace_jax.io.text import NON_NUMERIC, parse_number

CSV_HEADER: tuple[str, ...] = ("frame", "joint", "x", "y", "confidence")

_UINT = re.compile(r"[0-9]+")


def _csv_float(path, ln, field, s):
    """Field ``field`` of line ``ln`` as a finite float (`text.parse_number`; ``1_0``,
    which ``float`` takes, is no number a CSV writer means)."""
    v, fault = parse_number(s, limit=None, underscores=False)
    if fault == NON_NUMERIC:
        raise ValueError(f"{path}:{ln}: field '{field}': not a number: {s!r}")
    if fault is not None:
        raise ValueError(
            f"{path}:{ln}: field '{field}': {s!r} is not finite; a missing keypoint is a missing row or confidence 0"
        )
    return v


def read_csv(path) -> Keypoints:
    """Read a keypoint CSV (module docstring).  -> `Keypoints`.

    The first line is exactly ``frame,joint,x,y,confidence``; each further line is one
    keypoint: frame (non-negative integer), joint (a name of `body.JOINTS`), x, y
    (pixels), confidence in [0, 1].  Blank lines are skipped and fields may carry
    surrounding spaces.  ValueError naming the file, the line and the field for: a
    wrong header, a wrong number of columns, a non-numeric or non-finite value, an
    unknown joint (the valid names are listed), a confidence outside [0, 1], x or y
    empty with confidence > 0, the same (frame, joint) twice, no data rows.
    FileNotFoundError if the file does not exist.
    """
    p = keypoint_path(path)
    text = read_text(p)
    rows = csv.reader(io.StringIO(text, newline=""))
    header = None
    data: dict[tuple[int, int], tuple[float, float, float, int]] = {}
    for row in rows:
        ln = rows.line_num
        if not row or all(not s.strip() for s in row):
            continue
        fields = [s.strip() for s in row]
        if header is None:
            header = tuple(fields)
            if header != CSV_HEADER:
                raise ValueError(f"{p}:{ln}: header: expected '{','.join(CSV_HEADER)}', got {','.join(fields)!r}")
            continue
        if len(fields) != len(CSV_HEADER):
            raise ValueError(
                f"{p}:{ln}: expected {len(CSV_HEADER)} columns ({','.join(CSV_HEADER)}), got {len(fields)}"
            )
        fs, joint, xs, ys, cs = fields
        if not _UINT.fullmatch(fs):
            raise ValueError(f"{p}:{ln}: field 'frame': expected a non-negative integer, got {fs!r}")
        frame = int(fs)
        if joint not in body.JOINT_INDEX:
            raise ValueError(f"{p}:{ln}: field 'joint': unknown joint {joint!r}; valid names: {', '.join(body.JOINTS)}")
        j = body.JOINT_INDEX[joint]
        c = _csv_float(p, ln, "confidence", cs)
        if not 0 <= c <= 1:
            raise ValueError(f"{p}:{ln}: field 'confidence': {cs} is outside [0, 1]")
        if c == 0 and xs == "" and ys == "":
            x = y = math.nan  # an explicitly missing keypoint
        else:
            for name, s in (("x", xs), ("y", ys)):
                if s == "":
                    raise ValueError(
                        f"{p}:{ln}: field '{name}': empty (a keypoint with confidence > 0 needs x and y; "
                        "leave both empty only with confidence 0)"
                    )
            x = _csv_float(p, ln, "x", xs)
            y = _csv_float(p, ln, "y", ys)
        if (frame, j) in data:
            raise ValueError(
                f"{p}:{ln}: fields 'frame', 'joint': frame {frame} {joint} is given twice "
                f"(first on line {data[(frame, j)][3]})"
            )
        data[(frame, j)] = (x, y, c, ln)
    if header is None:
        raise ValueError(f"{p}: empty file; expected the header '{','.join(CSV_HEADER)}' and data rows")
    if not data:
        raise ValueError(f"{p}: no data rows after the header; no frame has keypoints")
    first, last = frame_range(p, [f for f, _ in data])
    T = last - first + 1
    pts = np.full((T, body.N_JOINTS, 2), np.nan)
    conf = np.zeros((T, body.N_JOINTS))
    for (frame, j), (x, y, c, _) in data.items():
        if c > 0:
            pts[frame - first, j] = (x, y)
            conf[frame - first, j] = c
    return Keypoints(points=pts, confidence=conf, frames=np.arange(first, last + 1, dtype=np.int64), source=str(p))


def write_csv(path, kp: Keypoints) -> None:
    """Write ``kp`` as keypoint CSV: every joint of every frame, a missing one as
    ``frame,joint,,,0`` so that frames with nothing present at either end are kept.
    Floats are written exactly (shortest round-trip form); the file is written all at
    once (`files.atomic_write`)."""

    kp = check(kp, f"write_csv({path})")
    lines = [",".join(CSV_HEADER)]
    for t, frame in enumerate(kp.frames.tolist()):
        for j, name in enumerate(body.JOINTS):
            c = float(kp.confidence[t, j])
            if c > 0:
                x, y = (float(v) for v in kp.points[t, j])
                lines.append(f"{frame},{name},{x!r},{y!r},{c!r}")
            else:
                lines.append(f"{frame},{name},,,0")
    text = "\n".join(lines) + "\n"
    atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))
