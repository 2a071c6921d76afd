"""2D keypoints from a video: MediaPipe Pose run in the detector's own Python, its 33
BlazePose landmarks written as the COCO keypoint file `read_coco` (and ``track
--keypoints``) reads.

Why another Python.  MediaPipe 0.10.21, the release whose wheel carries the pose model
(``model_complexity=1``) so that it runs offline, requires numpy < 2; the JAX this
package runs on requires numpy >= 2.  The two cannot share an environment, so
`run_detector` starts the script `mediapipe_pose` (standard library, numpy, OpenCV and
MediaPipe only) in the interpreter named by `detector_python`:

1. the ``python`` argument (``--python`` on the command line);
2. ``$ASPACE_JAX_DETECT_PYTHON``;
3. this interpreter, when it can import mediapipe;
4. ``.venv-video/bin/python`` in the current folder, which ``make video-env`` makes
   (``python3.11 -m venv .venv-video && .venv-video/bin/pip install
   mediapipe==0.10.21``).

The mapping.  The 17 COCO keypoints are BlazePose landmarks of the same names
(`COCO_FROM_BLAZEPOSE`); the confidence of each is MediaPipe's visibility, and a frame
where MediaPipe finds no person has every keypoint missing.  BlazePose's own heels
(landmarks 29, 30) are kept in the `Detection` for `world_joints`.  MediaPipe also
estimates 3D "world" landmarks (metres, origin between the hips, y down):
`world_joints` gives them as the body model's 15 joints, Y up.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import NamedTuple

import numpy as np

from aspace_jax.core import body
from aspace_jax.core.files import atomic_write
from aspace_jax.io.keypoints import mediapipe_pose
from aspace_jax.io.keypoints.coco import COCO_KEYPOINTS, coco_entry

#: environment variable naming the detector's Python
ENV = "ASPACE_JAX_DETECT_PYTHON"
#: the detector's environment ``make video-env`` makes, looked for in the current folder
VIDEO_ENV = ".venv-video"

#: MediaPipe Pose's 33 landmarks, in its order
BLAZEPOSE: tuple[str, ...] = tuple(
    """nose left_eye_inner left_eye left_eye_outer right_eye_inner right_eye right_eye_outer
    left_ear right_ear mouth_left mouth_right left_shoulder right_shoulder left_elbow
    right_elbow left_wrist right_wrist left_pinky right_pinky left_index right_index
    left_thumb right_thumb left_hip right_hip left_knee right_knee left_ankle right_ankle
    left_heel right_heel left_foot_index right_foot_index""".split()
)
N_BLAZEPOSE = len(BLAZEPOSE)

#: for each COCO keypoint, the BlazePose landmark of the same name
COCO_FROM_BLAZEPOSE: tuple[int, ...] = tuple(BLAZEPOSE.index(n) for n in COCO_KEYPOINTS)

#: the body model's joints from BlazePose landmarks (world coordinates): one landmark, or
#: the mean of several (the head: nose, eyes and ears, as `from_coco` takes it)
BODY_FROM_BLAZEPOSE: dict[str, tuple[str, ...]] = {
    "pelvis": ("left_hip", "right_hip"),
    "l_hip": ("left_hip",),
    "r_hip": ("right_hip",),
    "neck": ("left_shoulder", "right_shoulder"),
    "head": ("nose", "left_eye", "right_eye", "left_ear", "right_ear"),
    "l_shoulder": ("left_shoulder",),
    "l_elbow": ("left_elbow",),
    "l_wrist": ("left_wrist",),
    "r_shoulder": ("right_shoulder",),
    "r_elbow": ("right_elbow",),
    "r_wrist": ("right_wrist",),
    "l_knee": ("left_knee",),
    "l_heel": ("left_heel",),
    "r_knee": ("right_knee",),
    "r_heel": ("right_heel",),
}


class Detection(NamedTuple):
    """What the detector found in a video: image (T,33,3) [x px, y px, visibility],
    world (T,33,3) metres (MediaPipe's: origin between the hips, y down), both NaN in a
    frame without a person; fps; image_size (width, height) px; source (the video);
    detector (name, version, settings)."""

    image: np.ndarray
    world: np.ndarray
    fps: float
    image_size: tuple
    source: str
    detector: str


def detector_python(python=None) -> str:
    """The interpreter that runs the detector (module docstring for the order).
    ValueError saying how to make one when none is found."""
    chosen = python or os.environ.get(ENV)
    if chosen:
        found = chosen if Path(chosen).is_file() else shutil.which(str(chosen))
        if not found:
            raise ValueError(f"detector python {chosen}: no such file (nor a command on PATH)")
        return str(found)
    if importlib.util.find_spec("mediapipe") is not None:
        return sys.executable
    beside = Path(VIDEO_ENV) / "bin" / "python"
    if beside.is_file():
        return str(beside)
    raise ValueError(
        "detect: MediaPipe is not installed here, and it cannot be beside this package's JAX "
        "(it needs numpy < 2): make an environment for it (python3.11 -m venv .venv-video && "
        ".venv-video/bin/pip install mediapipe==0.10.21, or `make video-env`) and name its "
        f"python (python=..., --python, or ${ENV})"
    )


def run_detector(
    video, python=None, *, complexity: int = 1, min_confidence: float = 0.5, timeout: float | None = None
) -> Detection:
    """Run MediaPipe Pose on every frame of ``video`` in the detector's Python
    (`detector_python`).  -> `Detection`.  FileNotFoundError for a missing video;
    ValueError with the detector's own message when it fails."""
    video = Path(video)
    if not video.is_file():
        raise FileNotFoundError(f"{video}: no such video")
    exe = detector_python(python)
    with tempfile.TemporaryDirectory(prefix="aspace-jax-detect-") as tmp:
        out = Path(tmp) / "landmarks.json"
        cmd = [exe, mediapipe_pose.__file__, str(video), str(out), "--complexity", str(int(complexity))]
        cmd += ["--min-confidence", repr(float(min_confidence))]
        # the detector's environment is its own: this package's paths must not leak into it
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
        except subprocess.TimeoutExpired:
            raise ValueError(f"{video}: the detector ({exe}) ran past its {timeout:g} s") from None
        if done.returncode != 0 or not out.is_file():
            said = [ln for ln in done.stderr.splitlines() if ln.strip()][-3:]
            raise ValueError(f"{video}: the detector ({exe}) failed: {' / '.join(said) or 'no message'}")
        try:
            return read_detection(out, source=str(video))
        except ValueError as exc:  # named after the video: the file it wrote is gone with tmp
            raise ValueError(f"{video}: the detector's output: {str(exc).split(': ', 1)[-1]}") from None


def _frames(path, raw, key: str, n: int) -> np.ndarray:
    """(T,33,3) from a list of per-frame landmark lists or nulls (NaN for null)."""
    rows = raw.get(key)
    if not isinstance(rows, list) or len(rows) != n:
        raise ValueError(f"{path}: {key}: expected a list of {n} frames (null or 33 [a, b, c])")
    out = np.full((n, N_BLAZEPOSE, 3), np.nan)
    for t, r in enumerate(rows):
        if r is None:
            continue
        a = np.asarray(r, dtype=np.float64) if isinstance(r, list) else None
        if a is None or a.shape != (N_BLAZEPOSE, 3) or not np.isfinite(a).all():
            raise ValueError(f"{path}: {key}[{t}]: expected 33 finite [a, b, c] landmarks or null")
        out[t] = a
    return out


def read_detection(path, source: str | None = None) -> Detection:
    """Read the detector script's JSON (`mediapipe_pose`).  ValueError naming the file
    and the field when it is not that layout."""
    try:
        raw = json.loads(Path(path).read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc.msg})") from None
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: expected the detector's object (video, fps, width, height, frames, image, world)")
    for k in ("fps", "width", "height", "frames"):
        v = raw.get(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ValueError(f"{path}: {k}: expected a positive number, got {v!r}")
    n = int(raw["frames"])
    image, world = _frames(path, raw, "image", n), _frames(path, raw, "world", n)
    if not (np.isnan(image[..., 0]) == np.isnan(world[..., 0])).all():
        raise ValueError(f"{path}: image and world disagree on which frames have a person")
    vis = image[..., 2]
    if (vis[np.isfinite(vis)] < 0).any() or (vis[np.isfinite(vis)] > 1).any():
        raise ValueError(f"{path}: image: visibilities must lie in [0, 1]")
    size = (float(raw["width"]), float(raw["height"]))
    return Detection(
        image, world, float(raw["fps"]), size, source or str(raw.get("video", path)), str(raw.get("detector", ""))
    )


def write_detection(path, det: Detection) -> None:
    """Write a detection in the detector script's layout (`mediapipe_pose`), which
    `read_detection` reads back: null for a frame without a person."""
    rows = lambda a: [None if np.isnan(f[0, 0]) else f.tolist() for f in a]  # noqa: E731
    w, h = det.image_size
    raw = {"video": det.source, "fps": det.fps, "width": w, "height": h, "frames": len(det.image)}
    raw |= {"detector": det.detector, "image": rows(det.image), "world": rows(det.world)}
    text = json.dumps(raw, allow_nan=False)
    atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))


