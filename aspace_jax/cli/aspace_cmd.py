"""``aspace-jax aspace``: explained variance and reconstruction error vs b (§6.3.3)."""

from __future__ import annotations

from aspace_jax.cli._common import add_data_arg, print_json, table


def register(sub) -> None:
    p = sub.add_parser("aspace", help="explained variance and reconstruction error (mm) of an action's aSpace for b = 1..12")
    p.add_argument("--action", default="walk")
    add_data_arg(p)
    p.add_argument("--max-b", type=int, default=12)
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.add_argument("--plot", metavar="PNG", default=None, help="save the reconstruction-error box plot (fig. 6.4a)")
    p.set_defaults(func=run)


def aspace_report(action: str, data, max_b: int = 12, synthetic_fallback: bool = False, plot: str | None = None,
                  as_json: bool = False) -> dict:
    from aspace_jax import datasets
    from aspace_jax.experiments.aspace_table import reconstruction_table

    if max_b < 1:
        raise ValueError(f"--max-b: expected a positive number, got {max_b}")
    cyc = datasets.action_cycles(action, data, split="train", synthetic_fallback=synthetic_fallback, min_cycles=2)
    tab = reconstruction_table(cyc.joints, bs=range(1, max_b + 1))
    tab.update(action=action, source=cyc.source, trials=sorted(set(cyc.trial)))
    if not as_json:
        print(f"aSpace of '{action}' from {tab['cycles']} cycles ({tab['postures']} postures) of "
              f"{len(tab['trials'])} trials; data: {cyc.source}")
        rows = [[b, 100 * e, r] for b, e, r in zip(tab["b"], tab["explained"], tab["error_mm"])]
        print(table(rows, ["b", "explained %", "reconstruction error mm"]))
    if plot:
        from aspace_jax import plots

        plots.reconstruction_boxplot(tab, plot)
        if not as_json:
            print(f"plot: {plot}")
    return tab


def run(args) -> int:
    tab = aspace_report(args.action, args.data, args.max_b, plot=args.plot, as_json=args.json)
    if args.json:
        tab.pop("per_cycle_mm")
        print_json(tab)
    return 0
