"""``aspace-jax recognise``: which action a test sequence shows, frame by frame, from the
action posterior of a tracker with a model of several actions (`aspace_jax.evaluation.recognition`)."""

from __future__ import annotations

import json
import sys

import numpy as np

from aspace_jax.cli._common import (
    HEARTBEAT_S,
    add_shared_args,
    check_output,
    emit,
    particle_warning,
    progress,
    table,
    warn,
)
from aspace_jax.cli.track import add_tracking_args, load_params, parse_rates
from aspace_jax.core.files import atomic_write
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.evaluation import recognition
from aspace_jax.evaluation.protocol import unobserved_frames
from aspace_jax.evaluation.sequence_report import track_report
from aspace_jax.experiments.common import clean
from aspace_jax.plots import actions as plots_actions
from aspace_jax.prior import model_file

#: the refusal of a model of one action
ONE_ACTION = "recognise needs a model of several actions: train one with --actions walk,run"


def register(sub) -> None:
    p = sub.add_parser(
        "recognise",
        help="recognise the action of a test sequence frame by frame from the tracker's "
        "action posterior (a model of several actions)",
    )
    p.add_argument(
        "--model", required=True, help="model of several actions (.npz) from 'aspace-jax train --actions walk,run'"
    )
    p.add_argument(
        "--test",
        required=True,
        help="test sequence: catalogue name (S1, S2, R1, R2), trial id (16_16), file (.amc/.bvh) or "
        "'synthetic' (a walk)",
    )
    add_tracking_args(p, ("pft", "npft"))  # the generic PF keeps no window of the model, so no action
    p.add_argument(
        "--labels-json",
        metavar="FILE",
        default=None,
        help="write the per-frame labels (and the posterior) as JSON to FILE",
    )
    add_shared_args(p, plot="action posterior over time above the error per frame")
    p.set_defaults(func=run)


def write_labels(path, obj) -> None:
    """The per-frame labels JSON, written all at once (strict JSON: no NaN tokens)."""

    text = json.dumps(clean(obj), sort_keys=True, allow_nan=False, indent=1) + "\n"
    atomic_write(path, lambda fh: fh.write(text), binary=False)


def run(args) -> int:
    if args.particles < 1 or args.runs < 1:  # checked before the model and the data are read
        raise ValueError(f"--particles and --runs must be positive, got {args.particles} and {args.runs}")
    rates = parse_rates(args.rates)
    if args.labels_json:
        check_output(args.labels_json, option="--labels-json", force=args.force)
    if (msg := particle_warning(args.particles)) is not None:
        warn(args, msg)
    print(
        f"recognise: {args.test} with model {args.model}, {args.tracker.upper()}, N={args.particles}, "
        f"{args.view} view, joints={args.joints}, {args.runs} runs, seed {args.seed}, rates {rate_text(rates)}",
        file=sys.stderr,
        flush=True,
    )
    seq, names, out, res, rec, (action, known, truth) = recognise_with_progress(args, rates)
    frames = np.asarray(res.frames, int)
    why = recognition.truth_note(action, truth, known, names)
    if why is not None:
        warn(args, f"no accuracy: {why}")
    missing = unobserved_frames(res)
    if len(missing):
        shown = ", ".join(str(int(f)) for f in missing[:8]) + (", ..." if len(missing) > 8 else "")
        warn(
            args,
            f"{len(missing)} of {len(frames)} tracked frames had no valid observation (frames {shown}): "
            "their labels are the motion prior's alone",
        )
    record = labels_record(args, seq, names, frames, rec, truth)
    if args.labels_json:
        write_labels(args.labels_json, record)
    segs = recognition.segments(frames, rec.labels, rec.posterior, names)
    summary = dict(
        record,
        truth_source=known,
        truth_note=why,
        sequence_action=action,
        segments=segs,
        errors=np.asarray(res.errors, float).mean(axis=0).tolist(),
        mean_mm=out["mean_mm"],
        max_mm=out["max_mm"],
        min_mm=out["min_mm"],
        std_mm=out["std_mm"],
        view=args.view,
        joints=args.joints,
        tracker=args.tracker,
        particles=args.particles,
        runs=args.runs,
        seed=args.seed,
        rates=list(rates),
        mean_rate=float(np.mean(res.outputs.rate)),
        ms_per_frame=out["ms_per_frame"],
        compile_s=out["compile_s"],
        labels_json=args.labels_json,
    )
    emit(args, summary, report_text(args, seq, names, out, record, segs, known, why, rates))
    return 0


