"""The report of a walk's gait (aspace_jax.evaluation.gait_report): its JSON form, its
table and its figure carry the values `gait_parameters` computed."""

import json

import numpy as np

from aspace_jax.evaluation import gait_report
from aspace_jax.evaluation.gait_parameters import gait_parameters
from tests.helpers import PLANTED, planted_walk


def _gait():
    return gait_parameters(planted_walk()[0], PLANTED["fps"])


def test_as_dict_is_strict_json_of_the_values():
    g = _gait()
    d = json.loads(json.dumps(gait_report.as_dict(g), allow_nan=False))
    for name in ("speed", "cadence", "stride_length", "step_length", "step_width", "double_support_pct"):
        assert d[name] == getattr(g, name)
    # every event of the construction (planted_contacts): the right foot starts on the
    # floor (no heel strike at frame 0), the left is on it at the end (no last toe-off)
    assert d["left"]["heel_strikes"] == [20, 130, 240, 350] and d["left"]["toe_offs"] == [80, 190, 300]
    assert d["right"]["heel_strikes"] == [72, 182, 292] and d["right"]["toe_offs"] == [26, 136, 246, 356]
    assert d["left"]["strides"] == g.left.strides.tolist() and d["right"]["stance_pct"] == g.right.stance_pct
    np.testing.assert_array_equal(d["right"]["knee"]["mean"], g.right.knee.mean)
    np.testing.assert_array_equal(d["left"]["hip"]["sd"], g.left.hip.sd)
    assert len(d["left"]["hip"]["mean"]) == 101
    assert d["symmetry"] == g.symmetry and d["span"] == [20, 350] and d["fps"] == 100.0
    np.testing.assert_allclose(d["direction"], g.direction)


def test_rows_hold_each_foot_the_walk_and_the_symmetry():
    g = _gait()
    rows = {r[0]: r[1:] for r in gait_report.rows(g)}
    assert rows["speed (m/s)"] == ["", "", g.speed, ""]
    assert rows["step length (m)"] == [
        g.left.step_length,
        g.right.step_length,
        g.step_length,
        g.symmetry["step_length"],
    ]
    assert rows["stance (% of stride)"] == [g.left.stance_pct, g.right.stance_pct, "", g.symmetry["stance_pct"]]
    assert rows["strides"] == [3, 2, "", ""]
    notes = gait_report.notes(g)
    assert notes[0].split() == ["speed", f"{g.speed:.2f}", "m/s"] and "3 L" in notes[8] and "2 R" in notes[8]


def test_the_figure_gets_the_curves_and_events(monkeypatch, tmp_path):
    g = _gait()
    got = []
    monkeypatch.setattr(gait_report.plots_gait, "gait_figure", lambda *a, **k: got.append((a, k)))
    gait_report.gait_figure(g, tmp_path / "g.png", title="walk")
    (((cycle, curves, events, path), kw),) = got
    np.testing.assert_allclose(cycle, np.arange(101.0))
    assert list(curves) == ["hip flexion", "knee flexion"] and path == tmp_path / "g.png"
    np.testing.assert_array_equal(curves["knee flexion"]["right"][0], g.right.knee.mean)
    np.testing.assert_array_equal(curves["hip flexion"]["left"][1], g.left.hip.sd)
    assert events["left"] == {
        "toe_off": g.left.stance_pct,
        "opposite_toe_off": g.left.opposite_toe_off_pct,
        "opposite_heel_strike": g.left.opposite_heel_strike_pct,
    }
    assert kw["title"] == "walk" and kw["notes"] == gait_report.notes(g)
