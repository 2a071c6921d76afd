"""Figures (matplotlib, Agg backend).  Each function takes plain results and a PNG path."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def _save(fig, path) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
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
    _save(fig, path)


_BONES = [(1, 2), (0, 3), (5, 8), (3, 4), (1, 11), (2, 13), (11, 12), (13, 14), (5, 6), (8, 9), (6, 7), (9, 10)]


def _stick(ax, J, color, lw=1.5, label=None, axes=(0, 1)):
    a, b = axes
    for i, (s, e) in enumerate(_BONES):
        ax.plot([J[s, a], J[e, a]], [J[s, b], J[e, b]], color=color, lw=lw, label=label if i == 0 else None)


def tracking_figure(res, gt, path, title: str = "", n_figures: int = 8) -> None:
    """Error per frame over runs (figs. 6.6/6.7) above a strip of estimated (run 0) vs
    true stick figures seen from the side.  res: a TrackResult; gt: (T,15,3)."""
    import numpy as np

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
    _save(fig, path)
