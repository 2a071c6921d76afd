"""``aspace-jax track --keypoints FILE``: 3D motion from a 2D keypoint file, with no
ground truth (`aspace_jax.world`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import numpy as np

from aspace_jax import world
from aspace_jax.cli import gait as gait_cmd
from aspace_jax.cli._common import check_output, person_choice, print_json, progress, table, warn
from aspace_jax.core import camera as camera_mod
from aspace_jax.evaluation import gait_report
from aspace_jax.io import keypoints
from aspace_jax.io.mocap.bvh_write import write_bvh
from aspace_jax.plots import animation
from aspace_jax.plots import world as plots_world
from aspace_jax.prior import frame_rate, model_file
from aspace_jax.tracker import TrackerConfig, TrackerParams


def _add_default_camera_args(g) -> None:
    """The options that describe the default camera (`camera_spec`) on argument group g."""
    g.add_argument(
        "--camera-height",
        type=float,
        default=None,
        metavar="M",
        help="the default camera's height above the floor, metres (default 1)",
    )
    g.add_argument(
        "--tilt",
        type=float,
        default=None,
        metavar="DEG",
        help="the default camera's pitch, degrees down from level (negative: up; default 0)",
    )
    lens = g.add_mutually_exclusive_group()
    lens.add_argument(
        "--focal", type=float, default=None, metavar="PX", help="the default camera's focal length, pixels"
    )
    lens.add_argument(
        "--fov",
        type=float,
        default=None,
        metavar="DEG",
        help="the default camera's field of view across the image's longer side, degrees (default about 53: "
        "f = the longer side)",
    )


def add_args(p) -> None:
    """The keypoint options of ``track``."""
    g = p.add_argument_group("keypoint input (no ground truth; replaces --test)")
    g.add_argument(
        "--keypoints",
        metavar="FILE",
        default=None,
        help="2D keypoints: COCO-17 results JSON (.json) or frame,joint,x,y,confidence CSV (.csv)",
    )
    g.add_argument(
        "--camera",
        metavar="TOML",
        default=None,
        help="calibrated camera ([camera] f or fx/fy, c, R, t; world Y up, floor y = 0); default: a "
        "level camera 1 m above the floor, f = the image's longer side (--camera-height, --tilt, --focal "
        "or --fov change it)",
    )
    g.add_argument(
        "--image-size",
        nargs=2,
        type=float,
        metavar=("W", "H"),
        default=None,
        help="image size in pixels, required for the default camera unless the keypoint file records it "
        "(a COCO dataset file's images do; the default camera's focal length and centre come from it)",
    )
    _add_default_camera_args(g)
    g.add_argument(
        "--fps",
        type=float,
        default=None,
        help="frame rate of the keypoints (default: the file's, as 'detect' writes it, else 30)",
    )
    g.add_argument(
        "--height",
        type=float,
        default=None,
        metavar="METRES",
        help="the person's height, heel joint to head joint (about standing height − 0.1 m), as a prior: the "
        "start search keeps within ±6 %% of it (sd 3 %%) and warns when the keypoints fit best at that edge; "
        "default: estimated",
    )
    g.add_argument(
        "--min-confidence",
        type=float,
        default=0.1,
        help="keypoints below this confidence count as missing (default 0.1)",
    )
    g.add_argument(
        "--leg-swap",
        type=float,
        default=0.0,
        metavar="P",
        help="the probability that the detector swapped a frame's left and right legs, as detectors do when "
        "the legs cross in a side view (default 0: none); the likelihood then weighs both labellings",
    )
    add_estimate_args(g)
    g.add_argument("-o", "--output", metavar="JSON", default=None, help="the 3D motion as JSON (required)")
    g.add_argument("--csv", metavar="CSV", default=None, help="also the joints as frame,joint,x,y,z CSV")
    g.add_argument("--bvh", metavar="BVH", default=None, help="also the 15-joint skeleton as BVH")
    g.add_argument(
        "--animate",
        metavar="GIF|MP4",
        default=None,
        help="also an animation (.gif, or .mp4 with the video extra) of the motion found over the keypoints "
        "(as 'aspace-jax view' draws it)",
    )
    g.add_argument(
        "--gait",
        action="store_true",
        help="also the gait parameters of the motion found (as 'aspace-jax gait' gives them)",
    )


#: the keypoints' frame rate when neither --fps nor the file gives one
DEFAULT_FPS = 30.0


def add_estimate_args(g) -> None:
    """What ``track --keypoints`` estimates beyond the body's size and path (group g)."""
    g.add_argument(
        "--proportions",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="estimate the person's limb proportions from the keypoints as the track goes (aspace_jax.world."
        "proportions), not only their size; the JSON's lengths are then the estimate's (default on; "
        "--no-proportions keeps the model's proportions at the searched size)",
    )
    g.add_argument(
        "--image-fit",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="after the filter, fit the joints, the pelvis path, the body's scale and its limb proportions to the "
        "keypoints: each limb moves where the keypoints show it across the line of sight, the track holding it "
        "along it (aspace_jax.world.image_fit; default on; --no-image-fit gives the filter's estimate)",
    )


