"""Tracking from 2D keypoint files in the world (`world.track`), scored against the
motion capture the keypoints were made from: the evaluation harness of keypoint tracking.

For each sequence of [data] (a catalogue test sequence: its catalogued frames of its
trial; a trial id: the whole trial), in the capture's world frame (Y up, floor y = 0)
at 120 fps, and each view of [eval]:

1. **The camera** (`camera.look_at`, f and image size of [camera], principal point at
   the image centre) stands ``camera.distance`` m from the pelvis path and
   ``camera.above_pelvis`` m above the sequence's mean pelvis height (about 1.2 m for
   the CMU subjects, whose pelvis is at 0.86-0.90 m), and looks at the path's middle at
   the mean pelvis height.  The walking direction u is the ground direction from the
   first to the last pelvis position; the path's middle is the centre of the path's
   bounding box in the (u, u⊥) frame.  *lateral*: on the walker's right of u, at the
   middle; *frontal*: on the line through the middle along u, ``distance`` m beyond the
   path's last point along u (the walker comes towards it).
2. **The inputs**, written into ``inputs/`` of the out folder for a user to inspect: the
   camera (``<sequence>_<view>.camera.toml``, `camera.save_toml`) and the keypoints
   (`keypoints.project_sequence` at eval.fps from 120 fps, eval.noise_px pixel noise,
   eval.drop of the keypoints dropped) as CSV (``.csv``) and COCO results JSON
   (``.json``).  The key of a cell is ``PRNGKey(experiment.seed)`` folded with a CRC of
   "<sequence>/<view>", so a cell's inputs do not depend on which other cells run.
3. **Tracking**: the files are read back (`keypoints.read`, `camera.load_toml`) and the
   CSV tracked with `world.track` (model resampled to eval.fps, N = tracker.particles,
   no height given, playback rates tracker.rates), eval.runs runs with keys split
   from the cell's key.
4. **Scores** against the truth resampled to eval.fps (what `project_sequence` returns),
   every frame (the first d from the initial search included): root-relative MPJPE
   (pelvis aligned, mean over all 15 joints, mm); mean pelvis position error (3D, mm);
   two mean heading errors (deg), each against its like: the *body* heading, the yaw of
   the hip line's perpendicular (forward x′ = y × (r_hip − l_hip) on the ground,
   x′ = (cos θ, 0, −sin θ), as in `world`) of the estimated joints against the truth's;
   and the *path* heading, the tracker's heading state (where the model's performance
   frame faces: it carries no pelvic swing) against the truth's hip-line heading
   averaged over eval.turn_smooth_s s (one stride: the pelvis swings its hip line by
   several degrees each step; what is left is the walking direction); for each, the
   largest error over the *turn frames*, where that smoothed truth heading turns faster
   than eval.turn_deg_s (a sequence without such frames has no turn score).  The
   targets apply to the body heading: a 1 s average flattens a pivot's onset and end,
   so the path heading is kept in the results as information, not scored; the body
   scale found vs the truth's, body_height(limb_lengths(truth)) /
   body_height(model.lengths).
5. **The ground-truth-root baseline**: `tracker.track_sequence` on the same 30 fps
   truth in its performance frame (`mocap.to_performance_frame`) with the model
   resampled to eval.fps, the same noise, all joints, eval.runs runs, the one rate 1
   and the likelihood's own default ``reduction`` (the sum of Table 6.3, whatever [tracker]
   sets for the keypoint tracker: the baseline is the shipped tracker); its camera is the
   keypoint camera carried into that frame (eval.baseline_camera = "same": the same
   view exactly) or `camera.viewpoint` of the frame at the same distance and height
   ("named").  Its root-relative MPJPE (frames d..T−1, against its own ground truth)
   and the ratio keypoint / GT-root.
6. **COCO vs CSV**: the COCO file and the CSV of what it holds (``.coco.csv``: the
   COCO mapping re-derives pelvis and neck from hips and shoulders, keeping them only
   when both are present, so the COCO file holds slightly less than the first CSV)
   tracked with run 0's key; the largest over frames of the mean joint distance between
   the two results (mm).  Its MPJPE beside the CSV's says what the re-derived joints
   cost.

Wall times go to timing.json (`timing_markdown`): the first call of run 0 (compiles),
a second call on the same input (eval.timing_pass; compile excluded) and the real-time
factor, seconds of video over seconds of that second call.
"""

