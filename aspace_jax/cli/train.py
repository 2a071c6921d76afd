"""``aspace-jax train``: learn an action model Γ (§4.4) from the catalogue's training
trials, or from given motion files, and save it as .npz."""

from __future__ import annotations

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
from aspace_jax.prior.training import CYCLIC_ACTIONS, parse_actions, train_actions_report, train_report


def register(sub) -> None:

    p = sub.add_parser("train", help="learn an action model (mean performance, σ_t, v_t, Σ_t) and save it")
    p.add_argument(
        "files",
        nargs="*",
        metavar="FILE",
        help="train on these motion files (.amc, .bvh, .trc, .c3d) or CMU trial ids instead of the "
        "catalogue's training split; a cycle in which a joint is missing is left out (a warning "
        "names the file and the joint)",
    )
    p.add_argument("--action", default="walk", choices=CYCLIC_ACTIONS)
    p.add_argument(
        "--actions",
        default=None,
        metavar="A,B",
        help="train one model of several actions (e.g. walk,run): one aSpace over all their "
        "postures (the first action's --b directions, then --b-other for each later one), "
        "one action model each",
    )
    p.add_argument("--b", type=int, default=5, help="aSpace dimensions (default 5; with --actions: the first action's)")
    p.add_argument(
        "--b-other",
        type=int,
        default=5,
        help="with --actions: aSpace directions added for each later action (default 5)",
    )
    p.add_argument("--d", type=int, default=10, help="history length for v_t (default 10)")
    p.add_argument("--max-disparity", type=int, default=None, help="DSI disparity range D (default: sync's)")
    p.add_argument("--mu", type=float, default=None, help="DSI smoothness weight µ (default: sync's)")
    p.add_argument("--synthetic", action="store_true", help="train on the synthetic walker instead of CMU data")
    p.add_argument(
        "--mirror", action="store_true", help="also train on the cycles' left-right mirror images (mirror-image bodies)"
    )
    p.add_argument(
        "--person",
        action="store_true",
        help="learn how people differ: the aSpace is fitted on postures freed of each training "
        "subject's static offset, and the model carries the prior that 'track' uses to estimate "
        "a new person's offset (aspace_jax.tracker.person)",
    )
    add_motion_args(p.add_argument_group("motion files (as for 'aspace-jax info')"))
    add_shared_args(
        p,
        plot="save mean performance ±3σ (fig. 4.12) and direction vectors (fig. 4.13)",
        output=("NPZ", "where to save the model (.npz)"),
    )
    p.set_defaults(func=run)


def report_text(summary: dict) -> str:
    """The text form of a `training.train_report` summary (with where it was saved)."""
    rows = [
        ["trials", f"{len(summary['trials'])} ({', '.join(summary['trials'])})"],
        ["cycles", summary["cycles"] if not summary.get("mirror") else f"{summary['cycles']} (half mirror images)"],
        ["F (frames per cycle)", summary["F"]],
        ["b (aSpace dims)", summary["b"]],
        ["explained variance %", f"{100 * summary['explained']:.2f}"],
        ["pattern (cycle index)", f"{summary['pattern']} ({summary['pattern_trial']})"],
        ["mean σ", f"{summary['mean_sigma']:.4g}"],
        ["time s", f"{summary['seconds']:.2f}"],
    ]
    if "fps" in summary:
        rows.insert(3, ["frame rate (fps)", f"{summary['fps']:g}"])
    if summary.get("person"):
        rows.append(["person prior", "yes: offset-free aSpace, 'track' estimates a new person's offset"])
    if summary.get("skipped"):
        rows.insert(2, ["cycles left out", "; ".join(summary["skipped"])])
    lines = [f"action model '{summary['action']}' from {summary['source']}", table(rows, ["", "value"])]
    if summary["output"]:
        lines.append(f"saved: {summary['output']}")
    return "\n".join(lines)


def actions_text(summary: dict) -> str:
    """The text form of a `training.train_actions_report` summary."""
    rows = [
        [a, f"{len(p['trials'])}", p["cycles"], p["F"], p["dims"], p["pattern_trial"], f"{p['mean_sigma']:.4g}"]
        for a, p in summary["per_action"].items()
    ]
    lines = [
        f"model of actions {', '.join(summary['actions'])} from {summary['source']}: one aSpace, "
        f"b={summary['b']} ({100 * summary['explained']:.2f}% of the variance), F={summary['F']} frames in all, "
        f"{summary['seconds']:.2f} s",
        table(rows, ["action", "trials", "cycles", "F", "moves in", "pattern", "mean σ"]),
    ]
    if summary["output"]:
        lines.append(f"saved: {summary['output']}")
    return "\n".join(lines)


def run(args) -> int:

    files = list(args.files) or None
    if files is None and (given := motion_options(args)):
        flags = [o for _, o, kw in MOTION_OPTIONS if kw in given]
        raise ValueError(f"{', '.join(flags)}: read motion files; give the files to train on")
    if args.actions is not None:
        if args.synthetic or args.mirror or args.person:
            raise ValueError("--actions: --synthetic, --mirror and --person train one action; leave them out")
        if files is not None:
            raise ValueError("--actions: trains on the catalogue's split of each action; leave out the files")
        actions = parse_actions(args.actions)
        _, summary = train_actions_report(
            actions,
            args.data,
            args.b,
            args.d,
            args.output,
            args.plot,
            args.max_disparity,
            args.mu,
            b_other=args.b_other,
        )
        emit(args, summary, actions_text(summary))
        return 0
    options = None
    if files is not None:
        if args.synthetic:
            raise ValueError("--synthetic: trains on the synthetic walker; leave out the files")
        paths = [datasets.motion_path(f, args.data) for f in files]
        check_skeleton(args, paths)
        options = motion_options(args, paths)
    _, summary = train_report(
        args.action,
        args.data,
        args.b,
        args.d,
        args.output,
        args.plot,
        args.max_disparity,
        args.mu,
        synthetic=args.synthetic,
        mirror=args.mirror,
        files=files,
        options=options,
        person=args.person,
    )
    for line in summary.get("skipped", []):
        warn(args, f"cycle(s) left out of training: {line}")
    emit(args, summary, report_text(summary))
    return 0
