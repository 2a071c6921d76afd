"""Figure 6.4: choosing b (thesis §6.3.3).  (a) reconstruction error of the training
postures vs b (`aspace.reconstruction_table`, eq. 6.1, mm) with the variance kept
(eq. 4.7); (b) tracking error vs b: for each b a model is trained (same split, d) and
PFT tracks the test sequence (N = tracker.particles, eval.views[0], eval.joint_sets[0]).

Thesis: reconstruction error stabilises below 8 mm after b = 5 (94.55 %, 7.68 mm), and
the tracking error is lowest at b = 5, growing as dimensions are added."""

from __future__ import annotations

from aspace_jax.core.aspace import reconstruction_table
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.experiments import common, config
from aspace_jax.plots import figures as plots

THESIS = {"b": 5, "explained_pct": 94.55, "reconstruction_mm": 7.68}


def run(cfg: config.TrackingConfig, out_dir, progress, data=None) -> dict:

    bs = list(cfg.model.bs)
    cyc = datasets.action_cycles(cfg.data.action, data, split=cfg.data.train_split, min_cycles=2)
    tab = reconstruction_table(cyc.joints, bs)
    tab["action"] = cfg.data.action
    plots.reconstruction_boxplot(tab, out_dir / "fig_6_4a.png")
    seq = common.test_sequences(cfg, data)[0]
    variant = cfg.tracker.variants[0]
    view, joints = cfg.eval.views[0], cfg.eval.joint_sets[0]
    bar = progress(len(bs), cfg.experiment.name)
    rows, timing = [], []
    for b in bs:
        if b < cfg.tracker.b_filt and variant == "pft":
            raise ValueError(f"key 'model.bs': b={b} is below tracker.b_filt={cfg.tracker.b_filt}")
        model, _ = common.train_model(cfg, data, b=b)
        row, _, tim = common.track_cell(cfg, model, seq, variant, view, joints)
        row["b"] = b
        rows.append(row)
        timing.append({"b": b} | tim)
        bar.update()
    bar.close()
    track = [r["mean_mm"] for r in rows]
    plots.lines_vs(
        bs,
        {
            "reconstruction (training postures)": tab["error_mm"],
            f"tracking ({variant.upper()}, {seq.name}, {view}, {joints} joints)": track,
        },
        out_dir / "fig_6_4b.png",
        "b (aSpace dimensions)",
        "mean 3D joint error (mm)",
        title=f"error vs b, N = {rows[0]['particles']}, {rows[0]['runs']} runs",
    )
    return {
        "reconstruction": {k: tab[k] for k in ("b", "explained", "error_mm", "per_cycle_mm", "postures", "cycles")},
        "tracking": rows,
        "sequence": common.sequence_info(seq),
        "thesis": THESIS,
        "figures": ["fig_6_4a.png", "fig_6_4b.png"],
        "timing": {"cells": timing},
    }


def markdown(results: dict) -> str:
    rec, trk = results["reconstruction"], {r["b"]: r for r in results["tracking"]}
    rows = []
    for b, ex, err in zip(rec["b"], rec["explained"], rec["error_mm"]):
        t = trk.get(b)
        rows.append(
            [
                b,
                common.fmt(100 * ex),
                common.fmt(err),
                common.fmt(t["mean_mm"]) if t else "–",
                common.fmt(t["std_mm"]) if t else "–",
                common.fmt(t["draws_per_accept"]) if t else "–",
            ]
        )
    t0 = results["tracking"][0]
    th = results["thesis"]
    best = min(results["tracking"], key=lambda r: r["mean_mm"])
    return "\n".join(
        [
            f"aSpace dimensions b (fig. 6.4): {rec['cycles']} training cycles ({rec['postures']} postures); tracking "
            f"{t0['tracker'].upper()} on {results['sequence']['name']}, {t0['view']} view, {t0['joints']} joints, "
            f"N = {t0['particles']}, {t0['runs']} runs per b.",
            "",
            common.md_table(
                rows,
                [
                    "b",
                    "variance kept %",
                    "reconstruction mm",
                    "tracking mean mm",
                    "tracking std mm",
                    "predictions/accepted",
                ],
            ),
            "",
            f"Lowest tracking error at b = {best['b']} ({best['mean_mm']:.2f} mm). Thesis: b = {th['b']} keeps "
            f"{th['explained_pct']} % with {th['reconstruction_mm']} mm reconstruction error and gives the lowest "
            "tracking error.",
            "",
            "![fig_6_4a.png](fig_6_4a.png)\n![fig_6_4b.png](fig_6_4b.png)",
        ]
    )
