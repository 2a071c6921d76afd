"""2D keypoint files: reading, writing and generating the image observations the tracker
follows when there is no ground truth.

A `Keypoints` record holds, for every frame of a video, the 15 joints of the body model
(`body.JOINTS`) in pixels with a confidence each; a missing keypoint has confidence 0
and NaN coordinates.  Frames run consecutively from the first to the last frame that
the file names; a frame the file skips is a row with every joint missing.

Two file layouts:

- COCO results JSON (`read_coco`, `write_coco`), as 2D pose detectors write it: a list
  of ``{"image_id": <frame index>, "category_id": 1, "keypoints": [x1, y1, c1, …,
  x17, y17, c17], "score": s}``, one entry per frame (one person), the 17 keypoints in
  COCO order (`COCO_KEYPOINTS`).  ``score`` is optional; other fields (``bbox``, …) are
  ignored.  A keypoint with c = 0 is missing (its x, y are ignored but must still be
  numbers).  c holds detector confidences in [0, 1] — or COCO visibility flags 0/1/2,
  recognised when every c in the file is 0, 1 or 2 and at least one is 2: then 0 is
  missing and 1 and 2 are confidence 1.
- CSV (`read_csv`, `write_csv`): header ``frame,joint,x,y,confidence``, one row per
  keypoint, joint names from `body.JOINTS`; a keypoint without a row is missing, and so
  is a row with confidence 0 (whose x and y may then be empty).

COCO-17 → 15 joints (`from_coco`):

- hips, shoulders, elbows, wrists, knees: the COCO keypoint of the same name;
- heels: the ankles (COCO has no heel; the ankle is a few centimetres above it);
- pelvis: the midpoint of the two hips; neck: the midpoint of the two shoulders (as
  in the body model); each exists only when both sources exist, with the smaller of
  their confidences;
- head: the mean of whichever of nose, eyes and ears are present, its confidence the
  mean of theirs; missing when none is.

15 joints → COCO-17 (`to_coco`, used by `write_coco`): the joints with a COCO slot of
their own go there (hips, shoulders, elbows, wrists, knees; heels → ankles; head →
nose) and the eyes and ears are left missing.  A COCO round trip therefore keeps those
13 joints exactly and re-derives pelvis and neck as the midpoints of the hips and
shoulders (equal to the originals for postures of the body model).

`project_sequence` makes such observations from motion capture for the evaluation
harness: resampled to the video's frame rate, projected, noisy, with keypoints dropped.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax.core import body
from aspace_jax.core.camera import MIN_DEPTH, Camera, project, to_camera
from aspace_jax.core.files import atomic_write

COCO_KEYPOINTS: tuple[str, ...] = (
    "nose",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
)
N_COCO = 17
COCO_INDEX = {name: i for i, name in enumerate(COCO_KEYPOINTS)}

#: Body joints read directly from one COCO keypoint (heels from the ankles).
COCO_DIRECT: dict[str, str] = {
    "l_hip": "left_hip",
    "r_hip": "right_hip",
    "l_shoulder": "left_shoulder",
    "r_shoulder": "right_shoulder",
    "l_elbow": "left_elbow",
    "r_elbow": "right_elbow",
    "l_wrist": "left_wrist",
    "r_wrist": "right_wrist",
    "l_knee": "left_knee",
    "r_knee": "right_knee",
    "l_heel": "left_ankle",
    "r_heel": "right_ankle",
}
#: COCO keypoints averaged into the head.
COCO_HEAD: tuple[str, ...] = ("nose", "left_eye", "right_eye", "left_ear", "right_ear")
#: Body joints written back to a COCO slot (`to_coco`).
COCO_WRITE: dict[str, str] = {**COCO_DIRECT, "head": "nose"}

CSV_HEADER: tuple[str, ...] = ("frame", "joint", "x", "y", "confidence")
EXTENSIONS: dict[str, str] = {".json": "COCO results JSON", ".csv": "CSV"}

#: Most frames a file may span (last − first + 1): about 9 hours at 30 fps.  It keeps a
#: stray frame index (e.g. an image id in the billions) from allocating gigabytes.
MAX_FRAMES = 1_000_000

_UINT = re.compile(r"[0-9]+")


class Keypoints(NamedTuple):
    """2D observations of the 15 joints.

    points: (T,15,2) float64 pixels (u right, v down), NaN where missing;
    confidence: (T,15) float64 in [0,1], 0 where missing;
    frames: (T,) int64 frame indices, consecutive;
    source: the file it was read from (or what generated it).
    """

    points: np.ndarray
    confidence: np.ndarray
    frames: np.ndarray
    source: str


# ---------------------------------------------------------------- mapping


def from_coco(points, confidence):
    """COCO-17 keypoints -> the 15 body joints (mapping in the module docstring).

    points (…,17,2), confidence (…,17) in [0,1] (0 = missing; the points of missing
    keypoints are ignored) -> points (…,15,2) with NaN where missing, confidence (…,15).
    """
    p = np.asarray(points, dtype=np.float64)
    c = np.asarray(confidence, dtype=np.float64)
    lead = c.shape[:-1]
    out_p = np.full(lead + (body.N_JOINTS, 2), np.nan)
    out_c = np.zeros(lead + (body.N_JOINTS,))
    have = c > 0
    for joint, name in COCO_DIRECT.items():
        j, k = body.JOINT_INDEX[joint], COCO_INDEX[name]
        out_p[..., j, :] = np.where(have[..., k, None], p[..., k, :], np.nan)
        out_c[..., j] = np.where(have[..., k], c[..., k], 0.0)
    for joint, (a, b) in (("pelvis", ("left_hip", "right_hip")), ("neck", ("left_shoulder", "right_shoulder"))):
        j, ka, kb = body.JOINT_INDEX[joint], COCO_INDEX[a], COCO_INDEX[b]
        both = have[..., ka] & have[..., kb]
        out_p[..., j, :] = np.where(both[..., None], 0.5 * (p[..., ka, :] + p[..., kb, :]), np.nan)
        out_c[..., j] = np.where(both, np.minimum(c[..., ka], c[..., kb]), 0.0)
    hk = [COCO_INDEX[n] for n in COCO_HEAD]
    hv = have[..., hk]
    n = hv.sum(axis=-1)
    safe = np.maximum(n, 1)  # no division by zero where no head keypoint is present
    sum_p = np.where(hv[..., None], p[..., hk, :], 0.0).sum(axis=-2)
    sum_c = np.where(hv, c[..., hk], 0.0).sum(axis=-1)
    out_p[..., body.HEAD, :] = np.where((n > 0)[..., None], sum_p / safe[..., None], np.nan)
    out_c[..., body.HEAD] = np.where(n > 0, sum_c / safe, 0.0)
    return out_p, out_c


def to_coco(points, confidence):
    """The 15 body joints -> COCO-17 slots (module docstring).  points (…,15,2),
    confidence (…,15) -> points (…,17,2) (0 where missing), confidence (…,17)."""
    p = np.asarray(points, dtype=np.float64)
    c = np.asarray(confidence, dtype=np.float64)
    lead = c.shape[:-1]
    out_p = np.zeros(lead + (N_COCO, 2))
    out_c = np.zeros(lead + (N_COCO,))
    for joint, name in COCO_WRITE.items():
        j, k = body.JOINT_INDEX[joint], COCO_INDEX[name]
        have = c[..., j] > 0
        out_p[..., k, :] = np.where(have[..., None], p[..., j, :], 0.0)
        out_c[..., k] = np.where(have, c[..., j], 0.0)
    return out_p, out_c


# ---------------------------------------------------------------- checks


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
    return Keypoints(points=p, confidence=c, frames=f, source=str(kp.source))


def _frame_range(path, frames_seen: list[int]):
    first, last = min(frames_seen), max(frames_seen)
    if last - first + 1 > MAX_FRAMES:
        raise ValueError(
            f"{path}: frames {first} to {last} span more than {MAX_FRAMES} frames; "
            "frame indices must be the video's frame numbers"
        )
    return first, last


def _as_path(path) -> Path:
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"{p}: is a directory, not a keypoint file ({', '.join(EXTENSIONS)})")
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such keypoint file")
    return p


def _text(p: Path) -> str:
    try:
        # utf-8-sig: a byte-order mark (as spreadsheet programs write) is not part of the text
        return p.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{p}: not UTF-8 text (byte {exc.start})") from None


# ---------------------------------------------------------------- COCO


def _coco_frame(path, i, value):
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(
            f"{path}: entry {i}: field 'image_id' must be an integer frame index, got {type(value).__name__} {value!r}"
        )
    if value < 0:
        raise ValueError(f"{path}: entry {i}: field 'image_id' must be a non-negative frame index, got {value}")
    return value


def read_coco(path) -> Keypoints:
    """Read a COCO results JSON file of one person (module docstring).  -> `Keypoints`.

    ValueError naming the file, the entry index (and frame) and the field for: invalid
    JSON, not a list, an empty list, an entry that is not an object or lacks
    ``image_id``, ``category_id`` or ``keypoints``; a category other than 1 (person); a
    negative or non-integer image_id; two entries for one frame ("a second person");
    keypoints not 51 numbers; NaN or infinite values (missing is c = 0); c negative, or
    above 1 when the file's c values are not visibility flags; a non-numeric score.
    FileNotFoundError if the file does not exist.
    """
    p = _as_path(path)
    text = _text(p)

    try:
        # Python's json reads NaN/Infinity literals (and 1e999 as inf): the checks below
        # refuse them with the entry and field named
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    if not isinstance(raw, list):
        raise ValueError(
            f"{p}: expected a list of COCO result entries (the results layout), got a JSON {type(raw).__name__}"
        )
    if not raw:
        raise ValueError(f"{p}: the list of entries is empty; no frame has keypoints")
    seen: dict[int, int] = {}
    kps = []
    for i, e in enumerate(raw):
        if not isinstance(e, dict):
            raise ValueError(
                f"{p}: entry {i}: expected an object with image_id, category_id, keypoints, got {type(e).__name__}"
            )
        for fld in ("image_id", "category_id", "keypoints"):
            if fld not in e:
                raise ValueError(f"{p}: entry {i}: missing field '{fld}'")
        k = _coco_frame(p, i, e["image_id"])
        where = f"{p}: entry {i} (frame {k})"
        cat = e["category_id"]
        if isinstance(cat, bool) or cat != 1:
            raise ValueError(f"{where}: field 'category_id' is {cat!r}; only 1 (person) is accepted")
        if k in seen:
            raise ValueError(
                f"{where}: a second person in frame {k} (entry {seen[k]} is the first); "
                "the file must hold one person, one entry per frame"
            )
        seen[k] = i
        if "score" in e:
            s = e["score"]
            if isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s):
                raise ValueError(f"{where}: field 'score' must be a finite number, got {type(s).__name__} {s!r}")
        v = e["keypoints"]
        if not isinstance(v, list) or len(v) != 3 * N_COCO:
            got = f"{len(v)} values" if isinstance(v, list) else f"a {type(v).__name__}"
            raise ValueError(
                f"{where}: field 'keypoints' must be a list of {3 * N_COCO} numbers "
                f"(x, y, c for the 17 COCO keypoints), got {got}"
            )
        for m, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise ValueError(
                    f"{where}: field 'keypoints'[{m}] ({COCO_KEYPOINTS[m // 3]}.{'xyc'[m % 3]}) is not a number: {x!r}"
                )
            if not math.isfinite(x):
                raise ValueError(
                    f"{where}: field 'keypoints'[{m}] ({COCO_KEYPOINTS[m // 3]}.{'xyc'[m % 3]}) "
                    f"is {x!r}; a missing keypoint has c = 0, not a non-finite value"
                )
        kps.append((k, i, np.asarray(v, dtype=np.float64).reshape(N_COCO, 3)))
    conf = np.stack([a[:, 2] for _, _, a in kps])
    flags = bool(np.all(np.isin(conf, (0.0, 1.0, 2.0))) and np.any(conf == 2.0))
    for k, i, a in kps:
        c = a[:, 2]
        bad = (c < 0) | ((c > 1) & (not flags))
        if bad.any():
            m = int(np.argmax(bad))
            raise ValueError(
                f"{p}: entry {i} (frame {k}): field 'keypoints'[{3 * m + 2}] "
                f"({COCO_KEYPOINTS[m]}.c) is {c[m]!r}; expected a confidence in [0, 1] "
                "(or COCO visibility flags 0/1/2 throughout the file)"
            )
    first, last = _frame_range(p, list(seen))
    T = last - first + 1
    p17 = np.zeros((T, N_COCO, 2))
    c17 = np.zeros((T, N_COCO))
    for k, _, a in kps:
        p17[k - first] = a[:, :2]
        c17[k - first] = np.minimum(a[:, 2], 1.0) if flags else a[:, 2]
    pts, cf = from_coco(p17, c17)
    return Keypoints(points=pts, confidence=cf, frames=np.arange(first, last + 1, dtype=np.int64), source=str(p))


def write_coco(path, kp: Keypoints) -> None:
    """Write ``kp`` as COCO results JSON, one entry per frame (`to_coco`'s slots; a
    missing keypoint is 0, 0, 0; score = mean confidence of the keypoints written, 0
    when none).  Floats are written exactly; the file is written all at once."""

    kp = check(kp, f"write_coco({path})")
    p17, c17 = to_coco(kp.points, kp.confidence)
    entries = []
    for t, frame in enumerate(kp.frames):
        trip = np.concatenate([p17[t], c17[t, :, None]], axis=1).reshape(-1)
        have = c17[t] > 0
        entries.append(
            {
                "image_id": int(frame),
                "category_id": 1,
                "keypoints": [float(x) for x in trip],
                "score": float(c17[t][have].mean()) if have.any() else 0.0,
            }
        )
    text = json.dumps(entries, allow_nan=False)
    atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))


# ---------------------------------------------------------------- CSV


def _csv_float(path, ln, field, s):
    try:
        v = float(s)
    except ValueError:
        raise ValueError(f"{path}:{ln}: field '{field}': not a number: {s!r}") from None
    if "_" in s:  # float() takes '1_0'; no CSV writer means it
        raise ValueError(f"{path}:{ln}: field '{field}': not a number: {s!r}")
    if not math.isfinite(v):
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
    p = _as_path(path)
    text = _text(p)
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
    first, last = _frame_range(p, [f for f, _ in data])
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
    once (`data.atomic_write`)."""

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


