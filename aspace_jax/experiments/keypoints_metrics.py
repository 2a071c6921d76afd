"""The scores of the keypoint-tracking harness (`experiments.keypoints`, step 4): body
and path headings, turn frames, root-relative MPJPE, one run's numbers, the gait
parameters against the truth's, and the targets a cell must meet."""

from __future__ import annotations

import numpy as np

from aspace_jax.core import body, metrics, vectors
from aspace_jax.evaluation.gait_parameters import gait_parameters
from aspace_jax.io.mocap.frames import hip_heading

#: what the harness must show (mm, degrees, ratios); `keypoints.markdown` marks each number
TARGETS = {
    "mpjpe_ratio": 1.5,  # keypoint / GT-root root-relative MPJPE
    "mpjpe_mm": {"S1": 40.0},  # root-relative MPJPE from the CSV, per named sequence
    "pelvis_mm": 100.0,
    "heading_deg": 10.0,  # mean (body heading)
    "heading_turn_max_deg": 15.0,  # largest over the turn frames (body heading)
    "coco_csv_mm": 5.0,
    "realtime": 1.0,  # seconds of video per second of compute (timing.json)
}

#: what the gait parameters from keypoints must show against the truth's (%, degrees);
#: reported, not among a cell's targets (a short sequence may hold too few strides)
GAIT_TARGETS = {"speed_pct": 5.0, "cadence_pct": 3.0, "stride_pct": 5.0, "knee_rmse_deg": 7.0, "hip_rmse_deg": 6.0}


def gait_errors(joints, truth, fps: float) -> dict | None:
    """The gait parameters of a tracked walk against those of its truth
    (`evaluation.gait_parameters`, each computed from its own joints and events):
    speed, cadence and stride length as signed % of the truth's, and the RMSE over the
    normalised cycle (0-100 %) between the mean sagittal knee and hip angle curves, the
    mean of the two sides (degrees).  joints, truth (T,15,3) m, y up.  -> dict, or None
    when either motion has too few strides for the parameters."""
    try:
        g_true = gait_parameters(truth, fps)
        g_est = gait_parameters(joints, fps)
    except ValueError:
        return None

    def pct(name):
        return float(100.0 * (getattr(g_est, name) / getattr(g_true, name) - 1.0))

    def rmse(curve):
        per_side = [
            np.sqrt(np.mean((getattr(getattr(g_est, s), curve).mean - getattr(getattr(g_true, s), curve).mean) ** 2))
            for s in ("left", "right")
        ]
        return float(np.mean(per_side))

    return {
        "speed_pct": pct("speed"),
        "cadence_pct": pct("cadence"),
        "stride_pct": pct("stride_length"),
        "knee_rmse_deg": rmse("knee"),
        "hip_rmse_deg": rmse("hip"),
        "truth": {"speed": g_true.speed, "cadence": g_true.cadence, "stride_length": g_true.stride_length},
    }


def mean_gait(per_run: list) -> dict | None:
    """The `gait_errors` of the runs that have them, averaged (signed % and RMSE), with
    the truth's values and how many runs they are ("runs"); None when no run has them
    (a run whose tracked heels give too few strides has none)."""
    have = [g for g in per_run if g is not None]
    if not have:
        return None
    out = {k: float(np.mean([g[k] for g in have])) for k in GAIT_TARGETS}
    out["truth"] = have[0]["truth"]
    out["runs"] = len(have)
    out["meets"] = {k: abs(out[k]) <= v for k, v in GAIT_TARGETS.items()}
    return out


def smooth_heading(heading, fps: float, smooth_s: float):
    """The heading (T,) rad unwrapped and averaged over a centred window of ``smooth_s``
    seconds (`vectors.odd_window`, edges held): over one stride the pelvis's own swing
    averages out and the walking direction is left.  -> (T,) rad."""
    return vectors.moving_average(np.unwrap(np.asarray(heading, float)), vectors.odd_window(smooth_s, fps))


def turn_frames(heading, fps: float, threshold_deg_s: float, smooth_s: float):
    """Frames where the heading (T,) rad, smoothed by a moving average over ``smooth_s``
    seconds, turns faster than ``threshold_deg_s``.  -> (T,) bool, (T,) rate deg/s."""
    smooth = smooth_heading(heading, fps, smooth_s)
    rate = np.degrees(np.gradient(smooth)) * fps if len(smooth) > 1 else np.zeros_like(smooth)
    return np.abs(rate) > threshold_deg_s, rate


def _wrap_deg(a):
    """Angles (rad) -> |a| wrapped into [0°, 180°]."""
    return np.abs(np.degrees(np.angle(np.exp(1j * np.asarray(a, float)))))


def root_relative_mm(est, gt):
    """Root-relative MPJPE per frame: eq. 6.1 (`metrics.joint_error_mm_f64`) with
    both poses moved to a common pelvis.  est, gt (…,15,3) m -> (…,) mm."""
    return metrics.joint_error_mm_f64(metrics.root_relative(est), metrics.root_relative(gt))


def scores(res, truth, truth_heading, turn, truth_path_heading) -> dict:
    """One run's numbers.  res: `world.WorldResult`; truth (T,15,3) world m;
    truth_heading (T,) rad, the truth's hip line; turn (T,) bool turn frames;
    truth_path_heading (T,) rad, the truth's hip line smoothed over a stride (its walking
    direction).  -> dict of floats (mm, deg).

    Two headings, each compared with its like: the *body* heading is the hip line of the
    estimated joints against the truth's hip line (both swing with the pelvis at every
    step); the *path* heading is the tracker's heading state (the direction the model's
    performance frame faces) against the truth's walking direction."""

    err_h = _wrap_deg(hip_heading(res.joints) - truth_heading)
    err_p = _wrap_deg(np.asarray(res.heading) - truth_path_heading)
    return {
        "mpjpe_mm": float(root_relative_mm(res.joints, truth).mean()),
        "pelvis_mm": float(1000.0 * np.linalg.norm(res.root - truth[:, body.PELVIS], axis=-1).mean()),
        "heading_deg": float(err_h.mean()),
        "heading_max_deg": float(err_h.max()),
        "heading_turn_max_deg": float(err_h[turn].max()) if turn.any() else None,
        "path_heading_deg": float(err_p.mean()),
        "path_turn_max_deg": float(err_p[turn].max()) if turn.any() else None,
        "scale": float(res.scale),
    }


def joint_distance_mm(a, b):
    """Mean joint distance per frame between two tracked motions (`world.WorldResult`),
    mm (eq. 6.1, one taken as the truth).  -> (T,)."""
    return metrics.joint_error_mm_f64(a.joints, b.joints)


def meets(row: dict) -> dict:
    """Each deterministic target of `TARGETS` that applies to a row -> met (bool)."""
    out = {
        "mpjpe_ratio": row["ratio"] <= TARGETS["mpjpe_ratio"],
        "pelvis_mm": row["pelvis_mm"] <= TARGETS["pelvis_mm"],
        "heading_deg": row["heading_deg"] <= TARGETS["heading_deg"],
        "coco_csv_mm": row["coco_csv_max_mm"] <= TARGETS["coco_csv_mm"],
    }
    if row["sequence"] in TARGETS["mpjpe_mm"]:
        out["mpjpe_mm"] = row["mpjpe_mm"] <= TARGETS["mpjpe_mm"][row["sequence"]]
    if row["heading_turn_max_deg"] is not None:
        out["heading_turn_max_deg"] = row["heading_turn_max_deg"] <= TARGETS["heading_turn_max_deg"]
    return out
