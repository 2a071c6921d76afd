"""Figures 6.6 and 6.7: 3D joint error per frame, mean ± std over the runs, PFT vs NPFT,
for each test sequence and view, observing all joints (fig. 6.6) or 3 joints (fig. 6.7)
(thesis §6.3.4).  The same grid as Table 6.3 (`table_6_3.run_grid`), keeping the
per-frame curves; the table's statistics are stored too."""

from __future__ import annotations

import numpy as np

from aspace_jax.experiments import common, config, table_6_3
from aspace_jax.plots import figures as plots


def _curves(row, res):
    err = np.asarray(res.errors, np.float64)  # (R,T')
    return {
        "curve_frames": np.asarray(res.frames).tolist(),
        "curve_mean_mm": err.mean(0).tolist(),
        "curve_std_mm": err.std(0).tolist(),
    }


def figures(results: dict, out_dir) -> list:
    """fig_6_6.png (all joints) and fig_6_7.png (3 joints, or any other set).  -> paths."""

    out = []
    rows = results["cells"]
    for js in dict.fromkeys(r["joints"] for r in rows):
        panels = []
        for seq in dict.fromkeys(r["sequence"] for r in rows):
            for view in dict.fromkeys(r["view"] for r in rows):
                curves = [
                    {
                        "label": r["tracker"].upper(),
                        "frames": r["curve_frames"],
                        "mean": r["curve_mean_mm"],
                        "std": r["curve_std_mm"],
                    }
                    for r in rows
                    if r["joints"] == js and r["sequence"] == seq and r["view"] == view
                ]
                if curves:
                    panels.append({"title": f"{seq}, {view} view", "curves": curves})
        name = {"all": "fig_6_6.png", "3": "fig_6_7.png"}.get(js, f"fig_joints_{js.replace(',', '_')}.png")
        runs = results["runs"]
        plots.error_curves(panels, out_dir / name, title=f"2D evidence: {js} joints; mean ± std over {runs} runs")
        out.append(name)
    return out


def run(cfg: config.TrackingConfig, out_dir, progress, data=None) -> dict:
    results, timing = table_6_3.run_grid(cfg, progress, data, keep=_curves)
    results["figures"] = figures(results, out_dir)
    results["timing"] = timing
    return results


def markdown(results: dict) -> str:
    """Per-curve summaries (mean over frames, final-frame error, worst frame) and the figures."""
    rows = []
    for r in results["cells"]:
        m = np.asarray(r["curve_mean_mm"])
        rows.append(
            [
                r["joints"],
                r["view"],
                r["sequence"],
                r["tracker"].upper(),
                common.fmt(float(m.mean())),
                common.fmt(float(m[-1])),
                common.fmt(float(m.max())),
                common.fmt(float(np.mean(r["curve_std_mm"]))),
                common.fmt(r.get("thesis_mean_mm")),
            ]
        )
    tab = common.md_table(
        rows,
        [
            "joints",
            "view",
            "seq",
            "tracker",
            "mean mm",
            "last frame mm",
            "worst frame mm",
            "mean std over runs mm",
            "thesis mean mm",
        ],
    )
    figs = "\n".join(f"![{f}]({f})" for f in results.get("figures", []))
    return f"Error per frame, mean over {results['runs']} runs (figs. 6.6, 6.7).\n\n{tab}\n\n{figs}"


timing_markdown = table_6_3.timing_markdown