# ---------------------------------------------------------------- any file


def read(path) -> Keypoints:
    """Read a keypoint file by its extension: ``.json`` COCO results (`read_coco`),
    ``.csv`` (`read_csv`).  FileNotFoundError if absent; ValueError for a directory
    ("is a directory") or another extension (the accepted ones are listed)."""
    p = _as_path(path)
    ext = p.suffix.lower()
    if ext == ".json":
        return read_coco(p)
    if ext == ".csv":
        return read_csv(p)
    accepted = ", ".join(f"{e} ({d})" for e, d in EXTENSIONS.items())
    raise ValueError(f"{p}: unknown keypoint file type {ext or '(none)'!r}; accepted: {accepted}")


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


# ---------------------------------------------------------------- synthetic observations


def _positive(fn, name, v):
    if (
        isinstance(v, bool)
        or not isinstance(v, (int, float, np.integer, np.floating))
        or not math.isfinite(float(v))
        or not float(v) > 0
    ):
        raise ValueError(f"{fn}: {name} must be a positive number, got {v!r}")
    return float(v)


def resample(joints, fps_in: float, fps_out: float):
    """Linear interpolation in time from ``fps_in`` to ``fps_out``.  joints (T,…) ->
    (T',…), frame k at time k / fps_out, for every such time within the input's span
    [0, (T−1)/fps_in]; T' = ⌊(T−1)·fps_out/fps_in⌋ + 1."""
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim == 0 or j.shape[0] == 0:
        raise ValueError(f"resample: joints must have shape (T,…) with T >= 1, got {j.shape}")
    ratio = _positive("resample", "fps_in", fps_in) / _positive("resample", "fps_out", fps_out)
    T = j.shape[0]
    if T == 1:
        return j.copy()
    # the small margin keeps the last frame when (T−1)·fps_out/fps_in is an integer up to rounding
    n = int(math.floor((T - 1) / ratio + 1e-9)) + 1
    s = np.arange(n) * ratio  # fractional input frame of each output frame
    i0 = np.clip(np.floor(s).astype(np.int64), 0, max(T - 2, 0))
    w = (s - i0).reshape((n,) + (1,) * (j.ndim - 1))
    return (1.0 - w) * j[i0] + w * j[i0 + 1]


