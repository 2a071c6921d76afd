"""What an action's training cycles give (thesis ch. 4), each as a JSON-ready summary:
the aSpace's explained variance and reconstruction error against b (§6.3.3), the
synchronisation of the cycles (§4.3) and the action model learnt from them (§4.4).

The cycles come from `datasets.action_cycles` (the catalogue's training split) or from
the synthetic walker; ``source`` in every summary says which."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

#: actions whose performances are cyclic (the model wraps around at the cycle's end)
CYCLIC_ACTIONS = ("walk", "run")


def aspace_report(action: str, data=None, max_b: int = 12, synthetic_fallback: bool = False,
                  plot: str | None = None) -> dict:
    """Explained variance and reconstruction error (mm) of the aSpace of ``action``'s
    training cycles for b = 1..max_b (`aspace.reconstruction_table`),
    with action, source and trials.  plot: path of the box plot of fig. 6.4a."""
    from aspace_jax import datasets
    from aspace_jax.aspace import reconstruction_table

    if max_b < 1:
        raise ValueError(f"--max-b: expected a positive number, got {max_b}")
    cyc = datasets.action_cycles(action, data, split="train", synthetic_fallback=synthetic_fallback, min_cycles=2)
    tab = reconstruction_table(cyc.joints, bs=range(1, max_b + 1))
    tab.update(action=action, source=cyc.source, trials=cyc.trials())
    if plot:
        from aspace_jax import plots

        plots.reconstruction_boxplot(tab, plot)
    return tab


def _mean_sq(a, b) -> float:
    """Mean over frames of |a(p) - b(p)|²; a, b (..., F, b) -> float."""
    return float(np.mean(np.sum((np.asarray(a) - np.asarray(b)) ** 2, axis=-1)))


def sync_report(action: str, data=None, b: int = 16, max_disparity: int | None = None, mu: float = 0.01,
                plot: str | None = None) -> dict:
    """Load, project (b-D aSpace), resample and synchronise the training cycles of
    ``action`` (`sync.synchronise`).  -> dict: the pattern n*, mean squared distance per
    frame and mean path cost D_n*,m (eq. 4.16) to it before and after, their ratio, the
    largest |disparity|, seconds (including compilation).  plot: fig. 4.11's path."""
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


def train_report(action: str = "walk", data=None, b: int = 5, d: int = 10, output: str | None = None,
                 plot: str | None = None, max_disparity: int | None = None, mu: float | None = None,
                 synthetic: bool = False, synthetic_fallback: bool = False, mirror: bool = False):
    """Learn the action model Γ of ``action`` (`action_model.learn_from_motions`) from its
    training cycles (``synthetic``: the synthetic walkers), save it to ``output`` (.npz)
    and its figures to ``plot`` when given.  mirror: add the cycles' left-right mirror
    images (`mocap.mirror`) to the training set.

    -> (ActionModel, summary dict: action, source, trials, cycles, F, b, d, explained,
    pattern, pattern_trial, mean_sigma, seconds, output[, plot])."""
    from aspace_jax import action_model, datasets

    if b < 1:
        raise ValueError(f"--b must be positive, got {b}")
    if d < 3:
        raise ValueError(f"--d must be at least 3 (the tracker's history needs two estimates), got {d}")
    if output and Path(output).suffix != ".npz":
        # numpy would append .npz silently: say the name the file gets, everywhere
        raise ValueError(f"-o {output}: a model file ends in .npz (e.g. {output}.npz)")
    if synthetic:
        cyc = datasets.synthetic_cycles()
    else:
        cyc = datasets.action_cycles(action, data, split="train", synthetic_fallback=synthetic_fallback, min_cycles=2,
                                     mirror=mirror)
    model, info = action_model.learn_from_motions(cyc.joints, b=b, d=d, cyclic=action in CYCLIC_ACTIONS,
                                                  max_disparity=max_disparity, mu=mu)
    if output:
        action_model.save(model, output)
    summary = dict(
        action=action, source=cyc.source, trials=cyc.trials(), cycles=info["n_cycles"],
        F=info["F"], b=info["b"], d=d, explained=info["explained"], pattern=info["pattern"],
        pattern_trial=cyc.trial[info["pattern"]], mean_sigma=info["mean_sigma"],
        seconds=info["seconds"], output=output, mirror=bool(mirror),
    )
    if plot:
        from aspace_jax import plots_model

        plots_model.model_summary(model, plot, title=f"{action}: {summary['cycles']} cycles, b={b}")
        summary["plot"] = plot
    return model, summary