def check_args(args) -> None:
    """Refuse bad keypoint options before any work (ValueError naming the option)."""
    if args.test:
        raise ValueError("--keypoints and --test: give one of them (--test tracks a mocap file's own projection)")
    if not args.output:
        raise ValueError("-o: --keypoints needs an output file, -o OUT.json")
    if args.fps is not None and not args.fps > 0:
        raise ValueError(f"--fps: expected a positive frame rate, got {args.fps}")
    if args.height is not None and not 0.5 < args.height < 3.0:
        raise ValueError(f"--height: expected metres between 0.5 and 3, got {args.height}")
    if not 0.0 <= args.leg_swap < 1.0:
        raise ValueError(f"--leg-swap: expected a probability in [0, 1), got {args.leg_swap}")
    if not 0.0 <= args.min_confidence < 1.0:
        raise ValueError(f"--min-confidence: expected a value in [0, 1), got {args.min_confidence}")
    if args.image_size is not None and min(args.image_size) <= 0:
        raise ValueError(f"--image-size: expected positive pixels, got {args.image_size}")
    if args.animate and Path(args.animate).suffix.lower() not in animation.FORMATS:
        raise ValueError(f"--animate: expected a file ending in {', '.join(animation.FORMATS)}, got {args.animate}")
    for value, option in ((args.csv, "--csv"), (args.bvh, "--bvh"), (args.animate, "--animate")):
        if value:
            check_output(value, option=option, force=args.force)


#: the options that describe the default camera (`camera_spec`): attribute, flag
DEFAULT_CAMERA_OPTIONS = (
    ("camera_height", "--camera-height"),
    ("tilt", "--tilt"),
    ("focal", "--focal"),
    ("fov", "--fov"),
)


#: `core.camera.default_camera`'s arguments and the options that give them
LIBRARY_ARGUMENTS = (
    ("camera_height", "--camera-height"),
    ("tilt_deg", "--tilt"),
    ("focal", "--focal"),
    ("fov_deg", "--fov"),
)


def _height(args) -> float:
    return 1.0 if args.camera_height is None else float(args.camera_height)


def image_size(args, kp=None):
    """The image size of the default camera: ``--image-size``, else the keypoint file's
    own (``kp.image_size``, a COCO dataset file records it).  ValueError naming the
    option when neither gives it."""
    if args.image_size is not None:
        return tuple(args.image_size)
    if kp is not None and kp.image_size is not None:
        return tuple(kp.image_size)
    raise ValueError(
        "--image-size: give the image's size in pixels (--image-size W H) for the default camera, or a "
        "calibrated --camera; this keypoint file does not record it, and a wrong size puts the person at "
        "the wrong depth and size"
    )


def camera_spec(args, kp=None):
    """The camera of a ``track --keypoints`` run: the ``--camera`` file, else the default
    camera (`core.camera.default_camera`) of the image size (`image_size`) with
    ``--camera-height``, ``--tilt`` and ``--focal`` or ``--fov``.  kp: the keypoints read
    (their file's image size).  -> `core.camera.CameraSpec`.  ValueError naming the
    option for a default-camera option given with ``--camera``, no image size, or a
    value out of range."""
    if args.camera:
        given = [flag for name, flag in DEFAULT_CAMERA_OPTIONS if getattr(args, name, None) is not None]
        if given:
            raise ValueError(f"{given[0]}: describes the default camera; the --camera file gives its own")
        return camera_mod.load_toml(args.camera)
    kw = {"tilt_deg": args.tilt or 0.0, "focal": args.focal, "fov_deg": args.fov}
    size = image_size(args, kp)
    try:
        return camera_mod.default_camera(*size, camera_height=_height(args), **kw)
    except ValueError as exc:
        # the library names its arguments; the user gave options
        msg = str(exc).replace("default_camera: ", "")
        for name, flag in LIBRARY_ARGUMENTS:
            msg = msg.replace(name, flag)
        raise ValueError(msg) from None