def project_sequence(
    key, joints_world, camera: Camera, fps_in: float, fps_out: float, noise_px: float = 0.0, drop: float = 0.0
):
    """Synthetic detector output from a motion: the evaluation harness's generator.

    key: a ``jax.random`` key (or an int seed for ``jax.random.PRNGKey``), the only
    source of randomness (its bits seed the NumPy generator that draws the noise and the
    drops); joints_world (T,15,3) metres in the camera's world frame at ``fps_in``.
    The motion is resampled to ``fps_out`` (`resample`), projected with
    ``camera``, given independent Gaussian pixel noise of std ``noise_px`` on u and v,
    and each keypoint is dropped (made missing) independently with probability
    ``drop``; a joint on or behind the camera plane (depth < `camera.MIN_DEPTH`) is
    missing too, as no camera sees it.  Present keypoints have confidence 1.

    -> (`Keypoints` with frames 0…T'−1, joints resampled (T',15,3)).
    """

    j = np.asarray(joints_world, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (body.N_JOINTS, 3) or j.shape[0] == 0:
        raise ValueError(f"project_sequence: joints_world must have shape (T,15,3) with T >= 1, got {j.shape}")
    if not np.isfinite(j).all():
        raise ValueError("project_sequence: joints_world has non-finite values")
    fps_in = _positive("project_sequence", "fps_in", fps_in)
    fps_out = _positive("project_sequence", "fps_out", fps_out)
    if (
        isinstance(noise_px, bool)
        or not isinstance(noise_px, (int, float, np.integer, np.floating))
        or not math.isfinite(float(noise_px))
        or noise_px < 0
    ):
        raise ValueError(f"project_sequence: noise_px must be a number >= 0 (pixels), got {noise_px!r}")
    if isinstance(drop, bool) or not isinstance(drop, (int, float, np.integer, np.floating)) or not 0 <= drop <= 1:
        raise ValueError(f"project_sequence: drop must be a fraction in [0, 1], got {drop!r}")
    if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
        key = jax.random.PRNGKey(int(key))
    out = resample(j, fps_in, fps_out)
    uv = np.asarray(project(camera, jnp.asarray(out)), dtype=np.float64)
    z = np.asarray(to_camera(camera, jnp.asarray(out)), dtype=np.float64)[..., 2]
    # a NumPy generator seeded by the key's bits: the same key gives the same draws, and
    # it avoids compiling jax.random's kernels anew for every sequence length
    rng = np.random.default_rng(np.asarray(jax.random.key_data(key), dtype=np.uint32).reshape(-1))
    noise = rng.standard_normal(uv.shape)
    dropped = rng.random(z.shape) < float(drop)
    missing = dropped | (z < MIN_DEPTH)
    points = np.where(missing[..., None], np.nan, uv + float(noise_px) * noise)
    conf = np.where(missing, 0.0, 1.0)
    kp = Keypoints(
        points=points,
        confidence=conf,
        frames=np.arange(len(out), dtype=np.int64),
        source=f"project_sequence({fps_in:g} -> {fps_out:g} fps)",
    )
    return kp, out
