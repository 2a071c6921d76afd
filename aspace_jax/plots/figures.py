"""Figures (matplotlib, Agg backend).  Each function takes plain results and a PNG path."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np

from aspace_jax.core.files import atomic_write


def save_figure(fig, path) -> None:

    fig.tight_layout()
    try:
        atomic_write(path, lambda fh: fig.savefig(fh, dpi=110, format=Path(path).suffix.lstrip(".") or "png"))
    finally:
        plt.close(fig)


def reconstruction_boxplot(tab: dict, path) -> None:
    """Box plot of the per-cycle reconstruction error vs b, with explained variance (fig. 6.4a)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.boxplot(tab["per_cycle_mm"], positions=tab["b"], widths=0.6)
    ax.set_xlabel("b (aSpace dimensions)")
    ax.set_ylabel("mean reconstruction error (mm)")
    ax.set_title(f"aSpace of '{tab.get('action', '')}': {tab['cycles']} cycles")
    ax2 = ax.twinx()
    ax2.plot(tab["b"], [100 * e for e in tab["explained"]], "o-", color="tab:red")
    ax2.set_ylabel("explained variance (%)", color="tab:red")
    save_figure(fig, path)


_BONES = [(1, 2), (0, 3), (5, 8), (3, 4), (1, 11), (2, 13), (11, 12), (13, 14), (5, 6), (8, 9), (6, 7), (9, 10)]


def _stick(ax, J, color, lw=1.5, label=None, axes=(0, 1)):
    a, b = axes
    for i, (s, e) in enumerate(_BONES):
        ax.plot([J[s, a], J[e, a]], [J[s, b], J[e, b]], color=color, lw=lw, label=label if i == 0 else None)


def tracking_figure(res, gt, path, title: str = "", n_figures: int = 8) -> None:
    """Error per frame over runs (figs. 6.6/6.7) above a strip of estimated (run 0) vs
    true stick figures seen from the side.  res: a TrackResult; gt: (T,15,3)."""

    err = np.asarray(res.errors)  # (R,T')
    frames = np.asarray(res.frames)
    fig = plt.figure(figsize=(11, 6))
    ax = fig.add_subplot(2, 1, 1)
    ax.fill_between(frames, err.min(0), err.max(0), color="tab:blue", alpha=0.2, label="min-max over runs")
    ax.plot(frames, err.mean(0), color="tab:blue", label=f"mean over {err.shape[0]} runs")
    ax.set_xlabel("frame")
    ax.set_ylabel("3D joint error (mm, eq. 6.1)")
    ax.set_title(title)
    ax.legend(loc="upper right")
    ax2 = fig.add_subplot(2, 1, 2)
    est = np.asarray(res.joints[0])
    idx = np.linspace(0, len(frames) - 1, n_figures).astype(int)
    span = 0.0
    for k, i in enumerate(idx):
        off = np.array([span - gt[frames[i], 0, 0], 0.0, 0.0])
        _stick(ax2, gt[frames[i]] + off, "0.3", 2.0, "true" if k == 0 else None)
        _stick(ax2, est[i] + off, "tab:red", 1.2, "estimate" if k == 0 else None)
        span += 0.9
    ax2.set_aspect("equal")
    ax2.set_axis_off()
    ax2.legend(loc="upper right")
    save_figure(fig, path)


def error_curves(panels, path, title: str = "", ncols: int = 2) -> None:
    """Mean ± std over runs of the 3D joint error per frame, one panel per (sequence, view),
    one line per tracker (figs. 6.6/6.7: PFT solid blue, NPFT dashed red).
    panels: list of dicts {title, curves: [{label, frames, mean, std}]}."""

    styles = {"PFT": ("tab:blue", "-"), "NPFT": ("tab:red", "--"), "GENERIC": ("tab:green", ":")}
    n = len(panels)
    ncols = min(ncols, n)
    nrows = (n + ncols - 1) // ncols
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.5 * ncols, 3.4 * nrows), squeeze=False)
    for ax, panel in zip(axes.ravel(), panels):
        for c in panel["curves"]:
            color, ls = styles.get(c["label"].upper(), (None, "-"))
            f, m, s = (np.asarray(c[k], float) for k in ("frames", "mean", "std"))
            ax.plot(f, m, ls, color=color, label=c["label"])
            ax.fill_between(f, m - s, m + s, color=color, alpha=0.15)
        ax.set_title(panel["title"])
        ax.set_xlabel("frame")
        ax.set_ylabel("3D joint error (mm)")
        ax.legend(loc="upper left")
    for ax in axes.ravel()[n:]:
        ax.set_axis_off()
    if title:
        fig.suptitle(title)
    save_figure(fig, path)


def lines_vs(
    x, series, path, xlabel: str, ylabel: str, title: str = "", logx: bool = False, logy: bool = False, thesis=None
) -> None:
    """One line per series over x (figs. 6.4b, 6.5).  series: {label: y list};
    thesis: optional {label: (x list, y list)} drawn as hollow markers."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, y in series.items():
        ax.plot(x, y, "o-", label=label)
    for label, (tx, ty) in (thesis or {}).items():
        ax.plot(tx, ty, "s", mfc="none", label=f"{label} (thesis)")
    if logx:
        ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.legend()
    save_figure(fig, path)


def bars_vs_thesis(
    labels, ours: dict, thesis: dict, path, ylabel: str = "mean 3D joint error (mm)", title: str = ""
) -> None:
    """Grouped bars: our value per label and series, the thesis's as hollow bars beside it
    (Table 6.3 at a glance).  ours, thesis: {series: [value or None per label]}."""

    x = np.arange(len(labels))
    k = len(ours)
    w = 0.8 / (2 * k)
    fig, ax = plt.subplots(figsize=(max(7, 0.7 * len(labels) + 2), 4))
    for i, (name, vals) in enumerate(ours.items()):
        pos = x - 0.4 + w * (2 * i + 0.5)
        bars = ax.bar(pos, [np.nan if v is None else v for v in vals], w, label=name)
        th = thesis.get(name)
        if th is not None:
            ax.bar(
                pos + w,
                [np.nan if v is None else v for v in th],
                w,
                fill=False,
                edgecolor=bars.patches[0].get_facecolor(),
                hatch="//",
                label=f"{name} (thesis)",
            )
    ax.set_xticks(x)
    ax.set_xticklabels(labels, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.legend(fontsize=8)
    save_figure(fig, path)


def sync_figure(before, after, path, pattern: int | None = None, dims: int = 4) -> None:
    """The first ``dims`` aSpace coordinates of every performance before (linear resampling)
    and after synchronisation (thesis fig. 4.11).  before, after: (P,F,b); pattern: the
    index drawn in black."""

    dims = min(dims, before.shape[-1])
    fig, axes = plt.subplots(dims, 2, figsize=(9, 1.9 * dims + 0.6), sharex=True, squeeze=False)
    t = np.arange(before.shape[1])
    for col, (data, title) in enumerate(((before, "before (linear resampling)"), (after, "after synchronisation"))):
        for k in range(dims):
            ax = axes[k, col]
            for i, x in enumerate(data):
                main = i == pattern
                ax.plot(t, x[:, k], color="k" if main else None, lw=1.8 if main else 0.8, alpha=1.0 if main else 0.6)
            ax.set_ylabel(f"x{k + 1}")
        axes[0, col].set_title(title)
        axes[-1, col].set_xlabel("frame")
    save_figure(fig, path)
