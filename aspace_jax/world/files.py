"""A world track from a keypoint file's record and a camera file's spec, and its output
files: JSON (`result_dict`, `write_json`, read back by `read_json`) and CSV (`write_csv`)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from aspace_jax.core import body
from aspace_jax.core import camera as camera_mod
from aspace_jax.core.files import atomic_write
from aspace_jax.io import keypoints as kp_mod
from aspace_jax.io.mocap import Motion
from aspace_jax.prior.action_model import ActionModel
from aspace_jax.tracker.state import TrackerConfig, TrackerParams
from aspace_jax.world.geometry import body_height
from aspace_jax.world.image_fit import ImageFitConfig
from aspace_jax.world.image_fit import fit as fit_to_image
from aspace_jax.world.pipeline import track
from aspace_jax.world.proportions import ProportionsConfig
from aspace_jax.world.results import WorldResult
from aspace_jax.world.state import WorldParams


def track_keypoints(
    key,
    model: ActionModel,
    kp,
    spec,
    fps: float,
    config: TrackerConfig | None = None,
    params: TrackerParams | None = None,
    wp: WorldParams = WorldParams(),
    height=None,
    min_confidence: float = 0.0,
    progress=None,
    person=None,
    proportions=ProportionsConfig(),
    image_fit: ImageFitConfig | None = ImageFitConfig(),
) -> WorldResult:
    """`track` on a `keypoints.Keypoints` record seen by a `camera.CameraSpec`: pixels
    brought to square pixels (`camera.square_pixels`), keypoints under
    ``min_confidence`` masked, confidences as the likelihood's weights; person: a
    `PersonConfig` to estimate the person's posture offset (default None: none),
    proportions: the `ProportionsConfig` of the limb proportions (default its defaults;
    None: the model's), as `track`; image_fit: the `ImageFitConfig` of the fit of the
    tracked joints, path, scale and proportions to the same keypoints afterwards
    (`image_fit.fit`; default its defaults), None for the filter's estimate."""

    if min_confidence > 0:
        kp = kp_mod.mask_low_confidence(kp, min_confidence)
    pts = np.asarray(camera_mod.square_pixels(np.asarray(kp.points, float), spec))
    conf = np.asarray(kp.confidence, float)
    res = track(
        key,
        model,
        pts,
        conf,
        spec.camera,
        fps,
        config,
        params,
        wp,
        height=height,
        progress=progress,
        person=person,
        proportions=proportions,
    )
    return res if image_fit is None else fit_to_image(res, pts, conf, spec.camera, image_fit, wp)


def json_floats(a) -> list:
    """A (T,) array as a JSON list: floats, None where not finite."""
    return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, float)]


def result_dict(res: WorldResult, frames=None) -> dict:
    """The JSON output of a world track: fps, joint_names, frames, joints (T,15,3) world
    metres, root (T,3), heading (T,) rad, log_likelihood and ess per frame (None for the
    initial search's frames), the start search's body scale, the body's height and limb
    lengths (with the proportions estimated: the final belief's, its mean also as
    ``proportions_log_ratios``, `proportions.SYMMETRIC`'s 8 or one per limb), and the
    root's spread per frame (``root_std_m``: [depth, across] m, null for the search's
    frames), and with the person's offset estimated its final mean (``person_offset``,
    36 direction cosines: the 12 limbs' x, y, z in the body frame)."""
    T = res.joints.shape[0]
    frames = np.arange(T) if frames is None else np.asarray(frames)
    return {
        "fps": float(res.fps),
        "joint_names": list(body.JOINTS),
        "frames": [int(f) for f in frames],
        "joints": np.round(res.joints, 6).tolist(),
        "root": np.round(res.root, 6).tolist(),
        "heading": np.round(res.heading, 6).tolist(),
        "log_likelihood": json_floats(res.log_lik),
        "ess": json_floats(res.ess),
        "rate": json_floats(res.rate),
        "scale": float(res.scale),
        "height_m": float(body_height(res.lengths)),
        "lengths": dict(zip(body.LIMB_NAMES, np.round(res.lengths, 6).tolist())),
        "initial_frames": int(res.d),
        # per frame [along the camera's line of sight, across it]: a weak depth shows here
        "root_std_m": [json_floats(r) for r in res.root_std] if res.root_std is not None else None,
        **({} if res.person is None else {"person_offset": np.round(np.asarray(res.person.mean), 6).tolist()}),
        **(
            {}
            if res.proportions is None
            else {"proportions_log_ratios": np.round(np.asarray(res.proportions.mean), 6).tolist()}
        ),
    }


def write_json(path, res: WorldResult, frames=None, extra: dict | None = None) -> None:
    """`result_dict` (plus ``extra``) as strict JSON, written whole (`core.files.atomic_write`)."""

    obj = {**result_dict(res, frames), **(extra or {})}
    atomic_write(path, lambda fh: json.dump(obj, fh, allow_nan=False), binary=False)


def read_json(path) -> Motion:
    """The motion of a world track's JSON (`write_json`): its fields fps and joints
    (T,15,3) world metres, Y up (joint_names, when present, must be `body.JOINTS`).
    -> `mocap.Motion` named after the file.  ValueError naming the file and the field for
    anything else (a partly valid file is refused whole); FileNotFoundError."""

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such file")
    try:
        obj = json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{p}: not a JSON file ({exc})") from None
    if not isinstance(obj, dict):
        raise ValueError(f"{p}: expected a JSON object with fields fps and joints, got {type(obj).__name__}")
    fps = obj.get("fps")
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"{p}: field 'fps': expected a positive frame rate, got {fps!r}")
    names = obj.get("joint_names")
    if names is not None and list(names) != list(body.JOINTS):
        raise ValueError(f"{p}: field 'joint_names': expected the 15 joints {', '.join(body.JOINTS)}, got {names!r}")
    try:
        joints = np.array(obj.get("joints"), dtype=np.float64)
    except (TypeError, ValueError):
        joints = None  # ragged lists, strings or nulls: not an array of numbers
    if joints is None or joints.ndim != 3 or joints.shape[1:] != (body.N_JOINTS, 3) or joints.shape[0] < 1:
        got = "missing" if "joints" not in obj else ("not numbers" if joints is None else f"shape {joints.shape}")
        raise ValueError(f"{p}: field 'joints': expected T×15×3 numbers (metres), got {got}")
    if not np.isfinite(joints).all():
        raise ValueError(f"{p}: field 'joints': holds a non-finite number")
    return Motion(joints=joints, fps=float(fps), name=p.stem, source=str(p))


def write_csv(path, res: WorldResult, frames=None) -> None:
    """The world joints as CSV rows ``frame,joint,x,y,z`` (metres)."""

    T = res.joints.shape[0]
    frames = np.arange(T) if frames is None else np.asarray(frames)

    def write(fh):
        fh.write("frame,joint,x,y,z\n")
        for t in range(T):
            for j, name in enumerate(body.JOINTS):
                x, y, z = res.joints[t, j]
                fh.write(f"{int(frames[t])},{name},{x:.6f},{y:.6f},{z:.6f}\n")

    atomic_write(path, write, binary=False)