from __future__ import annotations

import time
import zlib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax import world
from aspace_jax.core import body
from aspace_jax.core import camera as camera_mod
from aspace_jax.core.camera import Camera
from aspace_jax.datasets import catalogue
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.experiments import common, config
from aspace_jax.io import keypoints, mocap
from aspace_jax.io.mocap.frames import performance_rotation
from aspace_jax.plots import figures as plots
from aspace_jax.prior import frame_rate
from aspace_jax.tracker import TrackerConfig, sequence

#: what the harness must show (mm, degrees, ratios); `markdown` marks each number
TARGETS = {
    "mpjpe_ratio": 1.5,  # keypoint / GT-root root-relative MPJPE
    "mpjpe_mm": {"S1": 40.0},  # root-relative MPJPE from the CSV, per named sequence
    "pelvis_mm": 100.0,
    "heading_deg": 10.0,  # mean (body heading)
    "heading_turn_max_deg": 15.0,  # largest over the turn frames (body heading)
    "coco_csv_mm": 5.0,
    "realtime": 1.0,  # seconds of video per second of compute (timing.json)
}
FPS_IN = 120.0  # the CMU capture rate of `mocap.load_world`


# ----------------------------------------------------------------------------- geometry


def load_truth(name: str, data=None, action: str = "walk") -> dict:
    """A sequence's world joints at the capture rate.  name: a test sequence of the
    action's catalogue split ("S1": its catalogued frames) or a trial id ("16_17": the
    whole trial).  -> dict with 'name', 'trial', 'frames' [start, stop) in the trial,
    'joints' (T,15,3) m."""

    cat = catalogue.load()
    named = {k.lower(): k for k in cat.splits.get(action, catalogue.Split((), {})).test}
    root = datasets.data_dir(data)
    if name.lower() in named:
        seq = datasets.test_sequence(named[name.lower()], data, action=action)
        trial, (a, b) = seq.trial, seq.frames
        joints = mocap.load_world(datasets.trial_path(root, trial)).joints[a:b]
    else:
        trial = name
        joints = mocap.load_world(datasets.trial_path(root, trial)).joints
        a, b = 0, len(joints)
    return {"name": name, "trial": trial, "frames": (int(a), int(b)), "joints": np.asarray(joints, float)}


def walking_frame(pelvis) -> dict:
    """The walking direction and the path's middle of a pelvis path (T,3), world Y up.
    -> dict: 'u' (3,) unit ground direction first → last position, 'right' (3,) u × y
    (the walker's right), 'middle' (3,) centre of the path's bounding box in the
    (u, right) frame at the mean pelvis height, 'ahead' () metres from the middle to
    the path's furthest point along u."""
    p = np.asarray(pelvis, float)
    g = p[:, [0, 2]]
    step = g[-1] - g[0]
    n = float(np.linalg.norm(step))
    if n < 1e-6:
        raise ValueError("walking_frame: the path ends where it starts; no walking direction")
    u = np.array([step[0], 0.0, step[1]]) / n
    right = np.cross(u, [0.0, 1.0, 0.0])
    rel = p - p[0]
    along, across = rel @ u, rel @ right
    mid_a, mid_c = 0.5 * (along.min() + along.max()), 0.5 * (across.min() + across.max())
    middle = p[0] + mid_a * u + mid_c * right
    middle[1] = p[:, 1].mean()
    return {"u": u, "right": right, "middle": middle, "ahead": float(along.max() - mid_a)}


