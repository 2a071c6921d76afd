"""The report of a walk's gait parameters (`gait_parameters.gait_parameters`): its
JSON form (`as_dict`), its lines of text (`rows`, `notes`) and its figure
(`gait_figure`)."""

from __future__ import annotations

import numpy as np

from aspace_jax.evaluation.gait_parameters import CYCLE_POINTS, SIDES, GaitParameters, runs
from aspace_jax.plots import gait as plots_gait

#: the values of the walk in `as_dict` and `notes`, with their units
WALK_VALUES = (
    ("speed", "m/s"),
    ("cadence", "steps/min"),
    ("stride_length", "m"),
    ("step_length", "m"),
    ("step_width", "m"),
    ("stride_time", "s"),
    ("step_time", "s"),
    ("double_support_pct", "%"),
)
#: the values of each foot in `as_dict`
SIDE_VALUES = (
    "stride_length",
    "step_length",
    "step_width",
    "stride_time",
    "step_time",
    "stance_pct",
    "swing_pct",
    "double_support_pct",
    "opposite_toe_off_pct",
    "opposite_heel_strike_pct",
    "knee_peak_swing",
)


def as_dict(g: GaitParameters) -> dict:
    """The JSON form of `GaitParameters`: the walk's values and each foot's under the
    field names of `GaitParameters` and `SideGait`, with each foot's heel_strikes and
    toe_offs (every event found, frames), its strides (lists of 5 frames), its hip and
    knee curves as {mean, sd} lists of 101 degrees; symmetry, direction, span, fps."""
    out = {name: getattr(g, name) for name, _unit in WALK_VALUES}
    T = g.contact.shape[0]
    for s, side in enumerate(SIDES):
        sg = getattr(g, side)
        a, b = runs(g.contact[:, s])
        out[side] = {name: getattr(sg, name) for name in SIDE_VALUES}
        out[side].update(
            heel_strikes=[int(f) for f in a if f > 0],
            toe_offs=[int(f) for f in b if f < T],
            strides=sg.strides.tolist(),
            hip={"mean": sg.hip.mean.tolist(), "sd": sg.hip.sd.tolist()},
            knee={"mean": sg.knee.mean.tolist(), "sd": sg.knee.sd.tolist()},
        )
    out.update(
        symmetry=dict(g.symmetry), direction=g.direction.tolist(), span=[int(f) for f in g.span], fps=float(g.fps)
    )
    return out


def notes(g: GaitParameters) -> list[str]:
    """The walk's values as lines of text, "name  value unit", and the strides per foot."""
    lines = [
        f"{name.replace('_pct', '').replace('_', ' '):<15}{getattr(g, name):8.2f} {unit}" for name, unit in WALK_VALUES
    ]
    lines.append(f"strides        {len(g.left.strides):4d} L {len(g.right.strides):4d} R")
    lines += [f"SI {q.replace('_pct', ''):<12}{v:8.1f} %" for q, v in g.symmetry.items()]
    return lines


def gait_figure(g: GaitParameters, path, title: str = "") -> None:
    """The hip and knee flexion of both feet over the gait cycle, mean ± sd, with the
    events and `notes` (`plots.gait.gait_figure`), saved to ``path``."""
    cycle = np.linspace(0.0, 100.0, CYCLE_POINTS)
    curves = {
        f"{angle} flexion": {
            side: (getattr(getattr(g, side), angle).mean, getattr(getattr(g, side), angle).sd) for side in SIDES
        }
        for angle in ("hip", "knee")
    }
    events = {
        side: {
            "toe_off": getattr(g, side).stance_pct,
            "opposite_toe_off": getattr(g, side).opposite_toe_off_pct,
            "opposite_heel_strike": getattr(g, side).opposite_heel_strike_pct,
        }
        for side in SIDES
    }
    plots_gait.gait_figure(cycle, curves, events, path, title=title, notes=notes(g))


#: the rows of `rows`: (label, GaitParameters field or None, SideGait field or None, symmetry key or None)
TABLE = (
    ("speed (m/s)", "speed", None, None),
    ("cadence (steps/min)", "cadence", None, None),
    ("stride length (m)", "stride_length", "stride_length", None),
    ("step length (m)", "step_length", "step_length", "step_length"),
    ("step width (m)", "step_width", "step_width", None),
    ("stride time (s)", "stride_time", "stride_time", None),
    ("step time (s)", "step_time", "step_time", "step_time"),
    ("stance (% of stride)", None, "stance_pct", "stance_pct"),
    ("swing (% of stride)", None, "swing_pct", "swing_pct"),
    ("double support (%)", "double_support_pct", "double_support_pct", None),
    ("knee peak in swing (deg)", None, "knee_peak_swing", "knee_peak_swing"),
    ("strides", None, "strides", None),
)


def rows(g: GaitParameters) -> list[list]:
    """The table of a walk's gait: one row per quantity of `TABLE`, [label, left, right,
    walk, SI %], "" where a column does not apply."""
    out = []
    for label, walk, side, si in TABLE:
        if side == "strides":
            per_side = [len(g.left.strides), len(g.right.strides)]
        else:
            per_side = [getattr(sg, side) if side else "" for sg in (g.left, g.right)]
        out.append([label] + per_side + [getattr(g, walk) if walk else "", g.symmetry[si] if si else ""])
    return out
