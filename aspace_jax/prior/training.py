"""What an action's training cycles give (thesis ch. 4), each as a JSON-ready summary:
the aSpace's explained variance and reconstruction error against b (§6.3.3), the
synchronisation of the cycles (§4.3) and the action model learnt from them (§4.4).

The cycles come from `datasets.action_cycles` (the catalogue's training split) or from
the synthetic walker; ``source`` in every summary says which."""

from __future__ import annotations

import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from aspace_jax.core import aspace, body
from aspace_jax.core.aspace import reconstruction_table
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.plots import figures as plots
from aspace_jax.plots import model as plots_model
from aspace_jax.prior import combined, from_motions, model_file, sync

#: actions whose performances are cyclic (the model wraps around at the cycle's end)
CYCLIC_ACTIONS = ("walk", "run")


def aspace_report(
    action: str, data=None, max_b: int = 12, synthetic_fallback: bool = False, plot: str | None = None
) -> dict:
    """Explained variance and reconstruction error (mm) of the aSpace of ``action``'s
    training cycles for b = 1..max_b (`aspace.reconstruction_table`),
    with action, source and trials.  plot: path of the box plot of fig. 6.4a."""

    if max_b < 1:
        raise ValueError(f"max_b: expected a positive number, got {max_b}")
    cyc = datasets.action_cycles(action, data, split="train", synthetic_fallback=synthetic_fallback, min_cycles=2)
    tab = reconstruction_table(cyc.joints, bs=range(1, max_b + 1))
    tab.update(action=action, source=cyc.source, trials=cyc.trials())
    if plot:
        plots.reconstruction_boxplot(tab, plot)
    return tab


def _mean_sq(a, b) -> float:
    """Mean over frames of |a(p) - b(p)|²; a, b (..., F, b) -> float."""
    return float(np.mean(np.sum((np.asarray(a) - np.asarray(b)) ** 2, axis=-1)))


def sync_report(
    action: str, data=None, b: int = 16, max_disparity: int | None = None, mu: float = 0.01, plot: str | None = None
) -> dict:
    """Load, project (b-D aSpace), resample and synchronise the training cycles of
    ``action`` (`sync.synchronise`).  -> dict: the pattern n*, mean squared distance per
    frame and mean path cost D_n*,m (eq. 4.16) to it before and after, their ratio, the
    largest |disparity|, seconds (including compilation).  plot: fig. 4.11's path."""

    if b < 1:
        raise ValueError(f"b: expected a positive number of dimensions, got {b}")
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
    linear_cost = (
        float(np.mean([np.sum((np.asarray(X[m]) - np.asarray(X[n])) ** 2) for m in others])) if others else 0.0
    )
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
        plots.sync_figure(np.asarray(X), np.asarray(res.aligned), plot, pattern=n)
    return out


def _check_d(d: int) -> None:
    """ValueError unless the history length d leaves the tracker two estimates (d ≥ 3)."""
    if d < 3:
        raise ValueError(f"d: must be at least 3 (the tracker's history needs two estimates), got {d}")


def _check_model_path(output: str | None) -> None:
    """ValueError unless ``output`` (a model file to write, or None) ends in .npz."""
    if output and Path(output).suffix != ".npz":
        # numpy would append .npz silently: say the name the file gets, everywhere
        raise ValueError(f"output: a model file ends in .npz, got {output} (e.g. {output}.npz)")


def _train_summary(action: str, cyc, info: dict, d: int, output, mirror: bool, person: bool, from_files: bool) -> dict:
    """The summary of `train_report` from the training cycles ``cyc`` and the info dict
    of `from_motions.learn_from_motions` (the keys `train_report` lists)."""
    summary = dict(
        action=action,
        source=cyc.source,
        trials=cyc.trials(),
        cycles=info["n_cycles"],
        F=info["F"],
        b=info["b"],
        d=d,
        explained=info["explained"],
        pattern=info["pattern"],
        pattern_trial=cyc.trial[info["pattern"]],
        mean_sigma=info["mean_sigma"],
        seconds=info["seconds"],
        output=output,
        mirror=bool(mirror),
    )
    if person:  # only then, so the summaries of plain models keep their keys
        summary["person"] = True
    if from_files or cyc.skipped:
        summary["skipped"] = datasets.skipped_messages(cyc.skipped)
    if from_files:
        summary["fps"] = float(cyc.fps)
    return summary


