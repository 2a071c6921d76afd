"""2D keypoint files: reading, writing and generating the image observations the tracker
follows when there is no ground truth.

A `Keypoints` record (`record`) holds, for every frame of a video, the 15 joints of the
body model (`body.JOINTS`) in pixels with a confidence each; a missing keypoint has
confidence 0 and NaN coordinates.  Frames run consecutively from the first to the last
frame that the file names; a frame the file skips is a row with every joint missing.

Two file layouts:

- COCO results JSON (`read_coco`, `write_coco`; `coco`), as 2D pose detectors write
  it: one entry per frame of the 17 COCO keypoints, mapped onto the 15 joints
  (`from_coco`) and back (`to_coco`);
- CSV (`read_csv`, `write_csv`; `csv_table`): header ``frame,joint,x,y,confidence``,
  one row per keypoint.

`read` takes either by its extension.  `project_sequence` (`synthetic`) makes such
observations from motion capture for the evaluation harness: resampled to the video's
frame rate, projected, noisy, with keypoints dropped.
"""

from __future__ import annotations

from aspace_jax.io.keypoints.coco import (
    COCO_DIRECT,
    COCO_HEAD,
    COCO_INDEX,
    COCO_KEYPOINTS,
    COCO_WRITE,
    N_COCO,
    from_coco,
    read_coco,
    to_coco,
    write_coco,
)
from aspace_jax.io.keypoints.csv_table import CSV_HEADER, read_csv, write_csv
from aspace_jax.io.keypoints.record import EXTENSIONS, MAX_FRAMES, Keypoints, check, keypoint_path, mask_low_confidence
from aspace_jax.io.keypoints.synthetic import project_sequence

__all__ = [
    "Keypoints",
    "check",
    "mask_low_confidence",
    "read",
    "read_coco",
    "write_coco",
    "read_csv",
    "write_csv",
    "from_coco",
    "to_coco",
    "project_sequence",
    "COCO_KEYPOINTS",
    "N_COCO",
    "COCO_INDEX",
    "COCO_DIRECT",
    "COCO_HEAD",
    "COCO_WRITE",
    "CSV_HEADER",
    "EXTENSIONS",
    "MAX_FRAMES",
]


def read(path) -> Keypoints:
    """Read a keypoint file by its extension: ``.json`` COCO results (`read_coco`),
    ``.csv`` (`read_csv`).  FileNotFoundError if absent; ValueError for a directory
    ("is a directory") or another extension (the accepted ones are listed)."""
    p = keypoint_path(path)
    ext = p.suffix.lower()
    if ext == ".json":
        return read_coco(p)
    if ext == ".csv":
        return read_csv(p)
    accepted = ", ".join(f"{e} ({d})" for e, d in EXTENSIONS.items())
    raise ValueError(f"{p}: unknown keypoint file type {ext or '(none)'!r}; accepted: {accepted}")
