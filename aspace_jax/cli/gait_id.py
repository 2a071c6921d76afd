"""``aspace-jax gait-id``: gait identification by probabilistic matching (§6.2,
Tables 6.1 and 6.2)."""

from __future__ import annotations

import sys

from aspace_jax.cli._common import add_data_arg, print_json, table


def register(sub) -> None:
    p = sub.add_parser("gait-id", help="identify walkers from full cycles and from d-posture subsequences (Tables 6.1, 6.2)")
    add_data_arg(p)
    p.add_argument("--b", type=int, default=10, help="shared aSpace dimensions (default 10)")
    p.add_argument("--d", type=int, default=10, help="subsequence length (default 10)")
    p.add_argument("--repeats", type=int, default=10, help="random test cycles per subject (default 10)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--alpha", type=float, default=30.0, help="direction weight α of eq. 5.4 (default 30)")
    p.add_argument("--all-walks", action="store_true", help="also use the catalogue's non-straight walks (veers, turns)")
    p.add_argument("--synthetic", action="store_true", help="use synthetic walkers instead of CMU data")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.add_argument("--plot", metavar="PNG", default=None, help="save both confusion matrices")
    p.set_defaults(func=run)


def gait_id_report(data=None, b: int = 10, d: int = 10, repeats: int = 10, seed: int = 0, alpha: float = 30.0,
                   straight: bool = True, synthetic: bool = False, synthetic_fallback: bool = False,
                   plot: str | None = None, as_json: bool = False) -> dict:
    """Run both experiments and print / return the results."""
    import jax

    from aspace_jax import gait_id
    from aspace_jax.data import data_dir

    if b < 1 or d < 2 or repeats < 0:
        raise ValueError(f"need b >= 1, d >= 2, repeats >= 0; got b={b}, d={d}, repeats={repeats}")
    if not synthetic and data_dir(data, required=not synthetic_fallback) is None:
        synthetic = True
    if synthetic:
        cyc, subj, names, trials = gait_id.synthetic_walking(seed=0, n_subjects=4, n_cycles=4, trials_per_subject=2)
        source = "synthetic"
    else:
        cyc, subj, names, trials = gait_id.load_walking(data, straight=straight)
        source = f"cmu:{data_dir(data)}"
    gs = gait_id.prepare(cyc, subj, b=b, names=names)
    if d > gs.X.shape[1]:
        raise ValueError(f"--d {d} is longer than a cycle (F={gs.X.shape[1]})")
    say = None if as_json else (lambda s: print(s, file=sys.stderr, flush=True))
    res = gait_id.identify(gs, d=d, repeats=repeats, key=jax.random.PRNGKey(seed), alpha=alpha, progress=say)
    counts = {s: int((gs.subject == k).sum()) for k, s in enumerate(gs.subjects)}
    out = dict(
        source=source, trials=trials, subjects=list(gs.subjects), cycles_per_subject=counts,
        F=int(gs.X.shape[1]), b=gs.space.b, d=d, repeats=repeats, alpha=alpha,
        full_cycle_accuracy=res.full_cycle_accuracy, subsequence_accuracy=res.subsequence_accuracy,
        full_cycle_diag_mean=res.full_cycle_diag_mean, subsequence_diag_mean=res.subsequence_diag_mean,
        n_full_tests=res.n_full_tests, n_subseq_tests=res.n_subseq_tests,
        confusion_full=res.confusion_full.round(2).tolist(), confusion_subseq=res.confusion_subseq.round(2).tolist(),
    )
    if plot:
        from aspace_jax import plots_model

        plots_model.gait_confusions(res, plot)
        out["plot"] = plot
    if not as_json:
        labels = [f"S{s}" for s in gs.subjects]
        print(f"gait identification: {len(labels)} subjects, cycles {counts}, F={out['F']}, b={out['b']}, "
              f"d={d}; data: {source}")
        print(f"\nfull cycles (Table 6.1), {res.n_full_tests} leave-one-cycle-out tests, percent:")
        print(table([[lab] + list(r) for lab, r in zip(labels, res.confusion_full)], ["true \\ pred"] + labels, ".1f"))
        print(f"accuracy {res.full_cycle_accuracy:.1f} %, diagonal mean {res.full_cycle_diag_mean:.1f} % "
              f"(thesis: 81 % over 11 subjects)")
        print(f"\nsubsequences of d={d} (Table 6.2), {res.n_subseq_tests} tests over {repeats} repeats, percent:")
        print(table([[lab] + list(r) for lab, r in zip(labels, res.confusion_subseq)], ["true \\ pred"] + labels, ".1f"))
        print(f"accuracy {res.subsequence_accuracy:.1f} %, diagonal mean {res.subsequence_diag_mean:.1f} % "
              f"(thesis: 88 % over 11 subjects)")
        if plot:
            print(f"plot: {plot}")
    return out


def run(args) -> int:
    out = gait_id_report(args.data, args.b, args.d, args.repeats, args.seed, args.alpha,
                         straight=not args.all_walks, synthetic=args.synthetic, plot=args.plot,
                         as_json=args.json)
    if args.json:
        print_json(out)
    return 0
