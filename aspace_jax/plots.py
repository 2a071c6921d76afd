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
