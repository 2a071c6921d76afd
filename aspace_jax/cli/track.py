"""``aspace-jax track``: track a ground-truth sequence from projected 2D joints (§6.3.4)."""

from __future__ import annotations

import sys

import numpy as np

from aspace_jax.cli import track_keypoints
from aspace_jax.cli._common import (
    HEARTBEAT_S,
    add_motion_args,
    add_shared_args,
    check_skeleton,
    motion_options,
    particle_warning,
    person_choice,
    print_json,
    progress,
    table,
    warn,
)
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.evaluation.protocol import at_model_rate, unobserved_frames
from aspace_jax.evaluation.sequence_report import prior_fit, track_report, tracked_outputs
from aspace_jax.plots import figures as plots
from aspace_jax.prior import model_file
from aspace_jax.tracker import TrackerConfig, TrackerParams
from aspace_jax.tuning.calibration import AdaptConfig


def register(sub) -> None:
    p = sub.add_parser(
        "track",
        help="track a test sequence from 2D joints (error table over runs, Table 6.3), "
        "or a 2D keypoint file with no ground truth (--keypoints)",
    )
    p.add_argument("--model", required=True, help="action model (.npz) from 'aspace-jax train'")
    p.add_argument(
        "--test",
        default=None,
        help="test sequence: catalogue name (S1, S2), trial id (16_16), file (.amc/.bvh/.trc/.c3d) or "
        "'synthetic' (or --keypoints); a file's joints no marker gives are not observed nor scored, "
        "and a file at another frame rate than the model's is resampled to it",
    )
    add_tracking_args(p, ("pft", "npft", "generic"))
    p.add_argument(
        "--refine",
        type=int,
        default=0,
        metavar="STEPS",
        help="gradient steps refining each frame's estimate on its log-posterior (default 0: off)",
    )
    p.add_argument("--refine-lr", type=float, default=0.02, help="Adam step size of the refinement")
    p.add_argument(
        "--adapt",
        type=int,
        default=0,
        metavar="STEPS",
        help="learn the subject's posture offset online: Adam steps after every --adapt-chunk "
        "frames (default 0: off; see aspace_jax.tuning.calibration)",
    )
    p.add_argument("--adapt-chunk", type=int, default=20, help="frames between two calibration updates")
    p.add_argument(
        "--adapt-prior",
        type=float,
        default=0.1,
        help="prior std of each offset coordinate (direction cosines; default 0.1)",
    )
    p.add_argument("--adapt-symmetric", action="store_true", help="keep the learnt offset left-right symmetric")
    p.add_argument(
        "--person",
        choices=("auto", "on", "off"),
        default="auto",
        help="estimate the person's static posture offset online (aspace_jax.tracker.person; the model needs "
        "a person prior, 'train --person'): auto (default) does so when the model has one and "
        "--joints observes at least 3 joints; with --keypoints only 'on' "
        "does (from keypoints it did not help people left out of training, README)",
    )
    p.add_argument(
        "--person-obs-std",
        type=float,
        default=None,
        metavar="M",
        help="misfit (m at the subject's depth) of one point that is not the offset (default 0.05)",
    )
    add_motion_args(p.add_argument_group("motion file of --test (as for 'aspace-jax info')"))
    add_shared_args(p, plot="error per frame and stick figures (--keypoints: the 2D fit and the path)")
    track_keypoints.add_args(p)
    p.set_defaults(func=run)


