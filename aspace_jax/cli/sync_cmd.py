"""``aspace-jax sync``: synchronise an action's training cycles by dense matching (§4.3)."""

from __future__ import annotations

import time

import numpy as np

from aspace_jax.cli._common import add_data_arg, print_json, table


def register(sub) -> None:
    from aspace_jax import sync

    p = sub.add_parser("sync", help="synchronise an action's training cycles in its aSpace (DSI trellis, §4.3)")
    p.add_argument("--action", default="walk")
    add_data_arg(p)
    p.add_argument("--b", type=int, default=16, help="aSpace dimensions (default 16)")
    p.add_argument("--max-disparity", type=int, default=sync.DEFAULT_MAX_DISPARITY,
                   help="disparity range D in frames (default: bounded only by the slope constraint)")
    p.add_argument("--mu", type=float, default=sync.DEFAULT_MU,
                   help=f"smoothness weight µ of eq. 4.16 (default {sync.DEFAULT_MU})")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.add_argument("--plot", metavar="PNG", default=None,
                   help="save the first 4 aSpace dimensions before and after synchronisation (fig. 4.11)")
    p.set_defaults(func=run)


def _mean_sq(a, b) -> float:
    """Mean over frames of |a(p) - b(p)|²; a, b (..., F, b) -> float."""
    return float(np.mean(np.sum((np.asarray(a) - np.asarray(b)) ** 2, axis=-1)))


def sync_report(action: str, data, b: int = 16, max_disparity: int | None = None, mu: float = 0.01,
                plot: str | None = None) -> dict:
    """Load, project, resample and synchronise the training cycles of ``action``."""
    from aspace_jax import aspace, body, datasets, sync

    if b < 1:
        raise ValueError(f"--b: expected a positive number of dimensions, got {b}")
    cyc = datasets.action_cycles(action, data, split="train", min_cycles=2)
    psi = [np.asarray(body.directions(j)).reshape(len(j), -1) for j in cyc.joints]
    space = aspace.fit(np.concatenate(psi), b=b)
    xs = [np.asarray(aspace.project(space, s)) for s in psi]

    t0 = time.perf_counter()
    X = sync.resample_all(xs)
    res = sync.synchronise(X, max_disparity, mu)
    res.aligned.block_until_ready()
    seconds = time.perf_counter() - t0

    n = res.pattern
    others = [m for m in range(len(xs)) if m != n]
    before = float(np.mean([_mean_sq(X[m], X[n]) for m in others])) if others else 0.0
    after = float(np.mean([_mean_sq(res.aligned[m], X[n]) for m in others])) if others else 0.0
    costs = np.asarray(res.costs)
    linear_cost = float(np.mean([np.sum((np.asarray(X[m]) - np.asarray(X[n])) ** 2) for m in others])) if others else 0.0
    out = {
        "action": action,
        "source": cyc.source,
        "cycles": len(xs),
        "frames": int(X.shape[1]),
        "b": b,
        "max_disparity": max_disparity,
        "mu": mu,
        "pattern": n,
        "pattern_trial": cyc.trial[n],
        "mean_sq_dist_before": before,
        "mean_sq_dist_after": after,
        "ratio": after / before if before > 0 else 1.0,
        "mean_cost_before": linear_cost,
        "mean_cost_after": float(np.mean(costs[n, others])) if others else 0.0,
        "max_abs_disparity": int(np.max(np.abs(np.asarray(res.disparity)))),
        "seconds": seconds,
    }
    if plot:
        from aspace_jax import plots

        plots.sync_figure(np.asarray(X), np.asarray(res.aligned), plot, pattern=n)
    return out


def run(args) -> int:
    rep = sync_report(args.action, args.data, args.b, args.max_disparity, args.mu, plot=args.plot)
    if not args.json:
        print(f"synchronised {rep['cycles']} '{rep['action']}' cycles, F = {rep['frames']} frames, "
              f"b = {rep['b']}, D = {rep['max_disparity'] or 'unbounded'}, µ = {rep['mu']}; data: {rep['source']}")
        print(f"pattern: cycle {rep['pattern']} (trial {rep['pattern_trial']}), max |Δ| = {rep['max_abs_disparity']}")
        rows = [
            ["mean squared distance per frame to the pattern", rep["mean_sq_dist_before"], rep["mean_sq_dist_after"]],
            ["mean path cost D_n*,m (eq. 4.16)", rep["mean_cost_before"], rep["mean_cost_after"]],
        ]
        print(table(rows, ["", "linear", "synchronised"], floatfmt=".4f"))
        print(f"ratio after/before: {rep['ratio']:.3f}; time {rep['seconds']:.2f} s (incl. compilation)")
        if args.plot:
            print(f"plot: {args.plot}")
    else:
        print_json(rep)
    return 0
