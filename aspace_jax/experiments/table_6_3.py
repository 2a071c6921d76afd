"""Table 6.3: PFT vs NPFT × lateral/frontal view × all joints / 3 joints × test sequences
S1, S2 (thesis §6.3.4).  Per cell, 30 runs in one vmapped call; mean/max/min/std of the
per-run mean errors (eq. 6.1, mm) and the spread of the estimates across runs.

The model is trained once on the catalogue's training split (b=5, d=10).  Thesis numbers
(Table 6.3; S2 there is HumanEva-I S1 walking, here a CMU subject never trained on) sit
beside ours.  The thesis's second block has column groups "STD" and "STD Estimate"; its
first pair of columns is read as the std of the run errors, the second as the spread of
the estimates (the text: NPFT's estimates vary far more than PFT's).
"""

from __future__ import annotations

import dataclasses
import itertools

from aspace_jax.experiments import common, config
from aspace_jax.plots import figures as plots

#: (joint set, view, sequence) -> stat -> (NPFT, PFT), mm (thesis Table 6.3)
THESIS = {
    ("all", "lateral", "S1"): {
        "mean": (25.53, 14.80),
        "max": (32.83, 19.29),
        "min": (16.08, 13.13),
        "std": (4.29, 1.08),
        "estimate_std": (3.48, 0.81),
    },
    ("all", "lateral", "S2"): {
        "mean": (29.91, 19.95),
        "max": (54.31, 21.10),
        "min": (16.89, 15.72),
        "std": (8.00, 1.81),
        "estimate_std": (3.80, 1.42),
    },
    ("all", "frontal", "S1"): {
        "mean": (69.57, 23.48),
        "max": (118.22, 48.98),
        "min": (32.15, 12.60),
        "std": (22.53, 10.07),
        "estimate_std": (29.15, 7.24),
    },
    ("all", "frontal", "S2"): {
        "mean": (71.34, 27.57),
        "max": (149.36, 51.38),
        "min": (29.37, 17.37),
        "std": (39.63, 12.02),
        "estimate_std": (27.57, 8.36),
    },
    ("3", "lateral", "S1"): {
        "mean": (40.87, 19.70),
        "max": (55.30, 39.55),
        "min": (17.03, 10.14),
        "std": (9.40, 6.65),
        "estimate_std": (20.15, 2.64),
    },
    ("3", "lateral", "S2"): {
        "mean": (36.42, 19.68),
        "max": (64.59, 36.60),
        "min": (19.22, 10.75),
        "std": (10.05, 7.49),
        "estimate_std": (30.43, 3.73),
    },
    ("3", "frontal", "S1"): {
        "mean": (77.08, 24.42),
        "max": (169.43, 41.21),
        "min": (35.17, 12.87),
        "std": (40.82, 10.43),
        "estimate_std": (57.44, 7.54),
    },
    ("3", "frontal", "S2"): {
        "mean": (78.00, 24.82),
        "max": (165.19, 51.51),
        "min": (38.02, 14.65),
        "std": (33.89, 12.71),
        "estimate_std": (61.83, 6.29),
    },
}
STATS = ("mean", "max", "min", "std", "estimate_std")


def thesis_value(variant: str, joints: str, view: str, seq: str, stat: str):
    """The thesis's Table 6.3 entry (mm) or None (generic PF, other sequences)."""
    col = {"npft": 0, "pft": 1}.get(variant)
    row = THESIS.get((joints, view, seq.upper()))
    return None if col is None or row is None else row[stat][col]


def cells(cfg: config.TrackingConfig, seqs):
    """The grid, outermost first: joint set, view, sequence, variant (Table 6.3's order)."""
    return list(itertools.product(cfg.eval.joint_sets, cfg.eval.views, seqs, cfg.tracker.variants))


def run_grid(cfg: config.TrackingConfig, progress, data=None, keep=None):
    """Track every cell.  keep(row, TrackResult) -> extra dict stored with the row (per-frame
    curves for figs. 6.6/6.7).  -> (results dict, timing dict)."""
    model, train = common.train_model(cfg, data)
    seqs = common.test_sequences(cfg, data)
    grid = cells(cfg, seqs)
    bar = progress(len(grid), cfg.experiment.name)
    rows, timing_rows = [], []
    for joints, view, seq, variant in grid:
        row, res, tim = common.track_cell(cfg, model, seq, variant, view, joints)
        for stat in STATS:
            row[f"thesis_{stat}_mm"] = thesis_value(variant, joints, view, seq.name, stat)
        if keep is not None:
            row.update(keep(row, res))
        rows.append(row)
        timing_rows.append({k: row[k] for k in ("sequence", "view", "joints", "tracker")} | tim)
        bar.update()
    bar.close()
    steady = sum(t["steady_s"] for t in timing_rows)
    timing = {
        "cells": timing_rows,
        "total_s": sum(t["seconds"] for t in timing_rows),
        "total_steady_s": steady,
        "timing_pass": cfg.eval.timing_pass,
        "compiles": sum(t["compiled"] for t in timing_rows),
    }
    results = {
        "train": train,
        "sequences": [common.sequence_info(s) for s in seqs],
        "cells": rows,
        "tracker": dataclasses.asdict(cfg.tracker),
        "runs": cfg.eval.runs,
    }
    return results, timing