def rate_text(rates) -> str:
    """Playback rates as the command writes them, "0.8,1,1.25"."""
    return ",".join(f"{r:g}" for r in rates)


def recognise_with_progress(args, rates) -> tuple:
    """Read the model and the sequence, track, recognise and save the plot, each step a
    line of the progress display.  ValueError for a model of one action.  -> (the
    sequence, the model's action names, `track_report`'s dict, TrackResult,
    `recognition.Recognition`, (the sequence's action, where it is known from, the
    truth scored against or None))."""
    with progress(4 if args.plot else 3, "recognise", every=0.0, heartbeat=HEARTBEAT_S, eta=False) as bar:
        bar.note("reading the model")
        model = model_file.load(args.model)
        if model.n_actions < 2:
            raise ValueError(f"--model {args.model}: {ONE_ACTION}")
        names = tuple(model.action_names)
        bar.update(what=f"model read (actions {', '.join(names)}, b={int(model.b)}, d={int(model.d)})")
        seq = datasets.test_sequence(args.test, args.data, args.cycles)
        params = load_params(args.params) if args.params else None
        bar.update(what=f"sequence {seq.name} read ({len(seq.joints)} frames)")
        bar.note(f"compiling and tracking {args.runs} runs")
        out, res = track_report(
            model, seq, args.view, args.joints, args.tracker, args.particles, args.runs, args.seed, params, rates=rates
        )
        bar.update(what=f"tracked: {out['ms_per_frame']:.2f} ms/frame, compile {out['compile_s']:.1f} s")
        action, known = recognition.true_action(seq)
        truth = action if action in names else None
        rec = recognition.recognise(res.outputs.action_posterior, names, truth)
        if args.plot:
            plots_actions.action_posterior_figure(
                res.frames,
                rec.posterior,
                names,
                np.asarray(res.errors, float),  # (R,T) mm
                args.plot,
                truth=truth,
                labels=rec.labels,
                title=f"{seq.name}: action posterior, {args.tracker.upper()} {args.view} {args.joints}, "
                f"N={args.particles}, {args.runs} runs",
            )
            bar.update(what=f"plot saved ({args.plot})")
    return seq, names, out, res, rec, (action, known, truth)


def labels_record(args, seq, names, frames, rec, truth) -> dict:
    """The per-frame labels as --labels-json writes them (and the --json summary
    begins): sequence, trial, model, actions, frames, labels (names), posterior (T,A),
    truth, accuracy and switch (the frame from which the label stays the last one)."""
    return {
        "sequence": seq.name,
        "trial": seq.trial,
        "model": str(args.model),
        "actions": list(names),
        "frames": frames.tolist(),
        "labels": [names[int(k)] for k in rec.labels],
        "posterior": rec.posterior.tolist(),
        "truth": truth,
        "accuracy": rec.accuracy,
        "switch": int(frames[rec.switch]) if len(frames) else None,
    }


def report_text(args, seq, names, out, record, segs, known, why, rates) -> str:
    """The text form of a recognition (without --json): the segments, the accuracy (or
    why there is none), the mean error and timing."""
    labels, switch = record["labels"], record["switch"]
    rows = [[s["from"], s["to"], s["label"], s["mean_posterior"]] for s in segs]
    lines = [
        f"recognising {seq.name} ({seq.trial}, frames {seq.frames[0]}-{seq.frames[1]}, {seq.cycles} cycles) "
        f"with a model of {', '.join(names)}, {args.tracker.upper()}, N={args.particles}, {args.view} view, "
        f"joints={args.joints}, {args.runs} runs, rates {rate_text(rates)}",
        table(rows, ["from frame", "to frame", "label", "mean posterior"]),
    ]
    if record["truth"] is not None:
        lines.append(
            f"accuracy against {known} ({record['truth']}): {100 * record['accuracy']:.1f} % of "
            f"{len(record['frames'])} tracked frames; the label stays {labels[-1]} from frame {switch}"
        )
    else:
        lines.append(f"accuracy: none ({why}); the label stays {labels[-1]} from frame {switch}")
    lines.append(
        f"mean error {out['mean_mm']:.2f} mm (runs {out['min_mm']:.2f}-{out['max_mm']:.2f} mm), "
        f"{out['ms_per_frame']:.2f} ms/frame for {args.runs} runs (compile {out['compile_s']:.1f} s)"
    )
    if args.labels_json:
        lines.append(f"labels: {args.labels_json}")
    return "\n".join(lines)