def view_camera(view: str, pelvis, cam: config.KeypointsCamera):
    """The keypoint camera of a view (module docstring, step 1).  pelvis (T,3) world.
    -> (`camera.CameraSpec`, position (3,))."""

    w = walking_frame(pelvis)
    up = np.array([0.0, cam.above_pelvis, 0.0])
    if view == "lateral":
        position = w["middle"] + cam.distance * w["right"] + up
    elif view == "frontal":
        position = w["middle"] + (w["ahead"] + cam.distance) * w["u"] + up
    else:
        raise ValueError(f"view: expected 'lateral' or 'frontal', got {view!r}")
    c = camera_mod.look_at(position, w["middle"], f=cam.f, c=(cam.width / 2.0, cam.height / 2.0))
    return camera_mod.CameraSpec(camera=c, width=float(cam.width), height=float(cam.height), fy_over_fx=1.0), position


def camera_in_performance_frame(camera, joints_world):
    """A world camera expressed in the performance frame of ``joints_world`` (T,15,3)
    (`mocap.to_performance_frame`: X′ = rot (X − p0)), so it sees the performance-frame
    joints where it saw the world ones.  -> `camera.Camera`."""

    j = np.asarray(joints_world, float)
    rot = performance_rotation(j)
    p0 = j[0, body.PELVIS]
    R, t = np.asarray(camera.R, float), np.asarray(camera.t, float)
    # X_c = R X + t with X = rotᵀ X′ + p0
    return Camera(
        f=jnp.asarray(float(camera.f)),
        c=jnp.asarray(np.asarray(camera.c, float)),
        R=jnp.asarray(R @ rot.T),
        t=jnp.asarray(R @ p0 + t),
    )


def hip_heading(joints):
    """Heading θ (rad) of each frame's hip line: forward x′ = y × (r_hip − l_hip) on the
    ground, x′ = (cos θ, 0, −sin θ) (as `world`).  joints (…,15,3) -> (…,)."""

    j = np.asarray(joints, float)
    h = j[..., body.R_HIP, :] - j[..., body.L_HIP, :]
    # x′ = (h_z, 0, −h_x), so cos θ ∝ h_z and sin θ ∝ h_x
    return np.arctan2(h[..., 0], h[..., 2])