def figure(results: dict, out_dir) -> list:
    """table_6_3.png: mean error per cell, ours beside the thesis's.  -> file names."""

    rows = results["cells"]
    keys = list(dict.fromkeys((r["joints"], r["view"], r["sequence"]) for r in rows))
    variants = list(dict.fromkeys(r["tracker"] for r in rows))
    by = {v: _pair(rows, v) for v in variants}
    ours = {v.upper(): [by[v][k]["mean_mm"] if k in by[v] else None for k in keys] for v in variants}
    thesis = {v.upper(): [by[v][k]["thesis_mean_mm"] if k in by[v] else None for k in keys] for v in variants}
    labels = [f"{j} joints, {view}, {s}" for j, view, s in keys]
    plots.bars_vs_thesis(
        labels, ours, thesis, out_dir / "table_6_3.png", title=f"Table 6.3: mean error over {results['runs']} runs"
    )
    return ["table_6_3.png"]


def run(cfg: config.TrackingConfig, out_dir, progress, data=None) -> dict:
    """Run the table; -> results (with a 'timing' entry the runner moves to timing.json)."""
    results, timing = run_grid(cfg, progress, data)
    results["figures"] = figure(results, out_dir)
    results["timing"] = timing
    return results


def _pair(rows, variant):
    return {(r["joints"], r["view"], r["sequence"]): r for r in rows if r["tracker"] == variant}


def markdown(results: dict) -> str:
    """Table 6.3 as Markdown: ours beside the thesis's, mm."""
    rows = results["cells"]
    variants = sorted({r["tracker"] for r in rows}, key=lambda v: ("npft", "pft", "generic").index(v))
    keys = list(dict.fromkeys((r["joints"], r["view"], r["sequence"]) for r in rows))
    by = {v: _pair(rows, v) for v in variants}
    head = ["joints", "view", "seq"]
    for stat in ("mean", "max", "min", "std", "estimate_std"):
        for v in variants:
            head.append(f"{stat} {v.upper()} (thesis)")
    body = []
    for k in keys:
        line = [k[0], k[1], k[2]]
        for stat in ("mean", "max", "min", "std", "estimate_std"):
            for v in variants:
                r = by[v].get(k)
                if r is None:
                    line.append("–")
                    continue
                th = r.get(f"thesis_{stat}_mm")
                line.append(f"{common.fmt(r[f'{stat}_mm'])} ({common.fmt(th)})")
        body.append(line)
    runs = results["runs"]
    n = rows[0]["particles"] if rows else 0
    acc = "; ".join(
        f"{r['tracker'].upper()} {r['joints']}/{r['view']}/{r['sequence']} {r['draws_per_accept']:.2f}"
        for r in rows
        if r["tracker"] == "pft"
    )
    seqs = ", ".join(
        f"{s['name']} = {s['trial']} frames {s['frames'][0]}-{s['frames'][1]} ({s['cycles']} cycles)"
        for s in results["sequences"]
    )
    t = results["train"]
    return "\n".join(
        [
            f"Tracking error (eq. 6.1, mm), {runs} runs per cell, N = {n}; ours (thesis Table 6.3).",
            f"Model: {t['cycles']} cycles of {len(t['trials'])} trials, F = {t['F']}, b = {t['b']} "
            f"({100 * t['explained']:.1f} % variance), d = {t['d']}. Test: {seqs}.",
            "",
            common.md_table(body, head),
            "",
            f"Predictions per accepted particle (PFT): {acc}.",
            "",
            "\n".join(f"![{f}]({f})" for f in results.get("figures", [])),
        ]
    )


def timing_markdown(timing: dict) -> str:
    """Wall time per cell and in total, compile excluded where a timing pass ran."""
    if not timing or not timing.get("cells"):
        return ""
    rows = [
        [
            c["tracker"].upper(),
            c["joints"],
            c["view"],
            c["sequence"],
            common.fmt(c["seconds"]),
            common.fmt(c["steady_s"]),
            common.fmt(c["compile_s"], ".1f"),
            common.fmt(c["ms_per_frame"]),
        ]
        for c in timing["cells"]
    ]
    tab = common.md_table(
        rows,
        [
            "tracker",
            "joints",
            "view",
            "seq",
            "s (first call)",
            "s (steady)",
            "compile s (first − steady, ≥ 0)",
            "ms/frame (all runs)",
        ],
    )
    how = (
        "cells that compiled were re-timed (timing pass), so the steady total excludes compilation"
        if timing.get("timing_pass")
        else "no timing pass: the cells that compiled include their compile time"
    )
    return (
        f"Timing: {timing['total_steady_s']:.1f} s for {len(rows)} cells after compilation "
        f"({timing['total_s']:.1f} s incl. {timing['compiles']} compilations); {how}.\n\n{tab}"
    )