def train_report(
    action: str = "walk",
    data=None,
    b: int = 5,
    d: int = 10,
    output: str | None = None,
    plot: str | None = None,
    max_disparity: int | None = None,
    mu: float | None = None,
    synthetic: bool = False,
    synthetic_fallback: bool = False,
    mirror: bool = False,
    files=None,
    options: dict | None = None,
    split: str = "train",
    person: bool = False,
):
    """Learn the action model Γ of ``action`` (`from_motions.learn_from_motions`) from its
    training cycles (the catalogue's ``split``: "train", or "table_4_2" for the thesis's
    own training set as far as the data holds it; ``synthetic``: the synthetic walkers; ``files``: the cycles of
    these motion files, trial ids or `Motion`s instead of the catalogue's split,
    `datasets.motion_cycles`, read with the `mocap.load` ``options``), save it to
    ``output`` (.npz) and its figures to ``plot`` when given.  mirror: add the cycles'
    left-right mirror images (`mocap.mirror`) to the training set.  person: name the
    training subjects, so the aSpace is fitted on postures freed of each subject's
    static offset and the model carries the prior of a new person's offset (`person`;
    a mirror image counts as a subject of its own).  A cycle in which a
    joint is missing is left out (an aSpace takes no NaN posture); ValueError naming
    the files when fewer than 2 cycles are left.

    -> (ActionModel, summary dict: action, source, trials, cycles, F, b, d, explained,
    pattern, pattern_trial, mean_sigma, seconds, output[, plot]; with ``files`` or a
    cycle left out also skipped: one line per trial, `datasets.skipped_messages`;
    with ``files`` also fps, the rate the model's frames are at)."""

    if b < 1:
        raise ValueError(f"b: must be positive, got {b}")
    _check_d(d)
    _check_model_path(output)
    if files is not None and synthetic:
        raise ValueError("files and synthetic: train on one of them")
    if synthetic:
        cyc = datasets.synthetic_cycles()
    elif files is not None:
        cyc = datasets.motion_cycles(files, data, options, mirror=mirror, min_cycles=2)
    else:
        cyc = datasets.action_cycles(
            action, data, split=split, synthetic_fallback=synthetic_fallback, min_cycles=2, mirror=mirror
        )
    if person and len(set(cyc.subject)) < 2:
        raise ValueError(
            f"person: the training cycles come from {len(set(cyc.subject))} subject(s); the spread "
            "of people needs at least 2"
        )
    model, info = from_motions.learn_from_motions(
        cyc.joints,
        b=b,
        d=d,
        cyclic=action in CYCLIC_ACTIONS,
        max_disparity=max_disparity,
        mu=mu,
        subjects=list(cyc.subject) if person else None,
    )
    if files is not None:
        # the cycles come as joint arrays, which learn_from_motions takes to be at the
        # CMU rate: the files' own rate is the one the model's frames are at
        model = model._replace(fps=jnp.asarray(float(cyc.fps)))
    if output:
        model_file.save(model, output)
    summary = _train_summary(action, cyc, info, d, output, mirror, person, files is not None)
    if plot:
        plots_model.model_summary(model, plot, title=f"{action}: {summary['cycles']} cycles, b={b}")
        summary["plot"] = plot
    return model, summary


def parse_actions(text: str) -> list:
    """A comma list of action names ("walk,run") -> the list, each checked against
    `CYCLIC_ACTIONS` (ValueError naming the unknown one and the known ones)."""
    names = [a.strip() for a in str(text).split(",") if a.strip()]
    if not names:
        raise ValueError(f"actions: expected a comma list of actions such as walk,run, got {text!r}")
    for a in names:
        if a not in CYCLIC_ACTIONS:
            raise ValueError(f"actions: unknown action {a!r}; known: {', '.join(CYCLIC_ACTIONS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"actions: an action is named twice in {text!r}")
    return names


def train_actions_report(
    actions,
    data=None,
    b: int = 5,
    d: int = 10,
    output: str | None = None,
    plot: str | None = None,
    max_disparity: int | None = None,
    mu: float | None = None,
    b_other: int = 5,
):
    """Learn one model of several actions (`from_motions.learn_actions`: one aSpace over
    every action's training postures, one Γ per action) from each action's training
    cycles, save it to ``output`` (.npz).

    actions: list of names (or a comma string) of `CYCLIC_ACTIONS`; b: aSpace directions
    of the first action's own PCA, b_other: of each later action's residual
    (`aspace.fit_nested`), b + (A−1)·b_other in all.
    -> (ActionModel, summary dict: actions, source, per-action trials/cycles/F/dims (the
    leading directions the action moves in), b, d, explained, seconds, output)."""

    if isinstance(actions, str):
        actions = parse_actions(actions)
    if b < 1 or b_other < 1:
        raise ValueError(f"b and b_other: must be positive, got {b} and {b_other}")
    if b + (len(actions) - 1) * b_other > 36:
        raise ValueError(
            f"b {b} + {len(actions) - 1} × b_other {b_other}: more than the 36 direction cosines of a posture"
        )
    _check_d(d)
    _check_model_path(output)
    t0 = time.perf_counter()
    cycles = {a: datasets.action_cycles(a, data, split="train", min_cycles=2) for a in actions}
    kw = {k: v for k, v in (("max_disparity", max_disparity), ("mu", mu)) if v is not None}
    model, infos = from_motions.learn_actions(
        {a: list(c.joints) for a, c in cycles.items()},
        b=[b] + [b_other] * (len(actions) - 1),
        d=d,
        cyclic={a: a in CYCLIC_ACTIONS for a in actions},
        **kw,
    )
    if output:
        model_file.save(model, output)
    per = {
        a: dict(
            trials=cycles[a].trials(),
            cycles=infos[a]["n_cycles"],
            F=infos[a]["F"],
            dims=int(model.segments.dims[k]),
            pattern_trial=cycles[a].trial[infos[a]["pattern"]],
            mean_sigma=infos[a]["mean_sigma"],
        )
        for k, a in enumerate(actions)
    }
    summary = dict(
        actions=list(actions),
        source=next(iter(cycles.values())).source,
        per_action=per,
        F=model.F,
        b=model.b,
        d=d,
        explained=infos["space_explained"],
        seconds=time.perf_counter() - t0,
        output=output,
    )
    if plot:
        plots_model.model_summary(
            combined.select(model, actions[0]),
            plot,
            title=f"{actions[0]} in the aSpace of {'+'.join(actions)}, b={b}",
        )
        summary["plot"] = plot
    return model, summary
