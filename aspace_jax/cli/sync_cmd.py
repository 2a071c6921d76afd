"""``aspace-jax sync``: synchronise an action's training cycles by dense matching (§4.3)."""

from __future__ import annotations

from aspace_jax.cli._common import add_shared_args, emit, table
from aspace_jax.prior import sync
from aspace_jax.prior.training import sync_report


def register(sub) -> None:

    p = sub.add_parser("sync", help="synchronise an action's training cycles in its aSpace (DSI trellis, §4.3)")
    p.add_argument("--action", default="walk")
    p.add_argument("--b", type=int, default=16, help="aSpace dimensions (default 16)")
    p.add_argument(
        "--max-disparity",
        type=int,
        default=sync.DEFAULT_MAX_DISPARITY,
        help="disparity range D in frames (default: bounded only by the slope constraint)",
    )
    p.add_argument(
        "--mu", type=float, default=sync.DEFAULT_MU, help=f"smoothness weight µ of eq. 4.16 (default {sync.DEFAULT_MU})"
    )
    add_shared_args(p, plot="save the first 4 aSpace dimensions before and after synchronisation (fig. 4.11)")
    p.set_defaults(func=run)


def report_text(rep: dict) -> str:
    """The text form of a `training.sync_report` summary."""
    rows = [
        ["mean squared distance per frame to the pattern", rep["mean_sq_dist_before"], rep["mean_sq_dist_after"]],
        ["mean path cost D_n*,m (eq. 4.16)", rep["mean_cost_before"], rep["mean_cost_after"]],
    ]
    return "\n".join(
        [
            f"synchronised {rep['cycles']} '{rep['action']}' cycles, F = {rep['frames']} frames, "
            f"b = {rep['b']}, D = {rep['max_disparity'] or 'unbounded'}, µ = {rep['mu']}; data: {rep['source']}",
            f"pattern: cycle {rep['pattern']} (trial {rep['pattern_trial']}), max |Δ| = {rep['max_abs_disparity']}",
            table(rows, ["", "linear", "synchronised"], floatfmt=".4f"),
            f"ratio after/before: {rep['ratio']:.3f}; time {rep['seconds']:.2f} s (incl. compilation)",
        ]
    )


def run(args) -> int:

    rep = sync_report(args.action, args.data, args.b, args.max_disparity, args.mu, plot=args.plot)
    emit(args, rep, report_text(rep))
    return 0
