"""Figures of action recognition (matplotlib, Agg backend): the tracker's action
posterior over time above its error per frame.  Each function takes plain arrays and a
PNG path."""

from __future__ import annotations

import numpy as np

from aspace_jax.plots.figures import plt, save_figure


def action_posterior_figure(
    frames, posterior, names, errors, path, title: str = "", truth: str | None = None, labels=None
) -> None:
    """The action posterior per frame as stacked areas (one colour per action, summing
    to 1) above the 3D joint error per frame (mean over runs, min-max band).

    frames: (T,) frame indices; posterior: (T,A) mean action posterior over runs, or
    (R,T,A) (averaged here); names: the A action names; errors: (R,T) or (T,) mm;
    truth: the true action (named in the legend), or None; labels: (T,) int, the
    recognised action per frame, drawn as a strip under the areas (default: the
    posterior's argmax).  Saved to ``path`` (PNG)."""
    frames = np.asarray(frames)
    post = np.asarray(posterior, float)
    if post.ndim == 3:
        post = post.mean(axis=0)
    err = np.atleast_2d(np.asarray(errors, float))
    names = [str(n) for n in names]
    if post.shape != (len(frames), len(names)) or err.shape[-1] != len(frames):
        raise ValueError(
            f"action_posterior_figure: expected posterior ({len(frames)}, {len(names)}) and errors "
            f"(R, {len(frames)}), got {post.shape} and {err.shape}"
        )
    labels = np.argmax(post, axis=1) if labels is None else np.asarray(labels, int)
    colours = [plt.get_cmap("tab10")(i % 10) for i in range(len(names))]
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(11, 6), sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    ax.stackplot(
        frames, post.T, labels=[f"{n} (true action)" if n == truth else n for n in names], colors=colours, alpha=0.8
    )
    # the recognised label: a thin strip below the areas
    for k in range(len(names)):
        on = np.ma.masked_where(labels != k, np.full(len(frames), -0.06))
        ax.plot(frames, on, color=colours[k], lw=5, solid_capstyle="butt")
    ax.set_ylim(-0.1, 1.0)
    ax.set_ylabel("action posterior (strip: label)")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize="small")
    if err.shape[0] > 1:
        ax2.fill_between(frames, err.min(0), err.max(0), color="tab:blue", alpha=0.2, label="min-max over runs")
    ax2.plot(frames, err.mean(0), color="tab:blue", label=f"mean over {err.shape[0]} runs")
    ax2.set_xlabel("frame")
    ax2.set_ylabel("3D joint error (mm)")
    ax2.legend(loc="upper right", fontsize="small")
    save_figure(fig, path)
