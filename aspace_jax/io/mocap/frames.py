"""The `Motion` record, the performance frame (fig. 4.2), walking-cycle segmentation
(§4.1.2) and resampling in time (`resample`).

A `Motion` holds the 15 joints of the body model (`body`) for every frame, in metres. `load` in this
package returns it in the performance frame; `load_world` keeps the capture's world frame
(Y up), which the tests use to check heights and speeds.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from aspace_jax.core import body, vectors


class Motion(NamedTuple):
    """One performance.  joints (T,15,3) float64 metres, joint order `body.JOINTS`."""

    joints: np.ndarray
    fps: float
    name: str
    source: str


def ground_hip_axis(l_hip, r_hip):
    """The hip line L-hip → R-hip projected on the ground (world Y up), not normalised.
    (…,3) -> (…,3), a new array."""
    z = np.asarray(r_hip, float) - np.asarray(l_hip, float)  # a new array
    z[..., 1] = 0.0
    return z


def heading_axes(l_hip, r_hip):
    """Unit ground-plane hip axis z′ and forward axis x′ = y′ × z′.  (…,3) -> (…,3), (…,3).

    Raises ValueError when the hip axis is vertical (no heading can be read from it)."""
    z = ground_hip_axis(l_hip, r_hip)
    n = np.linalg.norm(z, axis=-1, keepdims=True)
    if np.any(n < 1e-9):
        raise ValueError("performance frame: the hip axis is vertical, no heading can be defined")
    z = z / n
    y = np.broadcast_to(np.array([0.0, 1.0, 0.0]), z.shape)
    x = np.cross(y, z)
    return x, z


def hip_heading(joints):
    """Heading θ (rad) of each frame's hip line: the forward axis x′ of `heading_axes` is
    (cos θ, 0, −sin θ), the convention of the world tracker's heading.
    joints (…,15,3) -> (…,)."""
    j = np.asarray(joints, float)
    z = ground_hip_axis(j[..., body.L_HIP, :], j[..., body.R_HIP, :])
    # x′ = y × z = (z_z, 0, −z_x), so cos θ ∝ z_z and sin θ ∝ z_x
    return np.arctan2(z[..., 0], z[..., 2])


def performance_rotation(joints_world):
    """Rotation (3,3) whose rows are x′, y′, z′ of the performance frame (fig. 4.2).

    joints_world (T,15,3): z′ is the first frame's L-hip→R-hip axis projected on the
    ground, y′ the world vertical, x′ = y′ × z′ (the direction the subject faces)."""
    j0 = np.asarray(joints_world, float)[reference_frame(joints_world)]
    x, z = heading_axes(j0[body.L_HIP], j0[body.R_HIP])
    return np.stack([x, np.array([0.0, 1.0, 0.0]), z])


def reference_frame(joints_world) -> int:
    """The frame that anchors the performance frame: the first whose hips are both known
    (0 for a motion without missing joints; marker trials may start with a hip marker
    hidden).  ValueError when no frame has both hips."""
    j = np.asarray(joints_world, float)
    ok = np.isfinite(j[:, [body.L_HIP, body.R_HIP]]).all(axis=(1, 2))
    if not ok.any():
        raise ValueError("performance frame: no frame has both hips, no heading can be defined")
    return int(np.argmax(ok))


def to_performance_frame(joints_world):
    """World joints -> performance frame (fig. 4.2).  (T,15,3) -> (T,15,3).

    Origin at the first frame's pelvis (the first frame with both hips: `reference_frame`);
    axes from `performance_rotation`. One fixed frame for the whole performance, so the
    subject's path and turns stay visible in it.  Missing (NaN) joints stay NaN."""
    j = np.asarray(joints_world, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (body.N_JOINTS, 3) or j.shape[0] == 0:
        raise ValueError(f"performance frame: expected joints of shape (T,15,3) with T>=1, got {j.shape}")
    rot = performance_rotation(j)
    return (j - j[reference_frame(j), body.PELVIS]) @ rot.T


def _as_joints_fps(motion_or_joints, fps):
    if isinstance(motion_or_joints, Motion):
        return np.asarray(motion_or_joints.joints, float), float(fps or motion_or_joints.fps)
    if fps is None:
        raise ValueError("cycles: fps is required when joints are given as an array")
    return np.asarray(motion_or_joints, float), float(fps)


def heading_thigh_angle(joints):
    """Signed thigh angle (rad, left leg behind > 0) measured in each frame's own heading.

    joints (T,15,3), any frame with Y up -> (T,). Each frame is turned about the vertical
    so that its own hip axis is z′ before `body.thigh_angle`: the angle between the thighs
    is a property of the posture, so it must not depend on where the subject is heading
    (in one fixed frame a 90° turn would make it vanish)."""
    j = np.asarray(joints, float)
    x, z = heading_axes(j[:, body.L_HIP], j[:, body.R_HIP])
    y = np.broadcast_to(np.array([0.0, 1.0, 0.0]), x.shape)
    rot = np.stack([x, y, z], axis=-2)  # (T,3,3), rows = per-frame axes
    local = np.einsum("tij,tkj->tki", rot, j)
    return thigh_angle_np(local)


def thigh_angle_np(joints):
    """NumPy twin of `body.thigh_angle` (equal to it, tested): segmentation is an I/O step
    run once per file, and eager JAX would recompile its ops for every file length.
    joints (…,15,3) performance frame -> (…,) rad, left leg behind > 0."""
    j = np.asarray(joints, float)
    lt = j[..., body.L_KNEE, :] - j[..., body.L_HIP, :]
    rt = j[..., body.R_KNEE, :] - j[..., body.R_HIP, :]
    return np.arctan2(rt[..., 0], -rt[..., 1]) - np.arctan2(lt[..., 0], -lt[..., 1])


def cycle_peaks(motion_or_joints, fps=None, *, min_gap_s=0.4, smooth_s=0.05):
    """Frames of the maxima of the thigh angle with the left leg behind (§4.1.2).

    Returns a sorted int array. A maximum counts when it is a local maximum of the lightly
    smoothed signal (moving average over ``smooth_s`` seconds), is a real peak, i.e.
    lies above mean + ½·(90th percentile − mean) of the signal, and is at least
    ``min_gap_s`` seconds from any higher maximum kept (greedy non-maximum suppression).
    The threshold is above the plain mean because CMU walks start standing (angle ≈ 0,
    above the mean whenever the first step is a large negative swing), and a peak there
    would make a first "cycle" of one and a half strides."""
    joints, fps = _as_joints_fps(motion_or_joints, fps)
    if joints.shape[0] < 3:
        return np.zeros(0, dtype=int)
    a = heading_thigh_angle(joints)
    s = vectors.moving_average(a, vectors.odd_window(smooth_s, fps))
    interior = np.arange(1, len(s) - 1)
    if not np.isfinite(s).any():  # no frame with hips and knees
        return np.zeros(0, dtype=int)
    # nan-aware: frames a marker trial lacks (NaN) are never peaks and leave the threshold alone
    thr = np.nanmean(s) + 0.5 * (np.nanpercentile(s, 90) - np.nanmean(s))
    cand = interior[(s[1:-1] >= s[:-2]) & (s[1:-1] > s[2:]) & (s[1:-1] > thr)]
    min_gap = min_gap_s * fps
    kept: list[int] = []
    for i in cand[np.argsort(-s[cand], kind="stable")]:
        if all(abs(i - k) >= min_gap for k in kept):
            kept.append(int(i))
    return np.array(sorted(kept), dtype=int)


def cycles(motion_or_joints, fps=None, *, min_gap_s=0.4, max_len_s=2.0, smooth_s=0.05):
    """Complete walking cycles as [start, stop) frame pairs (§4.1.2).

    motion_or_joints: a `Motion` (its fps is used) or joints (T,15,3) with ``fps``. A cycle
    runs from one maximum of the thigh angle with the left leg behind (`cycle_peaks`) to
    the next; the frame of the next maximum starts the next cycle, hence stop is
    exclusive. Pairs longer than ``max_len_s`` (a stop or a missed step inside) are
    dropped, as the thesis drops incomplete cycles."""
    joints, fps = _as_joints_fps(motion_or_joints, fps)
    peaks = cycle_peaks(joints, fps, min_gap_s=min_gap_s, smooth_s=smooth_s)
    return [(int(a), int(b)) for a, b in zip(peaks[:-1], peaks[1:]) if (b - a) <= max_len_s * fps]


def cycle_performances(motion_or_joints, fps=None, **kw):
    """The complete cycles of a walk, each as its own performance (§4.1: "each cycle is
    segmented and considered as a performance of the action"), re-expressed in its own
    performance frame (fig. 4.2: origin at the cycle's first pelvis, z′ along its first
    hip axis).  -> (list of joints (T_i,15,3), list of (start, stop) in the input).

    Giving every cycle its own frame removes the slow heading drift of a trial from the
    postures, which would otherwise show up as spurious variance in the aSpace."""
    joints, fps = _as_joints_fps(motion_or_joints, fps)
    spans = cycles(joints, fps, **kw)
    return [to_performance_frame(joints[a:b]) for a, b in spans], spans


def mean_speed(joints_world, fps):
    """Mean ground speed (m/s) of the pelvis.  joints (T,15,3) Y up -> float."""
    p = np.asarray(joints_world, float)[:, body.PELVIS][:, [0, 2]]
    if len(p) < 2:
        return 0.0
    return float(np.linalg.norm(p[-1] - p[0]) / ((len(p) - 1) / fps))


#: joint permutation that swaps left and right (the pelvis, neck and head stay)
MIRROR_JOINTS = np.array([body.JOINT_INDEX[body.twin(n)] for n in body.JOINTS])


def mirror(joints, axis: int = 2):
    """The left-right mirror image of a motion: coordinate ``axis`` negated (a horizontal
    axis; 2 is z′, the hip axis of the performance frame) and every left joint swapped
    with its right twin.  (…,15,3) -> (…,15,3).

    A mirrored walk is a valid walk of a mirror-image body: limb lengths are kept with
    left and right exchanged, and its cycles (which start with the left leg behind) start
    half a cycle later.  Used to augment training with bodies the data does not hold."""
    out = np.array(joints, dtype=float)[..., MIRROR_JOINTS, :]
    out[..., axis] = -out[..., axis]
    return out


#: a frame-to-frame joint displacement above this many metres per second of capture is no
#: human motion (the fastest hand or foot moves at about 10-15 m/s; a converter's T-pose
#: or an all-zero frame beside real motion moves joints at hundreds of m/s)
MAX_JOINT_SPEED = 40.0
#: the most frames at either end of a take that `motion_span` may cut
MAX_TRIM = 10


class Span(NamedTuple):
    """The frames [start, stop) of a take that are motion (`motion_span`), and why the
    others are not (one line per cut end, empty when nothing is cut)."""

    start: int
    stop: int
    reasons: tuple


def _frame_kind(frame) -> str:
    """What a non-motion frame looks like, for the warning."""
    f = np.asarray(frame, float)
    rel = f - f[body.PELVIS]
    if np.allclose(f, f[body.PELVIS], atol=1e-6) or np.allclose(f, 0.0, atol=1e-9):
        return "all joints at one point (an all-zero frame)"
    arms = rel[[body.L_WRIST, body.R_WRIST]] - rel[[body.L_SHOULDER, body.R_SHOULDER]]
    if np.all(np.abs(arms[:, 1]) < 0.35 * np.linalg.norm(arms, axis=-1)):
        return "arms held out sideways (a T-pose)"
    return "a jump in the pose or the root"


def motion_span(joints_world, fps: float, *, max_speed: float = MAX_JOINT_SPEED, max_trim: int = MAX_TRIM) -> Span:
    """The frames of a take that are part of its motion.

    Converters and capture software put frames at the ends of a take that are not motion:
    a T-pose as the first frame (the cgspeed BVH release of CMU), all-zero frames, a root
    that jumps.  Such a frame is told by its distance to the frame next to it: some joint
    moves faster than ``max_speed`` m/s between the two.  Among the first and the last
    ``max_trim`` frames, everything up to the last such jump (from the start) or from the
    first (at the end) is cut.  A jump further inside the take is left alone: it is not
    an end-of-take artefact, and cutting there would hide it.  A take whose typical
    frame-to-frame speed is itself above a quarter of ``max_speed`` is not smooth motion
    (random test postures, a very low frame rate) and is left whole.

    joints_world (T,15,3) m (NaN for a missing joint: such frames never count as a jump);
    -> `Span`.  Pure NumPy; no frame is changed, only chosen."""
    j = np.asarray(joints_world, float)
    T = j.shape[0]
    if T < 3:
        return Span(0, T, ())
    step = np.linalg.norm(np.diff(j, axis=0), axis=-1)  # (T-1,15) metres per frame
    speed = np.max(np.where(np.isfinite(step), step, 0.0), axis=-1) * float(fps)  # (T-1,) fastest joint
    if np.median(speed) > 0.25 * max_speed:
        # not a smooth take (a few random postures, a file at a tiny frame rate): there is
        # no motion to tell an artefact from, so nothing is cut
        return Span(0, T, ())
    jump = speed > max_speed  # jump[t]: frame t -> t+1
    start, stop, reasons = 0, T, []
    head = np.flatnonzero(jump[:max_trim])
    if head.size:
        start = int(head[-1]) + 1
        kinds = sorted({_frame_kind(j[t]) for t in range(start)})
        reasons.append(f"first {start} frame(s) cut: not motion ({'; '.join(kinds)})")
    tail = np.flatnonzero(jump[max(start, T - 1 - max_trim) :]) + max(start, T - 1 - max_trim)
    if tail.size:
        stop = int(tail[0]) + 1
        kinds = sorted({_frame_kind(j[t]) for t in range(stop, T)})
        reasons.append(f"last {T - stop} frame(s) cut: not motion ({'; '.join(kinds)})")
    return Span(start, stop, tuple(reasons))


# ---------------------------------------------------------------- resampling in time


def check_fps(fn: str, name: str, v) -> float:
    """A frame rate argument ``name`` of function ``fn`` as a float; ValueError unless it
    is a positive finite number (not a bool)."""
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
    ratio = check_fps("resample", "fps_in", fps_in) / check_fps("resample", "fps_out", fps_out)
    T = j.shape[0]
    if T == 1:
        return j.copy()
    # the small margin keeps the last frame when (T−1)·fps_out/fps_in is an integer up to rounding
    n = int(math.floor((T - 1) / ratio + 1e-9)) + 1
    s = np.arange(n) * ratio  # fractional input frame of each output frame
    i0 = np.clip(np.floor(s).astype(np.int64), 0, max(T - 2, 0))
    return vectors.lerp(j, i0, i0 + 1, s - i0)
