"""``aspace-jax gait-id``: gait identification by probabilistic matching (§6.2,
Tables 6.1 and 6.2)."""

from __future__ import annotations

import re
import sys

from aspace_jax.cli._common import add_shared_args, emit, progress, table
from aspace_jax.evaluation.gait_id import identification_report


def register(sub) -> None:
    p = sub.add_parser(
        "gait-id", help="identify walkers from full cycles and from d-posture subsequences (Tables 6.1, 6.2)"
    )
    p.add_argument("--b", type=int, default=10, help="shared aSpace dimensions (default 10)")
    p.add_argument("--d", type=int, default=10, help="subsequence length (default 10)")
    p.add_argument("--repeats", type=int, default=10, help="random test cycles per subject (default 10)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--alpha", type=float, default=30.0, help="direction weight α of eq. 5.4 (default 30)")
    p.add_argument(
        "--all-walks", action="store_true", help="also use the catalogue's non-straight walks (veers, turns)"
    )
    p.add_argument("--synthetic", action="store_true", help="use synthetic walkers instead of CMU data")
    add_shared_args(p, plot="save both confusion matrices")
    p.set_defaults(func=run)


def report_text(out: dict, res) -> str:
    """The text form of what `gait_id.identification_report` returns (the dict and the
    GaitResult, whose unrounded confusions the tables show)."""
    labels = [f"S{s}" for s in out["subjects"]]
    d = out["d"]
    return "\n".join(
        [
            f"gait identification: {len(labels)} subjects, cycles {out['cycles_per_subject']}, F={out['F']}, "
            f"b={out['b']}, d={d}; data: {out['source']}",
            f"\nfull cycles (Table 6.1), {out['n_full_tests']} leave-one-cycle-out tests, percent:",
            table([[lab] + list(r) for lab, r in zip(labels, res.confusion_full)], ["true \\ pred"] + labels, ".1f"),
            f"accuracy {out['full_cycle_accuracy']:.1f} %, diagonal mean {out['full_cycle_diag_mean']:.1f} % "
            f"(thesis: 81 % over 11 subjects)",
            f"\nsubsequences of d={d} (Table 6.2), {out['n_subseq_tests']} tests over "
            f"{out['repeats']} repeats, percent:",
            table([[lab] + list(r) for lab, r in zip(labels, res.confusion_subseq)], ["true \\ pred"] + labels, ".1f"),
            f"accuracy {out['subsequence_accuracy']:.1f} %, diagonal mean {out['subsequence_diag_mean']:.1f} % "
            f"(thesis: 88 % over 11 subjects)",
        ]
    )


def run(args) -> int:

    print(
        f"gait-id: {'synthetic walkers' if args.synthetic else 'CMU walks'}"
        f"{' (all walks)' if args.all_walks else ''}, b={args.b}, d={args.d}, {args.repeats} repeats, "
        f"alpha {args.alpha:g}, seed {args.seed}",
        file=sys.stderr,
        flush=True,
    )
    bar = progress(None, "gait-id")

    def say(text):
        # the library reports its steps as "... k/N ...": the bar follows that count
        m = re.search(r"(\d+)/(\d+)", text)
        if m:
            bar.set(int(m.group(1)), int(m.group(2)), text)
        else:
            bar.note(text)

    bar.note("loading the walks and fitting the per-subject models")
    try:
        out, res = identification_report(
            args.data,
            args.b,
            args.d,
            args.repeats,
            args.seed,
            args.alpha,
            straight=not args.all_walks,
            synthetic=args.synthetic,
            plot=args.plot,
            progress=say,
        )
    finally:
        bar.close()
    emit(args, out, report_text(out, res))
    return 0