def check_inside_image(args, kp, spec) -> None:
    """Refuse keypoints that reach well outside the image the camera was given for (more
    than 5 % of its size past an edge): the image size, or the camera, is not that of
    the clip.  ValueError naming the option; nothing is checked for a camera file that
    gives no image size."""
    if spec.width is None or spec.height is None:
        return
    pts = np.asarray(kp.points, float)
    seen = np.isfinite(pts).all(-1)
    if not seen.any():
        return
    u, v = pts[seen][:, 0], pts[seen][:, 1]
    W, H = float(spec.width), float(spec.height)
    if u.min() < -0.05 * W or u.max() > 1.05 * W or v.min() < -0.05 * H or v.max() > 1.05 * H:
        option = "--camera" if args.camera else "--image-size"
        raise ValueError(
            f"{option}: the keypoints reach u {u.min():.0f}..{u.max():.0f}, v {v.min():.0f}..{v.max():.0f} px, "
            f"outside the {W:g}x{H:g} image; give the clip's own image size"
        )


def run(args, rates=(1.0,)) -> int:
    """Read the keypoints and the camera, track (at the playback ``rates``, parsed
    --rates), write the outputs, print a summary."""

    check_args(args)
    rates = tuple(rates)
    kp = keypoints.read(args.keypoints)
    if args.fps is None:
        args.fps = kp.fps or DEFAULT_FPS
    elif kp.fps is not None and abs(args.fps - kp.fps) > 1e-6 * kp.fps:
        warn(args, f"--fps {args.fps:g}: the keypoint file says {kp.fps:g} fps; tracking at {args.fps:g}")
    print(
        f"track: keypoints {args.keypoints} at {args.fps:g} fps with model {args.model}, "
        f"{args.tracker.upper()}, N={args.particles}, camera {args.camera or 'default'}, seed {args.seed}"
        + (f", rates {','.join(f'{r:g}' for r in rates)}" if rates != (1.0,) else ""),
        file=sys.stderr,
        flush=True,
    )
    spec = camera_spec(args, kp)
    if args.camera and args.image_size is not None:
        warn(args, "--image-size is not used with --camera (the camera file gives the image)")
    check_inside_image(args, kp, spec)
    if not args.camera:
        tilt = args.tilt or 0.0
        pose = "level" if not tilt else f"{abs(tilt):g}° {'down' if tilt > 0 else 'up'}"
        warn(
            args,
            f"no --camera: assuming a camera {pose}, {_height(args):g} m above the floor, "
            f"f = {float(spec.camera.f):.0f} px; the root, depth and height are only as good as that guess",
        )
    model = model_file.load(args.model)
    if model.lengths is None or model.fps is None:
        raise ValueError(
            f"{args.model}: the model has no body proportions or frame rate (fields 'lengths', "
            "'fps'); retrain it with 'aspace-jax train'"
        )
    res = track_with_progress(args, model, kp, spec, rates)
    fit = world.keypoint_fit(res.log_lik, float(tracker_params(args).gamma), args.fps)
    write_outputs(args, res, kp, spec, rates, fit)
    summary = motion_summary(args, res, kp.points.shape[0], fit)
    if fit.flagged.any():
        runs = world.flagged_runs(fit.flagged)
        spans = ", ".join(f"{a}-{b}" if b > a else f"{a}" for a, b in runs[:5])
        warn(
            args,
            f"{100 * summary['flagged_share']:.0f} % of the tracked frames flagged (frames {spans}"
            f"{', …' if len(runs) > 5 else ''}): the skeleton fits the keypoints far "
            "worse there than elsewhere (a lost track, another person, or a motion the model does not know)",
        )
    g = gait_cmd.gait_of(args, res.joints, args.fps, "the motion found") if args.gait else None
    if args.gait:
        summary["gait"] = None if g is None else gait_report.as_dict(g)
    if args.json:
        print_json(summary)
        return 0
    print(summary_text(args, summary))
    if g is not None:
        print(f"gait ({len(g.left.strides)} left, {len(g.right.strides)} right strides)")
        print(gait_cmd.gait_table(g))
    return 0


def keypoint_person(args, model):
    """The `PersonConfig` of --person with --keypoints: only 'on' estimates the offset
    (ValueError when the model has no person prior); 'auto' and 'off' do not."""
    if args.person != "on":
        return None
    return person_choice(model, "all", "on", args.person_obs_std)


def tracker_params(args):
    """The command's TrackerParams: --params, else the defaults."""
    return TrackerParams.from_toml(args.params) if args.params else TrackerParams.defaults()