def smooth_heading(heading, fps: float, smooth_s: float):
    """The heading (T,) rad unwrapped and averaged over a centred window of ``smooth_s``
    seconds (an odd number of frames, edges held): over one stride the pelvis's own swing
    averages out and the walking direction is left.  -> (T,) rad."""
    h = np.unwrap(np.asarray(heading, float))
    w = max(1, int(round(smooth_s * fps)))
    w += 1 - w % 2  # odd, so the average is centred
    pad = np.pad(h, w // 2, mode="edge")
    return np.convolve(pad, np.ones(w) / w, mode="valid")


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
    """Root-relative MPJPE per frame: both pelvis-aligned, mean over the 15 joints of the
    3D distance, mm.  est, gt (…,15,3) m -> (…,)."""

    e = np.asarray(est, float)
    g = np.asarray(gt, float)
    e = e - e[..., body.PELVIS : body.PELVIS + 1, :]
    g = g - g[..., body.PELVIS : body.PELVIS + 1, :]
    return 1000.0 * np.linalg.norm(e - g, axis=-1).mean(axis=-1)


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


# ----------------------------------------------------------------------------- one cell


def cell_key(seed: int, sequence: str, view: str):
    """The cell's key: PRNGKey(seed) folded with a CRC of "<sequence>/<view>"."""

    return jax.random.fold_in(jax.random.PRNGKey(int(seed)), zlib.crc32(f"{sequence}/{view}".encode()) & 0x7FFFFFFF)


def write_inputs(out_dir, stem: str, spec, kp) -> dict:
    """The cell's input files in ``out_dir/inputs``.  -> their paths relative to out_dir."""

    d = out_dir / "inputs"
    d.mkdir(parents=True, exist_ok=True)
    files = {"camera": f"inputs/{stem}.camera.toml", "csv": f"inputs/{stem}.csv", "coco": f"inputs/{stem}.json"}
    camera_mod.save_toml(out_dir / files["camera"], spec)
    keypoints.write_csv(out_dir / files["csv"], kp)
    keypoints.write_coco(out_dir / files["coco"], kp)
    return files


def track_cell(cfg: config.KeypointsConfig, model, seq: dict, view: str, variant: str, out_dir) -> tuple:
    """One sequence × view × variant (module docstring, steps 1-6).  -> (row dict,
    timing dict, curves dict of run 0 for the figure)."""

    ev, cam = cfg.eval, cfg.camera
    fps = float(ev.fps)
    J = seq["joints"]
    spec, position = view_camera(view, J[:, body.PELVIS], cam)
    k_obs, k_track, k_base = jax.random.split(cell_key(cfg.experiment.seed, seq["name"], view), 3)
    kp, truth = keypoints.project_sequence(k_obs, J, spec.camera, FPS_IN, fps, ev.noise_px, ev.drop)
    stem = f"{seq['name']}_{view}" + ("" if variant == "pft" else f"_{variant}")
    files = write_inputs(out_dir, stem, spec, kp)

    # what a user of the files would do: read them back
    spec_r = camera_mod.load_toml(out_dir / files["camera"])
    csv = keypoints.read(out_dir / files["csv"])
    coco = keypoints.read(out_dir / files["coco"])
    if spec_r.fy_over_fx != 1.0 or csv.points.shape[0] != truth.shape[0] or coco.points.shape[0] != truth.shape[0]:
        raise RuntimeError(f"{stem}: the input files did not read back to the sequence written")
    camera = spec_r.camera
    m30 = frame_rate.resample_rate(model, fps)
    tconf, params = common.tracker_setup(cfg, variant, int(m30.d))
    tconf = tconf.replace(rates=tuple(cfg.tracker.rates))
    th = hip_heading(truth)
    turn, rate = turn_frames(th, fps, ev.turn_deg_s, ev.turn_smooth_s)
    th_path = smooth_heading(th, fps, ev.turn_smooth_s)

    def run(key, kp_):
        return world.track(key, model, kp_.points, kp_.confidence, camera, fps, tconf, params)

    keys = jax.random.split(k_track, int(ev.runs))
    t0 = time.perf_counter()
    results = [run(keys[0], csv)]
    first_s = time.perf_counter() - t0
    results += [run(k, csv) for k in keys[1:]]
    second_s = None
    if ev.timing_pass:
        t0 = time.perf_counter()
        again = run(keys[0], csv)
        second_s = time.perf_counter() - t0
        if not np.array_equal(again.joints, results[0].joints):
            raise RuntimeError(f"{stem}: a second call with the same key gave other joints")
    per_run = [scores(r, truth, th, turn, th_path) for r in results]
    from_coco = run(keys[0], coco)
    # the CSV holding exactly what the COCO file holds (pelvis and neck re-derived): the
    # two readers and the COCO mapping must give the same motion
    keypoints.write_csv(out_dir / f"inputs/{stem}.coco.csv", coco)
    from_coco_csv = run(keys[0], keypoints.read(out_dir / f"inputs/{stem}.coco.csv"))
    dist_mm = lambda a, b: 1000.0 * np.linalg.norm(a.joints - b.joints, axis=-1).mean(axis=-1)  # noqa: E731
    coco_mm = dist_mm(from_coco, from_coco_csv)
    # the same distance between two seeds on the CSV: what the tracker's own randomness gives
    seeds_mm = dist_mm(results[1], results[0]) if len(results) > 1 else None

    # the ground-truth-root baseline, in the truth's performance frame
    perf = mocap.to_performance_frame(truth)
    if ev.baseline_camera == "same":
        base_cam = camera_in_performance_frame(camera, truth)
    else:
        base_cam = camera_mod.viewpoint(
            view,
            perf[:, body.PELVIS],
            distance=cam.distance,
            height=cam.above_pelvis,
            f=cam.f,
            c=(cam.width / 2.0, cam.height / 2.0),
        )
    t0 = time.perf_counter()
    base_conf = tconf.replace(reduction=TrackerConfig.defaults(variant).reduction, rates=(1.0,))
    base = sequence.track_sequence(
        k_base, m30, perf, base_cam, None, base_conf, params, int(ev.runs), float(ev.noise_px)
    )
    base_s = time.perf_counter() - t0
    base_mm = root_relative_mm(base.joints, perf[base.frames][None]).mean(axis=-1)  # (R,)

    uv = csv.points
    present = csv.confidence > 0
    inside = present & (uv[..., 0] >= 0) & (uv[..., 0] < cam.width) & (uv[..., 1] >= 0) & (uv[..., 1] < cam.height)
    mean = lambda k: float(np.mean([r[k] for r in per_run]))  # noqa: E731
    mpjpe = np.array([r["mpjpe_mm"] for r in per_run])
    scale_true = float(world.body_height(body.limb_lengths(truth)) / world.body_height(model.lengths))
    T = int(truth.shape[0])
    row = {
        "sequence": seq["name"],
        "trial": seq["trial"],
        "frames": list(seq["frames"]),
        "view": view,
        "tracker": variant,
        "n_frames": T,
        "seconds": T / fps,
        "d": int(m30.d),
        "camera_position": position,
        "camera_height_m": float(position[1]),
        "keypoints_present": float(present.mean()),
        "keypoints_in_image": float(inside.sum() / max(present.sum(), 1)),
        "files": files,
        "mpjpe_mm": float(mpjpe.mean()),
        "mpjpe_std_mm": float(mpjpe.std()),
        "pelvis_mm": mean("pelvis_mm"),
        "heading_deg": mean("heading_deg"),
        "heading_max_deg": max(r["heading_max_deg"] for r in per_run),
        "turn_frames": int(turn.sum()),
        "truth_turn_deg": float(np.degrees(np.unwrap(th)[-1] - np.unwrap(th)[0])),
        "max_turn_rate_deg_s": float(np.abs(rate).max()),
        "heading_turn_max_deg": (max(r["heading_turn_max_deg"] for r in per_run) if turn.any() else None),
        "path_heading_deg": mean("path_heading_deg"),
        "path_turn_max_deg": (max(r["path_turn_max_deg"] for r in per_run) if turn.any() else None),
        "scale": mean("scale"),
        "scale_true": scale_true,
        "scale_error_pct": 100.0 * (mean("scale") / scale_true - 1.0),
        "gt_root_mpjpe_mm": float(base_mm.mean()),
        "gt_root_mpjpe_std_mm": float(base_mm.std()),
        "gt_root_frames": [int(base.frames[0]), int(base.frames[-1]) + 1],
        "ratio": float(mpjpe.mean() / base_mm.mean()),
        "coco_csv_max_mm": float(coco_mm.max()),
        "coco_csv_mean_mm": float(coco_mm.mean()),
        "coco_mpjpe_mm": scores(from_coco, truth, th, turn, th_path)["mpjpe_mm"],
        "seeds_max_mm": None if seeds_mm is None else float(seeds_mm.max()),
        "coco_csv_tracked_max_mm": float(coco_mm[int(m30.d) :].max()),
        "runs": per_run,
    }
    row["meets"] = meets(row)
    timing = {
        "sequence": seq["name"],
        "view": view,
        "tracker": variant,
        "video_s": T / fps,
        "first_call_s": first_s,
        "second_call_s": second_s,
        "realtime": (T / fps) / second_s if second_s else None,
        "gt_root_s": base_s,
    }
    curves = {
        "truth_root": truth[:, body.PELVIS],
        "root": results[0].root,
        "truth_heading": np.unwrap(th),
        "truth_path_heading": th_path,
        "heading": hip_heading(results[0].joints),
        "path_heading": np.asarray(results[0].heading),
        "turn": turn,
        "camera": position,
    }
    return row, timing, curves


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


# ----------------------------------------------------------------------------- the experiment


def run(cfg: config.KeypointsConfig, out_dir, progress, data=None) -> dict:
    """Every sequence × view × variant.  -> results (rows, the model's summary, the
    settings); wall times under 'timing'."""

    out_dir = Path(out_dir)
    # every sequence loads before any work: a bad name fails at once
    seqs = []
    for name in cfg.data.sequences:
        try:
            seqs.append(load_truth(name, data, cfg.data.action))
        except (ValueError, FileNotFoundError) as exc:
            raise ValueError(f"key 'data.sequences': {name!r}: {exc}") from None
    model, train = common.train_model(cfg, data)
    if model.lengths is None:
        raise ValueError("the trained model has no body proportions (ActionModel.lengths)")
    grid = [(s, v, t) for s in seqs for v in cfg.eval.views for t in cfg.tracker.variants]
    bar = progress(len(grid), cfg.experiment.name)
    rows, timing, curves = [], [], {}
    for seq, view, variant in grid:
        row, tim, cur = track_cell(cfg, model, seq, view, variant, out_dir)
        rows.append(row)
        timing.append(tim)
        curves[(seq["name"], view, variant)] = cur
        bar.update()
    bar.close()
    figures = [figure(curves, rows, float(cfg.eval.fps), out_dir / "keypoints.png")]
    return {
        "train": train,
        "cells": rows,
        "targets": TARGETS,
        "figures": figures,
        "sequences": [
            {
                "name": s["name"],
                "trial": s["trial"],
                "frames": list(s["frames"]),
                "n_frames_capture": int(len(s["joints"])),
            }
            for s in seqs
        ],
        "camera": {
            "distance_m": cfg.camera.distance,
            "above_pelvis_m": cfg.camera.above_pelvis,
            "f_px": cfg.camera.f,
            "image": [cfg.camera.width, cfg.camera.height],
        },
        "eval": {
            "runs": cfg.eval.runs,
            "fps": cfg.eval.fps,
            "fps_in": FPS_IN,
            "noise_px": cfg.eval.noise_px,
            "drop": cfg.eval.drop,
            "turn_deg_s": cfg.eval.turn_deg_s,
            "turn_smooth_s": cfg.eval.turn_smooth_s,
            "baseline_camera": cfg.eval.baseline_camera,
        },
        "tracker": {
            "particles": cfg.tracker.particles,
            "variants": list(cfg.tracker.variants),
            "b_filt": cfg.tracker.b_filt,
            "rates": list(cfg.tracker.rates),
        },
        "timing": {"cells": timing, "timing_pass": cfg.eval.timing_pass},
    }


def figure(curves: dict, rows: list, fps: float, path) -> str:
    """Truth vs estimated (run 0) pelvis path from above and heading over time, one row
    per turning sequence (the first sequence when none turns).  curves: (sequence,
    view, variant) -> `track_cell`'s curves; fps: their rate.  -> the file name."""

    plt = plots.plt
    turning = list(dict.fromkeys(r["sequence"] for r in rows if r["turn_frames"] > 0))
    names = turning or [rows[0]["sequence"]]
    fig, axes = plt.subplots(len(names), 2, figsize=(11, 4.2 * len(names)), squeeze=False)
    colours = {"lateral": "tab:blue", "frontal": "tab:orange"}
    for (ax_p, ax_h), name in zip(axes, names):
        cells = [(k, c) for k, c in curves.items() if k[0] == name]
        truth = cells[0][1]
        ax_p.plot(truth["truth_root"][:, 0], truth["truth_root"][:, 2], "k-", lw=2, label="truth")
        t = np.arange(len(truth["truth_heading"])) / fps
        ax_h.plot(t, np.degrees(truth["truth_heading"]), "k-", lw=2, label="truth, body (hip line)")
        ax_h.plot(t, np.degrees(truth["truth_path_heading"]), "k:", lw=1.5, label="truth, path (over a stride)")
        if truth["turn"].any():
            ax_h.fill_between(
                t, 0, 1, where=truth["turn"], transform=ax_h.get_xaxis_transform(), color="0.85", label="turn frames"
            )
        for (_, view, variant), c in cells:
            lab = view + ("" if variant == "pft" else f" {variant.upper()}")
            col = colours.get(view)
            ax_p.plot(c["root"][:, 0], c["root"][:, 2], "--", color=col, label=f"estimate, {lab} camera")
            ax_p.plot(c["camera"][0], c["camera"][2], "^", color=col, ms=9)
            # the estimate's headings unwrapped next to the truth's
            for key, style, what in (("heading", "--", "body"), ("path_heading", ":", "path")):
                h = np.unwrap(c[key])
                h += 2 * np.pi * np.round((truth["truth_heading"][0] - h[0]) / (2 * np.pi))
                ax_h.plot(t, np.degrees(h), style, color=col, label=f"estimate, {lab}, {what}")
        ax_p.set_aspect("equal", adjustable="datalim")
        ax_p.set_xlabel("world x (m)")
        ax_p.set_ylabel("world z (m)")
        ax_p.set_title(f"{name}: pelvis path from above (▲ cameras)")
        ax_p.legend(fontsize=8)
        ax_h.set_xlabel("time (s)")
        ax_h.set_ylabel("heading θ (deg)")
        ax_h.set_title(f"{name}: heading")
        ax_h.legend(fontsize=8)
    plots.save_figure(fig, path)
    return path.name


def _mark(value, ok, spec: str = ".1f") -> str:
    """A number (or already formatted text) with ✓ / ✗ for its target (ok None: none)."""
    s = value if isinstance(value, str) else common.fmt(value, spec)
    return s if ok is None or s == "–" else s + (" ✓" if ok else " ✗")


def markdown(results: dict) -> str:
    """The table per sequence × view (× variant) with each number marked against its
    target, the targets, and the figure."""
    rows = results["cells"]
    T = results["targets"]
    ev, cam, trk = results["eval"], results["camera"], results["tracker"]
    variants = trk["variants"]
    head = (
        ["sequence", "view"]
        + (["tracker"] if len(variants) > 1 else [])
        + [
            "frames",
            "MPJPE (mm)",
            "GT-root (mm)",
            "ratio",
            "pelvis (mm)",
            "heading (°)",
            "turn max (°)",
            "scale found / true",
            "COCO−CSV max (mm) (seeds)",
        ]
    )
    body = []
    for r in rows:
        m = r["meets"]
        body.append(
            [r["sequence"], r["view"]]
            + ([r["tracker"].upper()] if len(variants) > 1 else [])
            + [
                str(r["n_frames"]),
                _mark(
                    f"{common.fmt(r['mpjpe_mm'], '.1f')} ± {common.fmt(r['mpjpe_std_mm'], '.1f')}", m.get("mpjpe_mm")
                ),
                f"{common.fmt(r['gt_root_mpjpe_mm'], '.1f')} ± {common.fmt(r['gt_root_mpjpe_std_mm'], '.1f')}",
                _mark(r["ratio"], m["mpjpe_ratio"], ".2f"),
                _mark(r["pelvis_mm"], m["pelvis_mm"], ".0f"),
                _mark(r["heading_deg"], m["heading_deg"]),
                _mark(r["heading_turn_max_deg"], m.get("heading_turn_max_deg")),
                f"{r['scale']:.3f} / {r['scale_true']:.3f} ({r['scale_error_pct']:+.1f} %)",
                _mark(r["coco_csv_max_mm"], m["coco_csv_mm"]) + f" ({common.fmt(r['seeds_max_mm'], '.0f')})",
            ]
        )
    s1 = ", ".join(f"≤ {v:g} mm on {k}" for k, v in T["mpjpe_mm"].items())
    failed = [f"{r['sequence']}/{r['view']}: {k}" for r in rows for k, ok in r["meets"].items() if not ok]
    n_checks = sum(len(r["meets"]) for r in rows)
    turns = "; ".join(
        f"{r['sequence']}: {r['turn_frames']} turn frames (truth turns {r['truth_turn_deg']:+.0f}°, "
        f"at most {r['max_turn_rate_deg_s']:.0f}°/s)"
        for r in rows
        if r["view"] == rows[0]["view"] and r["tracker"] == rows[0]["tracker"]
    )
    first = rows[0]
    coco = ", ".join(f"{r['sequence']}/{r['view']} {r['coco_mpjpe_mm']:.1f} mm" for r in rows)
    return "\n".join(
        [
            f"Tracking from 2D keypoint files in the world (`world.track`: root, heading, body size and first postures "
            f"estimated; no ground truth given), {'/'.join(v.upper() for v in variants)}, N = {trk['particles']}, "
            f"{ev['runs']} runs per cell (mean ± run std).  Inputs: CMU motion capture projected at {ev['fps']:g} fps "
            f"(from {ev['fps_in']:g}), {ev['noise_px']:g} px noise, {100 * ev['drop']:g} % of keypoints "
            f"dropped, written as CSV and COCO JSON with the camera TOML (`inputs/`); f = {cam['f_px']:g} px, "
            f"{cam['image'][0]}×{cam['image'][1]}, camera {cam['distance_m']:g} m from the path, "
            f"{cam['above_pelvis_m']:g} m above the mean pelvis height (≈ {first['camera_height_m']:.2f} m for "
            f"{first['sequence']}).",
            "",
            common.md_table(body, head),
            "",
            f"MPJPE: root-relative (pelvis aligned), all 15 joints, every frame, from the CSV.  GT-root: "
            f"`tracker.track_sequence` (root, limb lengths and first d postures from the truth) on the same "
            f"{ev['fps']:g} fps sequence, noise and joints, camera '{ev['baseline_camera']}', frames d..T−1.  Pelvis: "
            f"mean 3D error.  Heading: mean |θ − θ_true| between the hip lines' perpendiculars of the "
            f"estimated and the true joints (both swing with the pelvis at each step).  Turn max: the largest "
            f"over the frames whose truth heading, smoothed over {ev['turn_smooth_s']:g} s, turns faster than "
            f"{ev['turn_deg_s']:g}°/s ({turns}).  Scale: the body scale found (mean of runs) / the truth's body height "
            f"over the model body's.  COCO−CSV: the COCO file and the CSV of its content, both tracked with run 0's "
            f"key, largest per-frame mean joint distance (every frame, the initial search's d included); in brackets "
            f"the same distance "
            f"between the CSV's runs 0 and 1 (two seeds, '–' with one run): the tracker's own spread.  MPJPE from the "
            f"COCO file: {coco}.",
            "",
            f"Targets: MPJPE ≤ {T['mpjpe_ratio']:g}× GT-root and {s1}; pelvis ≤ {T['pelvis_mm']:g} mm; heading ≤ "
            f"{T['heading_deg']:g}° mean, ≤ {T['heading_turn_max_deg']:g}° through a turn; COCO−CSV ≤ "
            f"{T['coco_csv_mm']:g} mm; real-time factor ≥ {T['realtime']:g} (timing table).  Met: "
            f"{n_checks - len(failed)} of {n_checks}" + (f"; missed: {', '.join(failed)}." if failed else "."),
            "",
            f"![truth vs estimate: pelvis path and heading]({results['figures'][0]})",
        ]
    )


def timing_markdown(timing: dict) -> str:
    """Wall time of tracking per cell and the real-time factor (this machine)."""
    cells = timing.get("cells", [])
    if not cells:
        return ""
    rows = [
        [
            t["sequence"],
            t["view"],
            t["tracker"].upper(),
            common.fmt(t["video_s"], ".2f"),
            common.fmt(t["first_call_s"], ".1f"),
            common.fmt(t["second_call_s"], ".2f"),
            _mark(t["realtime"], None if t["realtime"] is None else t["realtime"] >= TARGETS["realtime"], ".2f"),
            common.fmt(t["gt_root_s"], ".1f"),
        ]
        for t in cells
    ]
    return "\n".join(
        [
            "Wall time of `world.track` on run 0's input: the first call (compiles) and a "
            "second call on the same input "
            "(compile excluded); real-time factor = seconds of video / seconds of the second call.  GT-root: the "
            "baseline's call, all runs at once, compile included.",
            "",
            common.md_table(
                rows,
                [
                    "sequence",
                    "view",
                    "tracker",
                    "video (s)",
                    "first call (s)",
                    "second call (s)",
                    f"real-time factor (≥ {TARGETS['realtime']:g})",
                    "GT-root (s)",
                ],
            ),
        ]
    )
