"""``aspace-jax gait MOTION``: the gait parameters of a walk (speed, cadence, stride and
step length, step width, stance, swing and double support, the hip and knee angles over
the gait cycle, left/right symmetry; `evaluation.gait_parameters`) from a tracked
motion (the JSON of ``track --keypoints -o``) or a motion-capture file."""

from __future__ import annotations

from pathlib import Path

from aspace_jax.cli._common import (
    MOTION_OPTIONS,
    add_motion_args,
    add_shared_args,
    check_skeleton,
    emit,
    motion_options,
    table,
    warn,
)
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.evaluation import gait_report
from aspace_jax.evaluation.gait_parameters import gait_parameters
from aspace_jax.io import mocap
from aspace_jax.world import read_json


def register(sub) -> None:
    p = sub.add_parser(
        "gait",
        help="gait parameters of a walk: speed, cadence, stride and step length, step width, stance and swing, "
        "hip and knee angles over the gait cycle, left/right symmetry",
    )
    add_motion_input(p)
    add_shared_args(p, plot="hip and knee flexion over the gait cycle, mean ± sd per side, with the events")
    p.set_defaults(func=run)


def add_motion_input(p) -> None:
    """Declare on parser ``p`` the MOTION argument and the motion-file options that
    `read_motion` reads (gait, view)."""
    p.add_argument(
        "motion",
        metavar="MOTION",
        help="a tracked motion (.json of 'track --keypoints -o'), a motion file (.amc, .bvh, .trc, .c3d), "
        "a CMU trial id (16_16) or a test sequence (S1: its trial)",
    )
    add_motion_args(p.add_argument_group("motion file (as for 'aspace-jax info')"))


def read_motion(args) -> mocap.Motion:
    """The world-frame motion (Y up) MOTION names: a tracked motion's JSON, else a motion
    file, trial id or test sequence read by `mocap.load_world` with the motion options."""
    if Path(args.motion).suffix.lower() == ".json":
        given = [opt for attr, opt, _kw in MOTION_OPTIONS if getattr(args, attr, None) is not None]
        if given:
            raise ValueError(f"{', '.join(given)}: apply to motion files, not to the tracked motion {args.motion}")
        return read_json(args.motion)
    path = datasets.motion_path(args.motion, args.data)
    check_skeleton(args, [path])
    return mocap.load_world(path, **datasets.load_options(path, motion_options(args, [path])))


def report_text(m: mocap.Motion, g) -> str:
    """The text form: what was analysed, then the table of `gait_report.rows`."""
    head = (
        f"gait of {m.name} ({m.joints.shape[0]} frames at {m.fps:g} fps; strides from frame {int(g.span[0])} "
        f"to {int(g.span[1])}: {len(g.left.strides)} left, {len(g.right.strides)} right)"
    )
    return "\n".join([head, gait_table(g)])


def gait_table(g) -> str:
    """The table of `gait_report.rows`: a row per quantity, columns left, right, walk, SI."""
    return table(gait_report.rows(g), ["", "left", "right", "walk", "SI %"])


def gait_of(args, joints, fps: float, what: str):
    """`gait_parameters` of a tracked motion for ``track --gait``, or None with a warning
    naming ``what``: a track too short for two strides of each foot is no error, the
    track itself stands."""
    try:
        return gait_parameters(joints, fps)
    except ValueError as exc:
        warn(args, f"--gait: no gait parameters of {what}: {exc}")
        return None


def run(args) -> int:
    m = read_motion(args)
    try:
        g = gait_parameters(m.joints, m.fps)
    except ValueError as exc:  # the library speaks of its argument; the user gave a file
        raise ValueError(f"{m.source}: {exc}") from None
    if args.plot:
        gait_report.gait_figure(g, args.plot, title=f"{m.name}: hip and knee flexion over the gait cycle")
    emit(args, {"motion": m.source, "name": m.name, **gait_report.as_dict(g)}, report_text(m, g))
    return 0