def track_with_progress(args, model, kp, spec, rates):
    """`world.track_keypoints` of the keypoints ``kp`` seen by camera ``spec`` with the
    command's tracker (the model resampled to --fps for the config's d), a bar over the
    frames.  -> `world.WorldResult`."""
    m = frame_rate.resample_rate(model, args.fps)
    config = TrackerConfig.defaults(
        args.tracker, n_particles=args.particles, d=int(m.d), reduction=world.REDUCTION, rates=rates
    )
    params = tracker_params(args)
    T = kp.points.shape[0]
    empty = int(np.sum(~np.any(kp.confidence >= max(args.min_confidence, 1e-12), axis=1)))
    if empty:
        warn(
            args, f"{empty} of {T} frames have no keypoint above --min-confidence: the motion prior alone carries them"
        )
    bar = progress(T, "track", eta=True)
    res = world.track_keypoints(
        jax.random.key(args.seed),
        model,
        kp,
        spec,
        args.fps,
        config,
        params,
        world.WorldParams(leg_swap=args.leg_swap),
        height=args.height,
        min_confidence=args.min_confidence,
        progress=lambda done, total: bar.set(done + (T - total)),
        person=keypoint_person(args, model),
        proportions=world.ProportionsConfig() if args.proportions else None,
        image_fit=world.ImageFitConfig(leg_swap=args.leg_swap > 0) if args.image_fit else None,
    )
    bar.close()
    return res


def write_outputs(args, res, kp, spec, rates, fit) -> None:
    """The motion as JSON (-o, with the command's settings and the per-frame fit,
    `world.keypoint_fit`), and with --csv, --bvh, --plot and --animate the joints as CSV, the
    skeleton as BVH, the figure of the 2D fit and the animation over the keypoints."""
    extra = {
        "fit_distance_m": world.json_floats(fit.distance),
        "flagged": [bool(v) for v in fit.flagged],
        "keypoints": str(args.keypoints),
        "model": str(args.model),
        "camera": args.camera,
        # the camera tracked with, the default one included: 'view' reprojects with it
        "camera_used": camera_mod.spec_table(spec),
        "leg_swap": args.leg_swap,
        "proportions": bool(args.proportions),
        "image_fit": bool(args.image_fit),
        "tracker": args.tracker,
        "particles": args.particles,
        "seed": args.seed,
        "rates": list(rates),
    }
    world.write_json(args.output, res, kp.frames, extra)
    if args.csv:
        world.write_csv(args.csv, res, kp.frames)
    if args.bvh:
        # with the model's proportions the tracked limbs keep one length each (forward
        # kinematics): rigid, so no joint but the root gets position channels for float32
        # rounding of its length; estimated proportions change the lengths as the belief
        # moves, which the stretching limbs' position channels carry
        write_bvh(args.bvh, res.joints, args.fps, rigid=res.proportions is None)
    if args.plot:
        plots_world.keypoint_figure(res, kp, spec, args.plot)
    if args.animate:
        animation.animate(
            args.animate,
            res.joints,
            args.fps,
            keypoints=kp.points,
            camera=spec.camera,
            fy_over_fx=float(spec.fy_over_fx),
            title=Path(args.keypoints).stem,
        )


def motion_summary(args, res, T: int, fit) -> dict:
    """The --json summary of the motion found over ``T`` frames: its body height, scale,
    ground path length (m), mean log-likelihood, ESS and playback rate (over the tracked
    frames with a keypoint: one with none is no evidence), the frames without keypoints,
    the share of tracked frames flagged and the median fit distance (`world.keypoint_fit`), the
    files."""
    path = np.linalg.norm(np.diff(res.root[:, [0, 2]], axis=0), axis=-1).sum()
    return {
        "frames": T,
        "frames_unobserved": int(np.sum(np.isnan(res.log_lik[res.d :]))),
        "flagged_share": float(np.mean(fit.flagged[res.d :])) if T > res.d else 0.0,
        "median_fit_distance_m": None if not np.isfinite(fit.median) else fit.median,
        "fps": args.fps,
        "height_m": float(world.body_height(res.lengths)),
        "scale": res.scale,
        "path_m": float(path),
        "mean_log_likelihood": float(np.nanmean(res.log_lik)),
        "mean_ess": float(np.nanmean(res.ess)),
        "mean_rate": float(np.nanmean(res.rate)),
        "output": str(args.output),
        "csv": args.csv,
        "bvh": args.bvh,
        "plot": args.plot,
    }


def summary_text(args, summary: dict) -> str:
    """The text form of `motion_summary` (without --json): a table and the files."""
    T = summary["frames"]
    row = [
        T,
        f"{T / args.fps:.1f}",
        summary["height_m"],
        summary["path_m"],
        summary["mean_log_likelihood"],
        summary["mean_ess"],
    ]
    lines = [table([row], ["frames", "seconds", "height m", "path m", "mean log-lik", "mean ESS"])]
    if summary["frames_unobserved"]:
        lines.append(
            f"{summary['frames_unobserved']} tracked frames had no keypoint: the prior alone carries them, "
            "and they are left out of the mean log-likelihood and ESS"
        )
    for what, value in (("motion", args.output), ("csv", args.csv), ("bvh", args.bvh), ("plot", args.plot)):
        if value:
            lines.append(f"{what}: {value}")
    return "\n".join(lines)
