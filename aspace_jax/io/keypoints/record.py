"""The `Keypoints` record of 2D observations, its checks, and what the keypoint file
readers share: the file's path and text, the span of its frames.

A `Keypoints` record holds, for every frame of a video, the 15 joints of the body model
(`body.JOINTS`) in pixels with a confidence each; a missing keypoint has confidence 0
and NaN coordinates.  Frames run consecutively from the first to the last frame that
the file names; a frame the file skips is a row with every joint missing.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from aspace_jax.core import body

#: the keypoint file types `keypoints.read` takes
EXTENSIONS: dict[str, str] = {".json": "COCO results JSON", ".csv": "CSV"}

#: Most frames a file may span (last − first + 1): about 9 hours at 30 fps.  It keeps a
#: stray frame index (e.g. an image id in the billions) from allocating gigabytes.
MAX_FRAMES = 1_000_000


class Keypoints(NamedTuple):
    """2D observations of the 15 joints.

    points: (T,15,2) float64 pixels (u right, v down), NaN where missing;
    confidence: (T,15) float64 in [0,1], 0 where missing;
    frames: (T,) int64 frame indices, consecutive;
    source: the file it was read from (or what generated it);
    image_size: (width, height) pixels when the file records it (a COCO dataset file's
    ``images``), else None;
    fps: the frame rate when the file records it (a COCO dataset file's ``info.fps``, as
    `detect` writes), else None.
    """

    points: np.ndarray
    confidence: np.ndarray
    frames: np.ndarray
    source: str
    image_size: tuple | None = None
    fps: float | None = None


def check(kp: Keypoints, what: str = "keypoints") -> Keypoints:
    """Validate a `Keypoints` record (shapes, frames consecutive, confidences in [0,1],
    finite points where present) and return it with float64/int64 arrays and NaN at
    every missing point.  ValueError naming ``what`` and the field otherwise."""
    p = np.asarray(kp.points, dtype=np.float64)
    c = np.asarray(kp.confidence, dtype=np.float64)
    f = np.asarray(kp.frames)
    if p.ndim != 3 or p.shape[1:] != (body.N_JOINTS, 2) or p.shape[0] == 0:
        raise ValueError(f"{what}: points must have shape (T,15,2) with T >= 1, got {p.shape}")
    T = p.shape[0]
    if c.shape != (T, body.N_JOINTS):
        raise ValueError(f"{what}: confidence must have shape ({T},15), got {c.shape}")
    if f.shape != (T,) or not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"{what}: frames must be ({T},) integers, got shape {f.shape} dtype {f.dtype}")
    f = f.astype(np.int64)
    if f[0] < 0 or np.any(np.diff(f) != 1):
        raise ValueError(f"{what}: frames must be consecutive non-negative indices, got {f[:5].tolist()}…")
    bad = ~np.isfinite(c) | (c < 0) | (c > 1)
    if bad.any():
        t, j = np.argwhere(bad)[0]
        raise ValueError(f"{what}: confidence of {body.JOINTS[j]} in frame {f[t]} is {c[t, j]!r}, expected [0, 1]")
    present = c > 0
    badp = present[..., None] & ~np.isfinite(p)
    if badp.any():
        t, j, _ = np.argwhere(badp)[0]
        raise ValueError(
            f"{what}: point of {body.JOINTS[j]} in frame {f[t]} is {p[t, j].tolist()} "
            "with confidence > 0; a present keypoint needs finite pixels"
        )
    p = np.where(present[..., None], p, np.nan)
    fps = kp.fps
    if fps is not None and (isinstance(fps, bool) or not isinstance(fps, (int, float)) or not 0 < fps < math.inf):
        raise ValueError(f"{what}: fps must be a positive frame rate or None, got {fps!r}")
    return Keypoints(p, c, f, str(kp.source), kp.image_size, None if fps is None else float(fps))


def frame_range(path, frames_seen: list[int]) -> tuple[int, int]:
    """(first, last) of the frame indices a file names; ValueError naming the file when
    they span more than `MAX_FRAMES` frames."""
    first, last = min(frames_seen), max(frames_seen)
    if last - first + 1 > MAX_FRAMES:
        raise ValueError(
            f"{path}: frames {first} to {last} span more than {MAX_FRAMES} frames; "
            "frame indices must be the video's frame numbers"
        )
    return first, last


def keypoint_path(path) -> Path:
    """The path of an existing keypoint file; ValueError for a directory (the accepted
    types listed), FileNotFoundError for nothing there."""
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"{p}: is a directory, not a keypoint file ({', '.join(EXTENSIONS)})")
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such keypoint file")
    return p


def read_text(p: Path) -> str:
    """A keypoint file's text, UTF-8 (a leading byte-order mark dropped); ValueError
    naming the file and the byte otherwise."""
    try:
        # utf-8-sig: a byte-order mark (as spreadsheet programs write) is not part of the text
        return p.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{p}: not UTF-8 text (byte {exc.start})") from None


def mask_low_confidence(kp: Keypoints, threshold: float) -> Keypoints:
    """``kp`` with every keypoint of confidence < ``threshold`` made missing
    (confidence 0, NaN point).  threshold in [0, 1]; 0 changes nothing."""
    if (
        isinstance(threshold, bool)
        or not isinstance(threshold, (int, float, np.integer, np.floating))
        or not 0 <= float(threshold) <= 1
    ):
        raise ValueError(f"mask_low_confidence: threshold must be a number in [0, 1], got {threshold!r}")
    kp = check(kp, kp.source)
    low = kp.confidence < float(threshold)
    return kp._replace(points=np.where(low[..., None], np.nan, kp.points), confidence=np.where(low, 0.0, kp.confidence))
