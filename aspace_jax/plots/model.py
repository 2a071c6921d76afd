"""Figures of the action model and of gait identification (matplotlib, Agg backend):
mean performance ± 3σ (fig. 4.12), direction vectors (fig. 4.13), confusion matrices
(Tables 6.1, 6.2)."""

from __future__ import annotations

import numpy as np

from aspace_jax.plots.figures import plt, save_figure


def _mean_sigma_axes(axes, model, n_dims):
    mean = np.asarray(model.mean)
    sigma = np.asarray(model.sigma)
    t = np.arange(mean.shape[0])
    for j, ax in enumerate(axes[:n_dims]):
        ax.plot(t, mean[:, j], "r-", lw=1.5, label="Ψ̄")
        ax.plot(t, mean[:, j] + 3 * sigma[:, j], "k--", lw=0.8, label="±3σ")
        ax.plot(t, mean[:, j] - 3 * sigma[:, j], "k--", lw=0.8)
        ax.set_ylabel(f"dim {j + 1}")
    axes[n_dims - 1].set_xlabel("t (synchronised frame)")
    axes[0].legend(loc="upper right", fontsize=8)


def _directions_axes(ax, model, every: int, scale: float):
    mean = np.asarray(model.mean)
    v = np.asarray(model.direction)
    ax.plot(mean[:, 0], mean[:, 1], mean[:, 2], "r-", lw=1.5)
    k = np.arange(0, mean.shape[0], every)
    ax.quiver(
        mean[k, 0], mean[k, 1], mean[k, 2], v[k, 0], v[k, 1], v[k, 2], length=scale, normalize=False, color="k", lw=0.8
    )
    ax.set_xlabel("dim 1")
    ax.set_ylabel("dim 2")
    ax.set_zlabel("dim 3")


def directions(model, path, every: int = 5, title: str = "") -> None:
    """First 3 dimensions of Ψ̄ with the unit direction vectors v_t, rescaled (fig. 4.13)."""
    mean = np.asarray(model.mean)
    if mean.shape[1] < 3:
        raise ValueError(f"directions plot: needs b >= 3, the model has b={mean.shape[1]}")
    scale = 0.05 * float(np.ptp(mean[:, :3], axis=0).max() or 1.0)
    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    _directions_axes(ax, model, every, scale)
    if title:
        ax.set_title(title)
    save_figure(fig, path)


def model_summary(model, path, n_dims: int = 5, title: str = "") -> None:
    """Fig. 4.12 (left column) and fig. 4.13 (right) in one PNG."""
    b = int(np.asarray(model.mean).shape[1])
    n_dims = min(n_dims, b)
    fig = plt.figure(figsize=(12, 1.6 * n_dims + 0.8))
    gs = fig.add_gridspec(n_dims, 2)
    axes = [fig.add_subplot(gs[j, 0]) for j in range(n_dims)]
    for ax in axes[1:]:
        ax.sharex(axes[0])
    _mean_sigma_axes(axes, model, n_dims)
    axes[0].set_title("mean performance ±3σ (fig. 4.12)")
    if b >= 3:
        ax3 = fig.add_subplot(gs[:, 1], projection="3d")
        mean = np.asarray(model.mean)
        _directions_axes(ax3, model, 5, 0.05 * float(np.ptp(mean[:, :3], axis=0).max() or 1.0))
        ax3.set_title("direction vectors v_t (fig. 4.13)")
    if title:
        fig.suptitle(title)
    save_figure(fig, path)


def confusion_matrix(C, labels, path, title: str = "", ax=None) -> None:
    """Confusion matrix in percent, rows true class (Tables 6.1, 6.2)."""
    C = np.asarray(C, float)
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(1.0 + 0.6 * len(labels), 0.8 + 0.55 * len(labels)))
    ax.imshow(C, vmin=0, vmax=100, cmap="Blues")
    for i in range(C.shape[0]):
        for j in range(C.shape[1]):
            ax.text(
                j, i, f"{C[i, j]:.1f}", ha="center", va="center", fontsize=8, color="white" if C[i, j] > 60 else "black"
            )
    ax.set_xticks(range(len(labels)), labels)
    ax.set_yticks(range(len(labels)), labels)
    ax.set_xlabel("predicted subject")
    ax.set_ylabel("true subject")
    if title:
        ax.set_title(title)
    if own:
        save_figure(fig, path)


def gait_confusions(result, path) -> None:
    """Both gait-identification confusion matrices side by side."""
    labels = [f"S{s}" for s in result.subjects]
    n = len(labels)
    fig, axes = plt.subplots(1, 2, figsize=(2.0 + 1.2 * n, 1.2 + 0.6 * n))
    confusion_matrix(
        result.confusion_full, labels, None, f"full cycles ({result.full_cycle_accuracy:.1f} %)", ax=axes[0]
    )
    confusion_matrix(
        result.confusion_subseq, labels, None, f"d-subsequences ({result.subsequence_accuracy:.1f} %)", ax=axes[1]
    )
    save_figure(fig, path)
