"""Figure 6.5: error, time per frame and prediction acceptance ratio vs the number of
particles N, for the generic PF, NPFT and PFT (thesis §6.3.4).

For each variant and each N of tracker.particle_counts, eval.runs runs on the first test
sequence (the thesis used 1 CMU cycle), eval.views[0], eval.joint_sets[0].  Time per
frame is measured on a second call when eval.timing_pass is set (the first compiles)
and given per run (wall time of the vmapped batch / runs); it goes to timing.json.
The acceptance ratio (fig. 6.5b) is the mean number of predictions drawn per accepted
particle, per frame, averaged over runs.

Thesis (MATLAB, Pentium 4): N=100: generic 189.27, NPFT 36.93, PFT 19.53 mm at 0.63,
0.63, 0.70 s/frame; N=10000: 28.32, 15.85, 8.16 mm at 62.97, 63.02, 70.08 s/frame; mean
acceptance ratio 6.26, peaks near 20."""

from __future__ import annotations

import numpy as np

from aspace_jax.experiments import common, config
from aspace_jax.plots import figures as plots

THESIS = {
    "particles": [100, 10000],
    "mean_mm": {"generic": [189.27, 28.32], "npft": [36.93, 15.85], "pft": [19.53, 8.16]},
    "s_per_frame": {"generic": [0.63, 62.97], "npft": [0.63, 63.02], "pft": [0.70, 70.08]},
    "acceptance_mean": 6.26,
}


def run(cfg: config.TrackingConfig, out_dir, progress, data=None) -> dict:

    model, train = common.train_model(cfg, data)
    seq = common.test_sequences(cfg, data)[0]
    view, joints = cfg.eval.views[0], cfg.eval.joint_sets[0]
    counts = list(cfg.tracker.particle_counts)
    variants = list(cfg.tracker.variants)
    bar = progress(len(counts) * len(variants), cfg.experiment.name)
    rows, timing, curves = [], [], {}
    for variant in variants:
        for n in counts:
            row, res, tim = common.track_cell(cfg, model, seq, variant, view, joints, particles=n)
            rows.append(row)
            timing.append({"tracker": variant, "particles": n} | tim)
            curves[f"{variant}:{n}"] = np.asarray(res.outputs.draws_per_accept, np.float64).mean(0).tolist()
            bar.update()
    bar.close()
    err = {v: [r["mean_mm"] for r in rows if r["tracker"] == v] for v in variants}
    th = {v.upper(): (THESIS["particles"], THESIS["mean_mm"][v]) for v in variants}
    plots.lines_vs(
        counts,
        {v.upper(): e for v, e in err.items()},
        out_dir / "fig_6_5a_error.png",
        "particles N",
        "mean 3D joint error (mm)",
        title=f"{seq.name}, {view} view, {joints} joints",
        logx=True,
        logy=True,
        thesis=th,
    )
    ms = {v.upper(): [t["ms_per_frame_per_run"] for t in timing if t["tracker"] == v] for v in variants}
    plots.lines_vs(
        counts,
        ms,
        out_dir / "fig_6_5a_time.png",
        "particles N",
        "ms per frame per run",
        title="time per frame (this machine; timing.json)",
        logx=True,
        logy=True,
    )
    acc = {f"PFT N={n}": curves[f"pft:{n}"] for n in counts if f"pft:{n}" in curves}
    if acc:
        frames = list(range(int(model.d), int(model.d) + len(next(iter(acc.values())))))
        plots.lines_vs(
            frames,
            acc,
            out_dir / "fig_6_5b.png",
            "frame",
            "predictions per accepted particle",
            title="posture-filter acceptance ratio (fig. 6.5b)",
        )
    figs = ["fig_6_5a_error.png", "fig_6_5a_time.png"] + (["fig_6_5b.png"] if acc else [])
    # ms/frame is a wall time: it lives in timing.json and is merged only into table.md
    return {
        "train": train,
        "sequence": common.sequence_info(seq),
        "cells": rows,
        "acceptance_per_frame": curves,
        "thesis": THESIS,
        "figures": figs,
        "timing": {"cells": timing},
    }


def markdown(results: dict) -> str:
    rows = []
    th = results["thesis"]
    for r in results["cells"]:
        v, n = r["tracker"], r["particles"]
        tm = th["mean_mm"].get(v)
        thesis = common.fmt(tm[th["particles"].index(n)]) if tm and n in th["particles"] else "–"
        rows.append(
            [
                v.upper(),
                n,
                common.fmt(r["mean_mm"]),
                thesis,
                common.fmt(r["std_mm"]),
                common.fmt(r["draws_per_accept"]),
                common.fmt(100 * r["bound_hits"], ".3f"),
            ]
        )
    s = results["sequence"]
    figs = "\n".join(f"![{f}]({f})" for f in results["figures"])
    return "\n".join(
        [
            f"Error vs N (fig. 6.5) on {s['name']} ({s['trial']}, {s['n_frames']} frames, {s['cycles']} cycle(s)), "
            f"{results['cells'][0]['runs']} runs per point, {results['cells'][0]['view']} view, "
            f"{results['cells'][0]['joints']} joints.",
            "",
            common.md_table(
                rows, ["tracker", "N", "mean mm", "thesis mm", "std mm", "predictions/accepted", "slots at bound %"]
            ),
            "",
            f"Thesis mean acceptance ratio (PFT): {th['acceptance_mean']} predictions per accepted particle.",
            "",
            figs,
        ]
    )


def timing_markdown(timing: dict) -> str:
    rows = [
        [
            t["tracker"].upper(),
            t["particles"],
            common.fmt(t["ms_per_frame_per_run"]),
            common.fmt(t["ms_per_frame"]),
            common.fmt(t["compile_s"], ".1f"),
        ]
        for t in timing.get("cells", [])
    ]
    return (
        "Time per frame (this machine, compile excluded by a second call; thesis: 0.63-0.70 s at N=100, "
        "63-70 s at N=10000 in MATLAB):\n\n"
        + common.md_table(rows, ["tracker", "N", "ms/frame per run", "ms/frame (batch of runs)", "compile s"])
    )
