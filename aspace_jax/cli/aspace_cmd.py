"""``aspace-jax aspace``: explained variance and reconstruction error vs b (§6.3.3)."""

from __future__ import annotations

from aspace_jax.cli._common import add_shared_args, emit, table
from aspace_jax.prior.training import aspace_report


def register(sub) -> None:
    p = sub.add_parser(
        "aspace", help="explained variance and reconstruction error (mm) of an action's aSpace for b = 1..12"
    )
    p.add_argument("--action", default="walk")
    p.add_argument("--max-b", type=int, default=12)
    add_shared_args(p, plot="save the reconstruction-error box plot (fig. 6.4a)")
    p.set_defaults(func=run)


def report_text(tab: dict) -> str:
    """The text form of a `training.aspace_report` table."""
    rows = [[b, 100 * e, r] for b, e, r in zip(tab["b"], tab["explained"], tab["error_mm"])]
    return (
        f"aSpace of '{tab['action']}' from {tab['cycles']} cycles ({tab['postures']} postures) of "
        f"{len(tab['trials'])} trials; data: {tab['source']}\n"
        + table(rows, ["b", "explained %", "reconstruction error mm"])
    )


def run(args) -> int:

    tab = aspace_report(args.action, args.data, args.max_b, plot=args.plot)
    emit(args, {k: v for k, v in tab.items() if k != "per_cycle_mm"}, report_text(tab))
    return 0