def coco_keypoints(det: Detection, min_visibility: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The COCO-17 keypoints of a detection: (points (T,17,2) px, confidence (T,17)),
    confidence = visibility, 0 (missing) below ``min_visibility``, off the image, or
    without a person."""
    sel = det.image[:, list(COCO_FROM_BLAZEPOSE)]
    conf = np.nan_to_num(sel[..., 2], nan=0.0)
    w, h = det.image_size
    # a landmark off the image is MediaPipe's guess at a part out of view: not observed
    inside = (sel[..., 0] >= 0) & (sel[..., 0] <= w) & (sel[..., 1] >= 0) & (sel[..., 1] <= h)
    conf = np.where((conf >= min_visibility) & inside, conf, 0.0)
    pts = np.where(conf[..., None] > 0, np.nan_to_num(sel[..., :2]), 0.0)
    return pts, conf


def write_keypoints(path, det: Detection, min_visibility: float = 0.0) -> None:
    """Write a detection as a COCO dataset file (one image per frame with the video's
    size, one annotation per frame with a person, the rate in ``info.fps``), which
    `read_coco` reads with its image size and rate.  Written all at once."""
    pts, conf = coco_keypoints(det, min_visibility)
    w, h = det.image_size
    images = [{"id": t, "width": int(w), "height": int(h), "frame_index": t} for t in range(len(pts))]
    anns = [coco_entry(t, pts[t], conf[t]) for t in range(len(pts)) if (conf[t] > 0).any()]
    anns = [{"id": i, **a, "num_keypoints": int(np.count_nonzero(a["keypoints"][2::3]))} for i, a in enumerate(anns)]
    if not anns:
        raise ValueError(f"{det.source}: the detector found no person in any frame")
    info = {"fps": det.fps, "source": det.source, "detector": det.detector}
    text = json.dumps({"info": info, "images": images, "annotations": anns}, allow_nan=False)
    atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))


def world_joints(det: Detection) -> np.ndarray:
    """MediaPipe's world landmarks as the body model's 15 joints (T,15,3) metres, Y up
    (turned half a turn about x: y up, z towards the camera; origin between the hips);
    NaN in frames without a person (`BODY_FROM_BLAZEPOSE`)."""
    out = np.empty((det.world.shape[0], body.N_JOINTS, 3))
    for j, names in BODY_FROM_BLAZEPOSE.items():
        out[:, body.JOINT_INDEX[j]] = det.world[:, [BLAZEPOSE.index(n) for n in names]].mean(axis=1)
    return out * np.array([1.0, -1.0, -1.0])