def add_tracking_args(p, trackers) -> None:
    """The tracking options `track` and `recognise` share: --cycles, --view, --joints,
    --tracker (one of ``trackers``), --particles, --runs, --seed, --params, --rates."""
    p.add_argument(
        "--cycles", type=int, default=None, help="complete cycles to track (default: 4 or the sequence's own)"
    )
    p.add_argument("--view", choices=("lateral", "frontal"), default="lateral")
    p.add_argument("--joints", default="all", help="observed joints: all, 3 (head,l_wrist,l_heel) or a comma list")
    p.add_argument("--tracker", choices=tuple(trackers), default="pft")
    p.add_argument("--particles", type=int, default=500)
    p.add_argument("--runs", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--params", default=None, help="tracker parameters (TOML from 'aspace-jax fit-params')")
    p.add_argument(
        "--rates",
        default="1",
        metavar="LIST",
        help="playback rates the match compares the history at, a comma list such as 0.8,1,1.25 "
        "(default 1, the thesis's: the person moves at the model's pace; several follow a "
        "faster or slower person; with --keypoints the JSON holds the mean rate per frame)",
    )


def load_params(path):
    """TrackerParams from a TOML file with a [tracker] table (`TrackerParams.from_toml`)."""

    return TrackerParams.from_toml(path)


def parse_rates(text, option: str = "--rates") -> tuple:
    """A comma list of playback rates ("0.8,1,1.25") -> a tuple of floats, checked as
    `TrackerConfig` checks them (distinct, in [0.1, 4]); ValueError naming ``option``."""

    parts = [r.strip() for r in str(text).split(",")]
    try:
        rates = tuple(float(r) for r in parts)
    except ValueError:
        raise ValueError(f"{option} {text!r}: expected a comma list of playback rates such as 0.8,1,1.25") from None
    try:
        return TrackerConfig(rates=rates).rates
    except ValueError as exc:
        raise ValueError(f"{option} {text!r}: {exc}") from None


#: share of tracked frames flagged by `misfit.flags` above which track warns
MISFIT_WARN = 0.1


def frame_ranges(frames, limit: int = 6) -> str:
    """Sorted frame indices as ranges, "3-9, 14, 20-31" (at most ``limit``, then "...")."""

    frames = np.asarray(frames, int)
    if not len(frames):
        return ""
    cuts = np.flatnonzero(np.diff(frames) != 1) + 1
    runs_ = [(int(r[0]), int(r[-1])) for r in np.split(frames, cuts)]
    shown = [f"{a}-{b}" if b > a else f"{a}" for a, b in runs_[:limit]]
    return ", ".join(shown) + (", ..." if len(runs_) > limit else "")


def check_args(args) -> None:
    """Refuse bad tracking options of ``--test`` before the model and the data are read
    (ValueError naming the option)."""
    if not args.test:
        raise ValueError("--test: give the test sequence to track (or --keypoints FILE)")
    given = (
        (args.output, "-o"),
        (args.csv, "--csv"),
        (args.bvh, "--bvh"),
        (args.camera, "--camera"),
        (args.gait, "--gait"),
        (args.animate, "--animate"),
    )
    for value, option in given:
        if value:
            raise ValueError(f"{option}: goes with --keypoints, not with --test")
    if args.refine < 0 or not args.refine_lr > 0:
        raise ValueError(f"--refine must be >= 0 and --refine-lr positive, got {args.refine} and {args.refine_lr}")
    if args.adapt and (args.adapt < 0 or args.adapt_chunk < 1 or not args.adapt_prior > 0):
        raise ValueError(
            f"--adapt must be >= 0, --adapt-chunk >= 1 and --adapt-prior positive, got "
            f"{args.adapt}, {args.adapt_chunk}, {args.adapt_prior}"
        )


def adapt_config(args):
    """The `calibration.AdaptConfig` of --adapt, --adapt-chunk, --adapt-prior and
    --adapt-symmetric, or None (--adapt 0: no online subject calibration)."""
    if not args.adapt:
        return None
    return AdaptConfig(
        chunk=args.adapt_chunk, steps=args.adapt, prior_std=args.adapt_prior, symmetric=args.adapt_symmetric
    )


def run(args) -> int:
    if args.particles < 1 or args.runs < 1:  # checked before the model and the data are read
        raise ValueError(f"--particles and --runs must be positive, got {args.particles} and {args.runs}")
    rates = parse_rates(args.rates)
    if args.keypoints:
        if (msg := particle_warning(args.particles)) is not None:
            warn(args, msg)
        return track_keypoints.run(args, rates)
    check_args(args)
    check_skeleton(args, [args.test])
    options = motion_options(args)
    if (msg := particle_warning(args.particles)) is not None:
        warn(args, msg)
    print(
        f"track: {args.test} with model {args.model}, {args.tracker.upper()}, N={args.particles}, "
        f"{args.view} view, joints={args.joints}, {args.runs} runs, seed {args.seed}"
        + (f", refine {args.refine} steps" if args.refine else "")
        + (f", adapt {args.adapt} steps" if args.adapt else "")
        + (f", rates {','.join(f'{r:g}' for r in rates)}" if rates != (1.0,) else ""),
        file=sys.stderr,
        flush=True,
    )
    seq, out, res, fit = track_with_progress(args, rates, options)
    warn_about(args, res, fit)
    if args.json:
        print_json(out)
    else:
        print(report_text(args, seq, out, fit, rates))
    return 0


def track_with_progress(args, rates, options) -> tuple:
    """Read the model and the sequence, track, check the prior's fit and save the plot,
    each step a line of the progress display (the tracking is one compiled call: a
    heartbeat keeps the display alive while it runs).  -> (the sequence tracked, the
    --json dict, TrackResult, the fit check or None)."""
    adapt = adapt_config(args)
    with progress(4 if args.plot else 3, "track", every=0.0, heartbeat=HEARTBEAT_S, eta=False) as bar:
        bar.note("reading the model")
        model = model_file.load(args.model)
        bar.update(what=f"model read (b={int(model.b)}, d={int(model.d)})")
        seq = datasets.test_sequence(args.test, args.data, args.cycles, options=options)
        # resampled here, not only inside the tracking, so the fit check and the plot
        # see the frames that were tracked
        seq = at_model_rate(model, seq)
        params = load_params(args.params) if args.params else None
        # auto steps aside for --adapt (another estimate of the same offset) and --refine
        # (which refines the plain model's estimates); asked for explicitly, it is refused
        auto_off = args.person == "auto" and (args.adapt or args.refine)
        person = None if auto_off else person_choice(model, args.joints, args.person, args.person_obs_std)
        if person is not None and (adapt is not None or args.refine):
            raise ValueError("--person on: does not combine with --adapt or --refine; use one of them")
        bar.update(
            what=f"sequence {seq.name} read ({len(seq.joints)} frames"
            + (f", resampled from {seq.resampled_from_fps:g} to {seq.fps:g} fps" if seq.resampled_from_fps else "")
            + ")"
        )
        bar.note(f"compiling and tracking {args.runs} runs")
        out, res = track_report(
            model,
            seq,
            args.view,
            args.joints,
            args.tracker,
            args.particles,
            args.runs,
            args.seed,
            params,
            refine_steps=args.refine,
            refine_lr=args.refine_lr,
            adapt=adapt,
            rates=rates,
            person=person,
        )
        out.update(tracked_outputs(model, res, rates, person))
        if model.lengths is not None:
            bar.note("checking the motion prior's fit (reference runs on the model's mean performance)")
        fit = prior_fit(
            model, res, seq.fps, args.view, args.joints, args.seed, args.tracker, args.particles, rates, params
        )
        out.update(
            misfit_frames=None if fit is None else fit["misfit_frames"],
            misfit_reference_mm=None if fit is None else fit["misfit_reference_mm"],
        )
        bar.update(what=f"tracked: {out['ms_per_frame']:.2f} ms/frame, compile {out['compile_s']:.1f} s")
        if args.plot:
            plots.tracking_figure(
                res, seq.joints, args.plot, title=f"{seq.name} {args.tracker.upper()} {args.view} {args.joints}"
            )
            bar.update(what=f"plot saved ({args.plot})")
    return seq, out, res, fit


def warn_about(args, res, fit) -> None:
    """The warnings of a tracked sequence, after the progress display: frames without a
    valid observation, a model whose fit cannot be checked, a prior that does not fit."""
    missing = unobserved_frames(res)
    if len(missing):
        shown = ", ".join(str(int(f)) for f in missing[:8]) + (", ..." if len(missing) > 8 else "")
        warn(
            args,
            f"{len(missing)} of {len(res.frames)} tracked frames had no valid observation (frames {shown}): "
            "their estimates are the motion prior's prediction alone",
        )
    if fit is None:
        warn(
            args,
            f"--model {args.model}: has no limb lengths (trained before they were stored), so the motion "
            "prior's fit is not checked; retrain it to check it",
        )
    elif fit["misfit_frames"] > MISFIT_WARN:
        warn(
            args,
            f"the motion prior does not fit {len(fit['flagged'])} of {len(res.frames)} tracked frames "
            f"(frames {frame_ranges(fit['flagged'])}): the person may not be doing the model's action; "
            "estimates there are unreliable",
        )


def error_table(args, out) -> str:
    """The table of the errors over runs (mm), with a row of the refined estimates when
    --refine refined them."""
    head = ["mean mm", "max mm", "min mm", "std mm", "std estimate mm"]
    rows = [[out["mean_mm"], out["max_mm"], out["min_mm"], out["std_mm"], out["estimate_std_mm"]]]
    if "refined_mean_mm" in out:
        refined = [out[f"refined_{k}"] for k in ("mean_mm", "max_mm", "min_mm", "std_mm", "estimate_std_mm")]
        rows = [["filter"] + rows[0], [f"refined ({args.refine} steps)"] + refined]
        head = ["estimate"] + head
    return table(rows, head)


def report_text(args, seq, out, fit, rates) -> str:
    """The text form of a tracked sequence's report (without --json)."""
    lines = [
        f"tracking {seq.name} ({seq.trial}, frames {seq.frames[0]}-{seq.frames[1]}, {seq.cycles} cycles) "
        f"with {args.tracker.upper()}, N={args.particles}, {args.view} view, joints={args.joints}, {args.runs} runs"
    ]
    if out["resampled_from_fps"] is not None:
        lines.append(f"ground truth resampled from {out['resampled_from_fps']:g} to the model's {seq.fps:g} fps")
    if out["joints_missing"]:
        lines.append(
            f"errors over the {len(out['joints_scored'])} joints the ground truth gives "
            f"({', '.join(out['joints_missing'])} missing: never observed, not scored)"
        )
    lines.append(error_table(args, out))
    if "offset_norm" in out:
        lines.append(
            f"subject calibration: {out['adapt_steps']} steps every {args.adapt_chunk} frames, "
            f"final offset norm {out['offset_norm']:.3f}"
        )
    lines.append(
        f"predictions per accepted particle {out['draws_per_accept']:.2f}, slots at the rejection bound "
        f"{100 * out['bound_hits']:.2f} % (in {100 * out['bound_frames']:.1f} % of frames; each took the "
        f"nearest admissible posture), "
        f"{out['frames']} frames, {out['ms_per_frame']:.2f} ms/frame "
        f"for {args.runs} runs (compile {out['compile_s']:.1f} s)"
    )
    if len(rates) > 1:
        lines.append(f"playback rates {', '.join(f'{r:g}' for r in rates)}: mean rate followed {out['mean_rate']:.2f}")
    if "action_posterior" in out:
        lines.append(
            "mean action posterior: " + ", ".join(f"{n} {100 * v:.1f} %" for n, v in out["action_posterior"].items())
        )
    if fit is not None:
        lines.append(
            f"motion prior's fit: {100 * fit['misfit_frames']:.1f} % of the frames flagged as not fitting "
            f"(reference fit distance {fit['misfit_reference_mm']:.1f} mm)"
        )
    if args.plot:
        lines.append(f"plot: {args.plot}")
    return "\n".join(lines)
