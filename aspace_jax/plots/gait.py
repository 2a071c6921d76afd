"""The kinematics page of a clinical gait report: joint angles over the normalised gait
cycle, mean ± sd per side, with the gait events."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from aspace_jax.plots.figures import save_figure

#: the colours of the sides, as gait laboratories draw them (left red, right green)
SIDE_COLOURS = {"left": "tab:red", "right": "tab:green"}


def _events(ax, events: dict) -> None:
    """Each side's toe-off as a vertical line across the panel, the other foot's toe-off
    (▲) and heel strike (▼) as marks on the panel's lower edge."""
    low = ax.set_ylim(ax.get_ylim())[0]  # fixed first: the marks must not widen it
    for side, ev in events.items():
        colour = SIDE_COLOURS.get(side, "0.3")
        ax.axvline(ev["toe_off"], color=colour, lw=1.0, ls="--")
        ax.plot([ev["opposite_toe_off"]], [low], "^", color=colour, ms=6, clip_on=False)
        ax.plot([ev["opposite_heel_strike"]], [low], "v", color=colour, ms=6, clip_on=False)


def gait_figure(cycle, curves: dict, events: dict, path, title: str = "", notes=()) -> None:
    """Angle curves over the gait cycle, one panel per angle, both sides in each.

    cycle (P,): percent of the cycle (0-100); curves: {angle title: {side: (mean (P,),
    sd (P,))}} in degrees, sides 'left'/'right'; events: {side: {'toe_off',
    'opposite_toe_off', 'opposite_heel_strike'}} in percent of that side's cycle (toe-off
    drawn as a dashed line, the other foot's events as marks on the lower edge); notes:
    lines of text (the spatio-temporal parameters) in a panel of their own."""
    cycle = np.asarray(cycle, float)
    n = len(curves) + (1 if notes else 0)
    widths = [1.0] * len(curves) + ([0.75] if notes else [])
    fig, axes = plt.subplots(1, n, figsize=(4.2 * sum(widths), 3.8), squeeze=False, width_ratios=widths)
    for ax, (name, sides) in zip(axes[0], curves.items()):
        for side, (mean, sd) in sides.items():
            mean, sd = np.asarray(mean, float), np.asarray(sd, float)
            colour = SIDE_COLOURS.get(side, "0.3")
            ax.fill_between(cycle, mean - sd, mean + sd, color=colour, alpha=0.2, lw=0)
            ax.plot(cycle, mean, color=colour, lw=1.8, label=side)
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_xlim(cycle[0], cycle[-1])
        ax.set_xlabel("gait cycle (%)")
        ax.set_ylabel("degrees")
        ax.set_title(name)
        _events(ax, events)
        ax.legend(loc="upper left", fontsize=8)
    if notes:
        ax = axes[0][-1]
        ax.set_axis_off()
        ax.text(0.0, 1.0, "\n".join(notes), va="top", ha="left", family="monospace", fontsize=8)
    if title:
        fig.suptitle(title)
    save_figure(fig, path)
