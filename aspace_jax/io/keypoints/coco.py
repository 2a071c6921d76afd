"""COCO keypoints: the 17 COCO keypoints mapped onto the 15 joints of the body model and
back, and the COCO results JSON layout that 2D pose detectors write.

The file (`read_coco`, `write_coco`): a list of ``{"image_id": <frame index>,
"category_id": 1, "keypoints": [x1, y1, c1, …, x17, y17, c17], "score": s}``, one entry
per frame (one person), the 17 keypoints in COCO order (`COCO_KEYPOINTS`).  ``score``
is optional; other fields (``bbox``, …) are ignored.  `read_coco` also reads the COCO
dataset layout, ``{"images": [{"id", "width", "height"}, …], "annotations": [entries as
above], "info": {"fps": …}}``: the entries are its annotations (image_id still the frame
index), the images' common size is the record's ``image_size`` and ``info.fps``, when
given, its ``fps``.  A keypoint with c = 0 is missing
(its x, y are ignored but must still be numbers).  c holds detector confidences in
[0, 1] — or COCO visibility flags 0/1/2, recognised when every c in the file is 0, 1 or
2 and at least one is 2: then 0 is missing and 1 and 2 are confidence 1.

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
"""

from __future__ import annotations

import json
import math

import numpy as np

from aspace_jax.core import body
from aspace_jax.core.files import atomic_write
from aspace_jax.io.keypoints.record import Keypoints, check, frame_range, keypoint_path, read_text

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


# ---------------------------------------------------------------- COCO results JSON


def _coco_frame(path, i, value) -> int:
    """Entry ``i``'s image_id checked as a frame index (a non-negative integer)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(
            f"{path}: entry {i}: field 'image_id' must be an integer frame index, got {type(value).__name__} {value!r}"
        )
    if value < 0:
        raise ValueError(f"{path}: entry {i}: field 'image_id' must be a non-negative frame index, got {value}")
    return value


def _coco_entry(p, i, e, seen: dict) -> tuple[int, np.ndarray]:
    """Entry ``i`` of the results list checked (`read_coco`) -> (its frame, its
    keypoints (17,3) x, y, c); ``seen`` (frame -> entry) gains it."""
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
    return k, np.asarray(v, dtype=np.float64).reshape(N_COCO, 3)


def _check_confidences(p, kps: list, flags: bool) -> None:
    """ValueError naming the entry and keypoint of the first c below 0, or above 1 when
    the file's c values are not visibility flags."""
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
    p = keypoint_path(path)
    text = read_text(p)
    try:
        # Python's json reads NaN/Infinity literals (and 1e999 as inf): the checks below
        # refuse them with the entry and field named
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    size = fps = None
    if isinstance(raw, dict) and "annotations" in raw:
        size = _image_size(p, raw.get("images", []))
        fps = _info_fps(p, raw.get("info"))
        raw = raw["annotations"]
    if not isinstance(raw, list):
        raise ValueError(
            f"{p}: expected a list of COCO result entries (the results layout) or an object with "
            f"'annotations' (the dataset layout), got a JSON {type(raw).__name__}"
        )
    if not raw:
        raise ValueError(f"{p}: the list of entries is empty; no frame has keypoints")
    seen: dict[int, int] = {}
    kps = []
    for i, e in enumerate(raw):
        k, a = _coco_entry(p, i, e, seen)
        kps.append((k, i, a))
    conf = np.stack([a[:, 2] for _, _, a in kps])
    flags = bool(np.all(np.isin(conf, (0.0, 1.0, 2.0))) and np.any(conf == 2.0))
    _check_confidences(p, kps, flags)
    first, last = frame_range(p, list(seen))
    T = last - first + 1
    p17 = np.zeros((T, N_COCO, 2))
    c17 = np.zeros((T, N_COCO))
    for k, _, a in kps:
        p17[k - first] = a[:, :2]
        c17[k - first] = np.minimum(a[:, 2], 1.0) if flags else a[:, 2]
    pts, cf = from_coco(p17, c17)
    frames = np.arange(first, last + 1, dtype=np.int64)
    return Keypoints(points=pts, confidence=cf, frames=frames, source=str(p), image_size=size, fps=fps)


def _info_fps(p, info) -> float | None:
    """A COCO dataset file's ``info.fps`` (None when absent); ValueError naming the file
    when it is not a positive number."""
    if not isinstance(info, dict) or info.get("fps") is None:
        return None
    v = info["fps"]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < math.inf:
        raise ValueError(f"{p}: info.fps: expected a positive frame rate, got {v!r}")
    return float(v)


def _image_size(p, images) -> tuple | None:
    """The one (width, height) of a COCO dataset file's ``images`` (None when they give
    none); ValueError naming the image for a size that is not positive or differs."""
    if not isinstance(images, list):
        raise ValueError(f"{p}: field 'images' must be a list of image objects, got {type(images).__name__}")
    sizes = set()
    for i, im in enumerate(images):
        if not isinstance(im, dict) or "width" not in im or "height" not in im:
            continue
        w, h = im["width"], im["height"]
        if any(isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0 for v in (w, h)):
            raise ValueError(f"{p}: images[{i}]: width and height must be positive numbers, got {w!r}, {h!r}")
        sizes.add((float(w), float(h)))
    if len(sizes) > 1:
        raise ValueError(
            f"{p}: images of different sizes {sorted(sizes)}; the frames of one clip share one camera and size"
        )
    return sizes.pop() if sizes else None


def coco_entry(frame: int, points17, conf17) -> dict:
    """One frame's COCO result entry: keypoints [x, y, c] × 17 (a missing one 0, 0, 0
    as given), score the mean confidence of the keypoints present (0 when none)."""
    trip = np.concatenate([np.asarray(points17, float), np.asarray(conf17, float)[:, None]], axis=1).reshape(-1)
    have = np.asarray(conf17) > 0
    return {
        "image_id": int(frame),
        "category_id": 1,
        "keypoints": [float(x) for x in trip],
        "score": float(np.asarray(conf17)[have].mean()) if have.any() else 0.0,
    }


def write_coco(path, kp: Keypoints) -> None:
    """Write ``kp`` as COCO results JSON, one entry per frame (`to_coco`'s slots; a
    missing keypoint is 0, 0, 0; score = mean confidence of the keypoints written, 0
    when none).  Floats are written exactly; the file is written all at once."""

    kp = check(kp, f"write_coco({path})")
    p17, c17 = to_coco(kp.points, kp.confidence)
    entries = [coco_entry(int(frame), p17[t], c17[t]) for t, frame in enumerate(kp.frames)]
    text = json.dumps(entries, allow_nan=False)
    atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))
