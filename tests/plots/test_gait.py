"""The gait report figure (aspace_jax.plots.gait): what it draws is what it is given."""

import matplotlib.image
import numpy as np

from aspace_jax.plots import gait as plots_gait

CYCLE = np.linspace(0.0, 100.0, 101)


def _inputs():
    x = np.radians(3.6 * CYCLE)
    curves = {
        "hip flexion": {"left": (20 * np.cos(x), 2 + 0 * x), "right": (18 * np.cos(x), 3 + 0 * x)},
        "knee flexion": {"left": (30 + 30 * np.sin(x), 4 + 0 * x), "right": (28 + 30 * np.sin(x), 5 + 0 * x)},
    }
    events = {
        "left": {"toe_off": 61.0, "opposite_toe_off": 11.0, "opposite_heel_strike": 49.0},
        "right": {"toe_off": 63.0, "opposite_toe_off": 13.0, "opposite_heel_strike": 51.0},
    }
    return curves, events


def test_the_figure_draws_the_curves_bands_and_events(monkeypatch, tmp_path):
    curves, events = _inputs()
    figs = []
    monkeypatch.setattr(plots_gait, "save_figure", lambda fig, path: figs.append((fig, path)))
    plots_gait.gait_figure(CYCLE, curves, events, tmp_path / "g.png", title="t", notes=["speed 1.00 m/s"])
    ((fig, path),) = figs
    assert path == tmp_path / "g.png"
    hip, knee, notes = fig.axes
    for ax, (name, sides) in zip((hip, knee), curves.items()):
        assert ax.get_title() == name
        lines = {ln.get_label(): ln for ln in ax.get_lines()}
        for side, (mean, _sd) in sides.items():
            np.testing.assert_allclose(lines[side].get_ydata(), mean)
            np.testing.assert_allclose(lines[side].get_xdata(), CYCLE)
        # the ±sd bands: each band's outline spans mean − sd .. mean + sd
        bands = [c.get_paths()[0].vertices for c in ax.collections]
        for band, (mean, sd) in zip(bands, sides.values()):
            np.testing.assert_allclose([band[:, 1].min(), band[:, 1].max()], [(mean - sd).min(), (mean + sd).max()])
        # toe-off: a vertical line per side; the other foot's events: marks at the bottom edge
        vertical = sorted(
            ln.get_xdata()[0] for ln in ax.get_lines() if len(set(ln.get_xdata())) == 1 and len(ln.get_xdata()) == 2
        )
        assert vertical == [61.0, 63.0]
        marks = sorted(ln.get_xdata()[0] for ln in ax.get_lines() if ln.get_marker() in ("^", "v"))
        assert marks == [11.0, 13.0, 49.0, 51.0]
        low = ax.get_ylim()[0]
        assert all(ln.get_ydata()[0] == low for ln in ax.get_lines() if ln.get_marker() in ("^", "v"))
    assert [t.get_text() for t in notes.texts] == ["speed 1.00 m/s"]
    assert fig._suptitle.get_text() == "t"


def test_the_figure_is_written(tmp_path):
    curves, events = _inputs()
    plots_gait.gait_figure(CYCLE, curves, events, tmp_path / "g.png")
    image = matplotlib.image.imread(tmp_path / "g.png")
    assert image.ndim == 3 and image.shape[1] > image.shape[0] > 100
