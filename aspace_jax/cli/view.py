"""``aspace-jax view MOTION -o OUT.gif|OUT.mp4|OUT.html``: an animation of a tracked motion
(the JSON of ``track --keypoints -o``) or a motion-capture file
(`plots.animation.animate`): the skeleton in 3D over its ground path, with
``--keypoints``/``--camera`` the 2D keypoints and the reprojected estimate, with
``--truth`` a ground truth and the per-frame error; or a self-contained HTML viewer of
the motion and its truth (`plots.html_viewer`: play, scrub, orbit, toggles)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from aspace_jax.cli import gait as gait_cmd
from aspace_jax.cli._common import add_shared_args, emit, warn
from aspace_jax.core import camera as camera_mod
from aspace_jax.io import keypoints as kp_mod
from aspace_jax.io.mocap import frames as frames_mod
from aspace_jax.plots import animation, html_viewer

#: the output formats `view` writes
FORMATS = (*animation.FORMATS, ".html")


def register(sub) -> None:
    p = sub.add_parser(
        "view",
        help="an animated GIF (or an HTML viewer) of a tracked motion or a motion file: the skeleton in 3D, "
        "the keypoints and the reprojected estimate, the truth and the per-frame error",
    )
    gait_cmd.add_motion_input(p)
    add_shared_args(p, output=("OUT", "the animation (.gif, or .mp4 with the video extra) or the viewer page (.html)"))
    p.add_argument("--truth", metavar="MOTION", default=None, help="a ground truth in the motion's world frame")
    p.add_argument("--keypoints", metavar="FILE", default=None, help="the 2D keypoints the motion was tracked from")
    p.add_argument(
        "--camera",
        metavar="TOML",
        default=None,
        help="the camera of --keypoints (default: the one a track's JSON records)",
    )
    p.add_argument("--every", type=int, default=1, help="show every N-th frame (default 1)")
    p.set_defaults(func=run)


def check_args(args) -> None:
    """Refuse bad options before any work (ValueError naming the option)."""
    if Path(args.output).suffix.lower() not in FORMATS:
        raise ValueError(f"-o: expected an output ending in {', '.join(FORMATS)}, got {args.output}")
    if args.every < 1:
        raise ValueError(f"--every: expected a whole number >= 1, got {args.every}")
    if args.camera is not None and args.keypoints is None:
        raise ValueError("--camera: goes with --keypoints (the camera reprojects the estimate over them)")


def recorded_camera(args):
    """The camera a track's JSON records (``camera_used``, written by ``track
    --keypoints``), for --keypoints without --camera; ValueError when it has none."""
    raw = {}
    if Path(args.motion).suffix.lower() == ".json":
        raw = json.loads(Path(args.motion).read_text(encoding="utf-8"))
    if not isinstance(raw, dict) or not isinstance(raw.get("camera_used"), dict):
        raise ValueError(
            f"--keypoints: {args.motion} records no camera (a track's JSON does): give the camera (--camera TOML)"
        )
    return camera_mod.spec_from_table(raw["camera_used"], f"{args.motion}: camera_used")


def read_truth(args, motion):
    """The --truth motion at the motion's frame rate (linear in time) and length: T×15×3,
    NaN where it is shorter; a warning when the lengths differ by more than a frame."""
    truth = gait_cmd.read_motion(argparse.Namespace(**{**vars(args), "motion": args.truth}))
    G = truth.joints if truth.fps == motion.fps else frames_mod.resample(truth.joints, truth.fps, motion.fps)
    T = motion.joints.shape[0]
    n = min(T, G.shape[0])
    if abs(G.shape[0] - T) > 1:
        warn(args, f"--truth: {G.shape[0]} frames at {motion.fps:g} fps against the motion's {T}: compared over {n}")
    out = np.full(motion.joints.shape, np.nan)
    out[:n] = G[:n]
    return out


def run(args) -> int:
    check_args(args)
    motion = gait_cmd.read_motion(args)
    T = motion.joints.shape[0]
    truth = read_truth(args, motion) if args.truth else None
    if Path(args.output).suffix.lower() == ".html":
        if args.keypoints:
            raise ValueError("--keypoints: the HTML viewer draws the motion in 3D only; give them with a .gif or .mp4")
        html_viewer.write_html(args.output, motion.joints, motion.fps, truth=truth, title=motion.name)
        emit(
            args, {"motion": motion.source, "output": str(args.output), "frames": T}, f"view: {args.output}: {T} frames"
        )
        return 0
    kp = spec = None
    if args.keypoints:
        # the camera first: without one there is nothing to draw the keypoints against
        spec = camera_mod.load_toml(args.camera) if args.camera else recorded_camera(args)
        kp = kp_mod.read(args.keypoints)
        if kp.points.shape[0] != T:
            raise ValueError(f"{args.keypoints}: {kp.points.shape[0]} frames of keypoints against the motion's {T}")
    a = animation.animate(
        args.output,
        motion.joints,
        motion.fps,
        truth=truth,
        keypoints=None if kp is None else kp.points,
        camera=None if spec is None else spec.camera,
        fy_over_fx=1.0 if spec is None else float(spec.fy_over_fx),
        every=args.every,
        title=motion.name,
    )
    summary = {
        "motion": motion.source,
        "output": str(args.output),
        "frames": int(len(a.frames)),
        "gif_fps": a.fps,
        "mean_error_mm": None if a.error_mm is None else float(np.nanmean(a.error_mm)),
    }
    text = f"view: {args.output}: {len(a.frames)} of {T} frames at {a.fps:g} fps" + (
        "" if a.error_mm is None else f", mean error {summary['mean_error_mm']:.1f} mm (root-relative)"
    )
    emit(args, summary, text)
    return 0
