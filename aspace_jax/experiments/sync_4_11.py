"""Synchronisation of a training set (thesis §4.3, fig. 4.11; timings of §6.1) through
`aspace_jax.prior.training.sync_report`: the action's training cycles in a b-D aSpace,
resampled to F frames, synchronised onto the pattern n* (eq. 4.23); before/after plot.

Timing (timing.json): the whole set and one pair (`sync.dsi`), each after a warm-up
call, best of sync.timing_repeats.  Thesis (C++, Pentium D): 1.5e-2 s for two
sequences, 0.6 s for the 51-performance bending set."""

from __future__ import annotations

import time

import jax
import numpy as np

from aspace_jax.core import aspace, body
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.experiments import common, config
from aspace_jax.prior import sync
from aspace_jax.prior.training import sync_report

THESIS = {"pair_s": 1.5e-2, "set_s": 0.6, "set_size": 51}


def _best(fn, repeats: int) -> float:
    fn()  # warm-up: compiles
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run(cfg: config.SyncConfig, out_dir, progress, data=None) -> dict:

    s = cfg.sync
    D = common.sync_disparity(s.max_disparity)
    bar = progress(3, cfg.experiment.name)
    rep = sync_report(s.action, data, s.b, D, s.mu, plot=str(out_dir / "fig_4_11.png"))
    bar.update()
    rep.pop("seconds", None)
    rep["source"] = common.source_label(rep["source"])
    # the same inputs as sync_report, for steady-state timings
    cyc = datasets.action_cycles(s.action, data, split="train", min_cycles=2)
    psi = [np.asarray(body.directions(j)).reshape(len(j), -1) for j in cyc.joints]
    space = aspace.fit(np.concatenate(psi), b=s.b)
    X = sync.resample_all([np.asarray(aspace.project(space, p)) for p in psi])
    reps = s.timing_repeats
    set_s = _best(lambda: jax.block_until_ready(sync.synchronise(X, D, s.mu).aligned), reps)
    bar.update()
    pair_s = _best(lambda: jax.block_until_ready(sync.dsi(X[0], X[1], D, s.mu).cost), reps)
    bar.update()
    bar.close()
    rep["figures"] = ["fig_4_11.png"]
    rep["thesis"] = THESIS
    rep["timing"] = {"set_s": set_s, "pair_s": pair_s, "set_size": int(X.shape[0]), "frames": int(X.shape[1])}
    return rep


def markdown(results: dict) -> str:
    r = results
    rows = [
        [
            "mean squared distance per frame to the pattern",
            common.fmt(r["mean_sq_dist_before"], ".4f"),
            common.fmt(r["mean_sq_dist_after"], ".4f"),
        ],
        [
            "mean path cost D_n*,m (eq. 4.16)",
            common.fmt(r["mean_cost_before"], ".4f"),
            common.fmt(r["mean_cost_after"], ".4f"),
        ],
    ]
    return "\n".join(
        [
            f"Synchronisation (§4.3, fig. 4.11): {r['cycles']} '{r['action']}' training cycles, F = {r['frames']}, "
            f"b = {r['b']}, D = {r['max_disparity'] or 'unbounded'}, µ = {r['mu']}; pattern = cycle {r['pattern']} "
            f"({r['pattern_trial']}), max |Δ| = {r['max_abs_disparity']}, after/before = {r['ratio']:.3f}.",
            "",
            common.md_table(rows, ["", "linear resampling", "synchronised"]),
            "",
            "![fig_4_11.png](fig_4_11.png)",
        ]
    )


def timing_markdown(timing: dict) -> str:
    if not timing:
        return ""
    return (
        f"Timing (after compilation, best of repeats): one pair {timing['pair_s'] * 1e3:.2f} ms, the whole set of "
        f"{timing['set_size']} × {timing['frames']} frames {timing['set_s'] * 1e3:.1f} ms (thesis, C++: "
        f"{THESIS['pair_s'] * 1e3:.0f} ms per pair, {THESIS['set_s']} s for {THESIS['set_size']} performances)."
    )
