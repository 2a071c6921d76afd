"""Marker data: the TRC reader (strict, malformed input named by file and line), C3D
through the c3d package, marker sets, joint centres from markers (midpoints, the
Harrington 2007 hip regression, cluster offsets calibrated on a static trial), the
OpenSim walk of the data folder and synthetic markers on CMU skeletons."""

import json
import re
import warnings

import numpy as np
import pytest

from aspace_jax import cli
from aspace_jax.core import body
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.io import mocap
from aspace_jax.io.mocap import asf_amc, marker_joints, marker_set, markers
from tests.helpers import walker_joints

# ---------------------------------------------------------------- helpers


def write_trc(path, names, pos_mm, rate=100.0, units="mm", first_frame=1):
    """A TRC file as OpenSim writes it (tabs; a NaN coordinate triple -> three empty cells)."""
    T, M, _ = pos_mm.shape
    out = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{rate:g}\t{rate:g}\t{T}\t{M}\t{units}\t{rate:g}\t{first_frame}\t{T}",
        "Frame#\tTime\t" + "\t".join(f"{n}\t\t" for n in names),
        "\t\t" + "\t".join(f"X{k + 1}\tY{k + 1}\tZ{k + 1}" for k in range(M)),
        "",
    ]
    for t in range(T):
        cells = [str(first_frame + t), f"{t / rate:.5f}"]
        for m in range(M):
            p = pos_mm[t, m]
            cells += ["", "", ""] if np.isnan(p).any() else [f"{v:.6f}" for v in p]
        out.append("\t".join(cells))
    path.write_text("\n".join(out) + "\n")
    return path


@pytest.fixture(scope="module")
def walker():
    """A synthetic walker (Y up), 3 s at 100 Hz: joints (T,15,3) m."""
    return walker_joints(11, 3.0, 100)


MEASURED = [j for j in body.JOINTS if j not in ("pelvis", "neck")]


def pair_markers(joints, skip=()):
    """Two markers 5 cm either side of each measured joint (along X): names, (T,M,3) m."""
    names, pos = [], []
    for j in MEASURED:
        if j in skip:
            continue
        for s, tag in ((1, "a"), (-1, "b")):
            names.append(f"{j}.{tag}")
            pos.append(joints[:, body.JOINT_INDEX[j]] + s * np.array([0.05, 0.0, 0.0]))
    return names, np.stack(pos, axis=1)


def pair_markerset():
    return {
        "name": "pairs",
        "detect": ["l_hip.a"],
        "joints": {j: [{"midpoint": [f"{j}.a", f"{j}.b"]}] for j in MEASURED},
    }


# ---------------------------------------------------------------- TRC reader


def test_trc_reads_back_positions_in_metres(tmp_path):
    rng = np.random.default_rng(0)
    pos = rng.uniform(-2000, 2000, size=(6, 4, 3)).round(6)
    pos[2, 1] = np.nan  # a missing marker: three empty cells
    pos[5, 3] = np.nan
    p = write_trc(tmp_path / "a.trc", ["A", "B", "C.x y", "D"], pos, rate=120.0)
    m = mocap.load_markers(p)
    assert m.names == ("A", "B", "C.x y", "D") and m.rate == 120.0 and m.units == "mm" and m.source == str(p)
    np.testing.assert_allclose(m.positions, pos / 1000.0, atol=1e-12, equal_nan=True)
    assert np.isnan(m.positions[2, 1]).all() and np.isfinite(m.positions[2, 0]).all()


@pytest.mark.parametrize("units, factor", [("m", 1.0), ("cm", 0.01), ("mm", 0.001), ("in", 0.0254)])
def test_trc_units(tmp_path, units, factor):
    pos = np.arange(2 * 3 * 3, dtype=float).reshape(2, 3, 3) + 1.0
    m = mocap.load_markers(write_trc(tmp_path / "u.trc", ["A", "B", "C"], pos, units=units))
    np.testing.assert_allclose(m.positions, pos * factor, rtol=1e-12)


def test_trc_space_separated_and_crlf(tmp_path):
    pos = np.arange(2 * 2 * 3, dtype=float).reshape(2, 2, 3) + 0.5
    p = write_trc(tmp_path / "s.trc", ["A", "B"], pos)
    lines = p.read_text().split("\n")
    lines[6:8] = [" ".join(l.split("\t")) for l in lines[6:8]]  # data rows with spaces, no empty cells
    p.write_bytes("\r\n".join(lines).encode())
    np.testing.assert_allclose(mocap.load_markers(p).positions, pos / 1000, rtol=1e-12)


def _small(tmp_path):
    """A valid 4-frame, 3-marker TRC: (path, its lines)."""
    pos = np.arange(4 * 3 * 3, dtype=float).reshape(4, 3, 3) + 10.0
    p = write_trc(tmp_path / "bad.trc", ["A", "B", "C"], pos)
    return p, p.read_text().split("\n")


def _cells(line):
    return line.split("\t")


def _edit_cell(lines, row, col, value):
    """lines with data row ``row`` (0-based) cell ``col`` replaced; -> (lines, line number)."""
    i = 6 + row
    c = _cells(lines[i])
    c[col] = value
    lines = list(lines)
    lines[i] = "\t".join(c)
    return lines, i + 1


MALFORMED = {
    "no_frames": lambda L: (L[:6], 6, r"frames: no frame lines \(the header's NumFrames says 4\)"),
    "cut_mid_line": lambda L: (
        L[:9] + [L[9][: len(L[9]) // 2]],
        10,
        r"frame values: expected 11 cells .* got \d+ \(file truncated mid-line\)",
    ),
    "extra_column": lambda L: (
        L[:8] + [L[8] + "\t3.0"] + L[9:],
        9,
        r"frame values: expected 11 cells \(Frame#, Time "
        r"and X/Y/Z of 3 markers\), got 12",
    ),
    "missing_column": lambda L: (
        L[:7] + ["\t".join(_cells(L[7])[:-1])] + L[8:],
        8,
        "frame values: expected 11 cells .* got 10",
    ),
    "non_numeric": lambda L: _edit_cell(L, 1, 6, "1O.5") + (r"marker B Y: non-numeric value '1O.5'",),
    "nan": lambda L: (
        _edit_cell(L, 2, 2, "NaN")
        + (
            r"marker A X: non-finite value 'NaN' \(a missing marker is three "
            r"empty cells\)",
        )
    ),
    "inf": lambda L: _edit_cell(L, 0, 10, "inf") + (r"marker C Z: non-finite value 'inf'",),
    "absurd": lambda L: _edit_cell(L, 3, 3, "1e300") + (r"marker A Y: absurd value '1e300'",),
    "partly_empty": lambda L: _edit_cell(L, 1, 8, "") + (r"marker C: 1 of its 3 coordinates empty",),
    "frame_number": lambda L: _edit_cell(L, 2, 0, "7") + (r"Frame#: expected 3, got 7",),
    "time": lambda L: _edit_cell(L, 2, 1, "0.5") + (r"Time: 0.5 s is not frame 2 at DataRate 100",),
    "bad_frame_number": lambda L: _edit_cell(L, 0, 0, "1.5") + (r"Frame#: expected an integer, got '1.5'",),
    "not_trc": lambda L: (["Hello"] + L[1:], 1, r"PathFileType: expected a TRC file"),
    "header_count": lambda L: (
        L[:2] + ["100\t100\t4\t3\tmm\t100\t1"] + L[3:],
        3,
        r"header values: line 2 names 8 fields .* line 3 gives 7 values",
    ),
    "no_units": lambda L: ([L[0], L[1].replace("Units", "Unit"), L[2]] + L[3:], 2, r"header fields: Units missing"),
    "bad_units": lambda L: ([L[0], L[1], L[2].replace("mm", "furlong")] + L[3:], 3, r"units: unknown unit 'furlong'"),
    "marker_count": lambda L: (
        [L[0], L[1], L[2].replace("\t3\tmm", "\t4\tmm")] + L[3:],
        4,
        r"marker names: header NumMarkers \(line 3\) says 4, line 4 names 3",
    ),
    "bad_rate": lambda L: ([L[0], L[1], "x" + L[2]] + L[3:], 3, r"DataRate: expected a number, got 'x100'"),
    "labels": lambda L: (L[:4] + ["\t\tX1\tY1\tZ1"] + L[5:], 5, r"coordinate labels: expected 9"),
    "blank_inside": lambda L: (L[:8] + [""] + L[8:], 9, r"frames: blank line inside the data"),
    "header_only": lambda L: (L[:3], 3, r"TRC header: expected 5 header lines .* \(file truncated\?\)"),
}


@pytest.mark.parametrize("lines_kept,said", [(-2, "3 frame lines: reading the 3 (file truncated?)"), (None, "")])
def test_trc_frame_lines_other_than_the_header_says_are_read_with_a_warning(tmp_path, lines_kept, said):
    """A header whose NumFrames disagrees with the frame lines (fewer: the last line
    dropped; more: the header says one frame less): the lines are read, with a warning
    naming the file, the last line and both counts."""
    p, lines = _small(tmp_path)
    whole = mocap.load_markers(p).positions
    if lines_kept is None:  # the header says one frame less than the file holds
        head = lines[2].split("\t")
        head[2] = str(int(head[2]) - 1)
        new, n, said = lines[:2] + ["\t".join(head)] + lines[3:], len(whole), f"says {len(whole) - 1} but"
    else:
        new, n = lines[:lines_kept], len(whole) - 1
    p.write_text("\n".join(new))
    with pytest.warns(UserWarning, match=re.escape(str(p)) + r":\d+: header NumFrames \(line 3\) ") as rec:
        got = mocap.load_markers(p).positions
    assert said in str(rec[0].message)
    np.testing.assert_array_equal(got, whole[:n])


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_trc_malformed_names_file_and_line(tmp_path, case):
    p, lines = _small(tmp_path)
    new, line, msg = MALFORMED[case](lines)
    text = "\n".join(new)
    p.write_text(text)
    with pytest.raises(ValueError, match=re.escape(f"{p}:{line}: ") + msg):
        mocap.load_markers(p)
    with pytest.raises(ValueError, match=re.escape(f"{p}:{line}: ")):
        mocap.load(p, markerset=pair_markerset())


# ---------------------------------------------------------------- joints from markers


def test_midpoints_through_trc(tmp_path, walker):
    """Lateral/medial pairs around every joint give the joints back (to the TRC's 1e-9 m
    printing) and the performance frame as for the other motion files."""
    names, pos = pair_markers(walker)
    p = write_trc(tmp_path / "walk.trc", names, pos * 1000)
    pr = mocap.probe(p, markerset=pair_markerset())
    assert pr.format == "trc" and pr.markerset == "pairs" and pr.missing == () and pr.up == "y"
    assert pr.motion.fps == 100.0
    np.testing.assert_allclose(pr.motion.joints, walker, atol=1e-8, rtol=0)
    np.testing.assert_allclose(
        mocap.load(p, markerset=pair_markerset()).joints, mocap.to_performance_frame(walker), atol=1e-8, rtol=0
    )
    assert len(mocap.cycles(mocap.load(p, markerset=pair_markerset()))) >= 1


def test_missing_joints_are_nan_not_guessed(tmp_path, walker):
    names, pos = pair_markers(walker, skip=("head", "l_wrist"))
    pos[10:20, names.index("r_knee.a")] = np.nan  # a marker hidden for 10 frames
    p = write_trc(tmp_path / "walk.trc", names, pos * 1000)
    pr = mocap.probe(p, markerset=pair_markerset())
    assert pr.missing == ("head", "l_wrist")
    assert "missing" in pr.methods["head"] and "head.a" in pr.methods["head"]
    J = pr.motion.joints
    assert np.isnan(J[:, [body.HEAD, body.L_WRIST]]).all()
    assert np.isnan(J[10:20, body.R_KNEE]).all() and np.isfinite(J[:10, body.R_KNEE]).all()
    np.testing.assert_allclose(J[:, body.R_WRIST], walker[:, body.R_WRIST], atol=1e-8)
    # the performance frame and the cycles still work around the holes
    perf = mocap.load(p, markerset=pair_markerset()).joints
    assert np.isnan(perf[:, body.HEAD]).all() and np.isfinite(perf[:, body.PELVIS]).all()
    r = marker_joints.solve_joints(mocap.load_markers(p), pair_markerset())
    assert r.coverage["r_knee"] == pytest.approx(1 - 10 / len(walker)) and r.coverage["head"] == 0.0


def test_first_frames_without_hips(tmp_path, walker):
    """A trial whose hip markers appear late: the performance frame starts at the first
    frame with both hips (NaN before), the rest as for the full trial."""
    names, pos = pair_markers(walker)
    pos[:5, names.index("l_hip.a")] = np.nan
    p = write_trc(tmp_path / "late.trc", names, pos * 1000)
    perf = mocap.load(p, markerset=pair_markerset()).joints
    assert np.isnan(perf[:5, body.L_HIP]).all()
    np.testing.assert_allclose(perf[5, body.PELVIS], 0.0, atol=1e-12)
    ref = mocap.to_performance_frame(walker[5:])
    np.testing.assert_allclose(perf[5:], ref, atol=1e-8)


def test_z_up_lab_is_turned(tmp_path, walker):
    names, pos = pair_markers(walker)
    zup = pos @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]).T  # (x, y, z) -> (x, -z, y): Y up becomes Z up
    p = write_trc(tmp_path / "z.trc", names, zup * 1000)
    pr = mocap.probe(p, markerset=pair_markerset())
    assert (pr.up, pr.up_inferred) == ("z", True)
    np.testing.assert_allclose(pr.motion.joints, walker, atol=1e-8)
    assert mocap.probe(p, markerset=pair_markerset(), up="z").up_inferred is False


def _rotations(n, rng):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def test_cluster_calibration_exact_on_rigid_motion():
    """A rigid cluster moved by random rotations carries the statically calibrated point
    exactly; a hidden cluster marker leaves the fit to the others."""
    rng = np.random.default_rng(4)
    local = rng.normal(scale=0.08, size=(4, 3))  # cluster shape, body frame
    joint_local = np.array([0.02, -0.30, 0.01])
    names = ["c1", "c2", "c3", "c4", "lat", "med"]

    def trial(R, t, with_pair):
        P = np.einsum("tij,kj->tki", R, local) + t[:, None]
        pts = [P]
        if with_pair:
            for s in (1, -1):
                pts.append((np.einsum("tij,j->ti", R, joint_local + s * np.array([0.05, 0, 0])) + t)[:, None])
        return np.concatenate(pts, axis=1)

    Rs, ts = _rotations(30, rng), rng.normal(size=(30, 3))
    static = markers.Markers(trial(Rs, ts, True), tuple(names), 100.0, "m", "static.trc")
    R, t = _rotations(50, rng), rng.normal(size=(50, 3))
    dyn_pos = trial(R, t, False)
    dyn_pos[7, 2] = np.nan
    dyn = markers.Markers(dyn_pos, tuple(names[:4]), 100.0, "m", "walk.trc")
    ms = {
        "name": "one",
        "segments": {"seg": ["c1", "c2", "c3", "c4"]},
        "joints": {
            "l_knee": [{"midpoint": ["lat", "med"]}, {"cluster": "seg", "static": {"midpoint": ["lat", "med"]}}],
            "l_hip": [{"marker": "c1"}],
            "r_hip": [{"marker": "c2"}],
        },
    }
    res = marker_joints.solve_joints(dyn, ms, static, up="y")
    expect = np.einsum("tij,j->ti", R, joint_local) + t
    np.testing.assert_allclose(res.joints[:, body.L_KNEE], expect, atol=1e-9)
    assert res.methods["l_knee"].startswith("cluster seg")
    with pytest.raises(
        ValueError,
        match=r"walk\.trc: l_knee: found by cluster seg calibrated on a static trial.*"
        r"static=FILE",
    ):
        marker_joints.solve_joints(dyn, ms, None)
    lacking = static._replace(positions=static.positions[:, :5], names=tuple(names[:5]))
    with pytest.raises(ValueError, match=r"static\.trc: static trial lacks marker\(s\) med needed to calibrate l_knee"):
        marker_joints.solve_joints(dyn, ms, lacking)


def _pelvis_frame(ar, al, back):
    """ISB pelvis axes (rows x anterior, y up, z right) and origin (mid-ASIS), written
    out here independently of the library."""
    o = (ar + al) / 2
    z = (ar - al) / np.linalg.norm(ar - al)
    a = o - back
    x = a - a.dot(z) * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z]), o


def test_harrington_regression_by_hand():
    """Harrington 2007 and Bell 1990 on a pelvis with known widths, against the
    published equations evaluated here (mm)."""
    ar, al = np.array([0.5, 1.0, 0.13]), np.array([0.5, 1.0, -0.12])
    pr, pl = np.array([0.34, 1.05, 0.05]), np.array([0.34, 1.05, -0.05])
    back = (pr + pl) / 2
    ax, o = _pelvis_frame(ar, al, back)
    PW, PD = 1000 * np.linalg.norm(ar - al), 1000 * np.linalg.norm((ar + al) / 2 - back)
    names = ("RASI", "LASI", "RPSI", "LPSI")
    mk = markers.Markers(np.stack([ar, al, pr, pl])[None], names, 100.0, "m", "p.trc")
    for model, coef in (
        ("harrington2007", lambda s: (-0.24 * PD - 9.9, -0.30 * PW - 10.9, s * (0.33 * PW + 7.3))),
        ("bell1990", lambda s: (-0.19 * PW, -0.30 * PW, s * 0.36 * PW)),
    ):
        ms = {
            "joints": {
                j: [{"regression": model, "asis": ["RASI", "LASI"], "psis": ["RPSI", "LPSI"]}]
                for j in ("l_hip", "r_hip")
            }
        }
        J = marker_joints.solve_joints(mk, ms, up="y").joints[0]
        for joint, s in (("r_hip", 1), ("l_hip", -1)):
            expect = o + np.array(coef(s)) @ ax / 1000
            np.testing.assert_allclose(J[body.JOINT_INDEX[joint]], expect, atol=1e-12)


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda t: t | {"colour": "red"}, r"unknown key\(s\) colour"),
        (lambda t: t | {"joints": {"pelvis": [{"marker": "A"}]}}, r"joints\.pelvis: the pelvis is the midpoint"),
        (lambda t: t | {"joints": {"l_ankle": [{"marker": "A"}]}}, r"joints\.l_ankle: not a joint"),
        (lambda t: t | {"joints": {"l_knee": [{"marker": "A", "mean": ["B"]}]}}, r"expected exactly one of"),
        (
            lambda t: t | {"joints": {"l_knee": [{"markr": "A"}]}},
            r"joints\.l_knee\[0\]: expected exactly one of .*, got none \(unknown key\(s\) markr\)",
        ),
        (
            lambda t: t | {"joints": {"l_knee": [{"regression": "harrington2007", "asis": ["A", "B"], "sacrum": "S"}]}},
            r"regression: the regressions give hip joint centres, not l_knee",
        ),
        (
            lambda t: t | {"joints": {"l_hip": [{"regression": "davis1990", "asis": ["A", "B"], "sacrum": "S"}]}},
            r"regression: unknown 'davis1990'",
        ),
        (
            lambda t: t | {"joints": {"l_knee": [{"chord": "K", "wand": "T", "proximal": "r_knee", "width": "KW"}]}},
            r"proximal: expected a joint found before l_knee \(l_hip, .*\), got 'r_knee'",
        ),
        (
            lambda t: t | {"joints": {"l_knee": [{"chord": "K", "wand": "T", "proximal": "l_hip"}]}},
            r"width: expected the name of a subject parameter, got None",
        ),
        (
            lambda t: t | {"joints": {"l_knee": [{"plugin_gait": "shoulder"}]}},
            r"plugin_gait: gives the shoulders, elbows and wrists, not l_knee",
        ),
        (
            lambda t: t | {"joints": {"l_elbow": [{"plugin_gait": "wrist"}]}},
            r'plugin_gait: on joints.l_elbow it is "elbow", got \'wrist\'',
        ),
        (
            lambda t: t | {"joints": {"l_knee": [{"chord": "K", "wand": "T", "proximal": "pelvis", "width": "W"}]}},
            r"proximal: expected a joint found before l_knee \(l_hip, r_hip, head, .*\), got 'pelvis'",
        ),
        (
            lambda t: (
                t
                | {
                    "segments": {"s": ["A", "B", "C"]},
                    "joints": {
                        "l_knee": [
                            {
                                "cluster": "s",
                                "static": {"chord": "K", "wand": "T", "proximal": "l_hip", "width": "W"},
                            }
                        ]
                    },
                }
            ),
            r"joints\.l_knee\[0\]\.static: a static way cannot be a chord",
        ),
        (
            lambda t: t | {"joints": {"l_knee": [{"chord": "K", "wand": "T", "proximal": "l_hip", "widht": "W"}]}},
            r"unknown key\(s\) widht for a chord way",
        ),
        (
            lambda t: t | {"joints": {"l_knee": [{"cluster": "thigh", "static": {"marker": "A"}}]}},
            r"cluster: unknown segment 'thigh'",
        ),
        (lambda t: t | {"segments": {"s": ["A", "B"]}}, r"segments\.s: expected a list of at least 3 marker names"),
        (lambda t: t | {"joints": {"l_knee": [{"midpoint": ["A"]}]}}, r"midpoint: expected a list of 2 marker names"),
        (
            lambda t: t | {"segments": {"s": {"markers": ["A"], "words": ["th"], "side": "left"}}},
            r"segments\.s: expected \{markers = \[\.\.\.\], words = \[\.\.\.\], side = \"L\" or \"R\"\}",
        ),
        (
            lambda t: t | {"segments": {"s": {"words": ["th.1"], "side": "L"}}},
            r"segments\.s: words must be letters and digits",
        ),
        (
            lambda t: (
                t | {"joints": {"l_knee": [{"lateral": "K", "along": ["K", "A"], "across": ["R", "L"], "ratio": 1.5}]}}
            ),
            r"ratio: expected a number between 0 and 1, got 1\.5",
        ),
        (
            lambda t: (
                t | {"joints": {"head": [{"lateral": "K", "along": ["K", "A"], "across": ["R", "L"], "ratio": 0.3}]}}
            ),
            r"lateral: gives a joint of one side, not head",
        ),
        (
            lambda t: (
                t
                | {
                    "joints": {
                        "l_knee": [
                            {"chord": "K", "wand": "T", "proximal": "l_hip", "width": "W", "estimate": {"along": ["K"]}}
                        ]
                    }
                }
            ),
            r"estimate: expected \{along = \[a, b\], ratio = r\}",
        ),
    ],
)
def test_markerset_errors(tmp_path, edit, match):
    p = tmp_path / "set.toml"
    table = edit({"name": "x"})

    def toml(v):  # the table as TOML, inline tables for the ways
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(toml(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{json.dumps(k)} = {toml(x)}" for k, x in v.items()) + "}"
        return str(v)

    p.write_text("".join(f"{json.dumps(k)} = {toml(v)}\n" for k, v in table.items()))
    with pytest.raises(ValueError, match=re.escape(str(p)) + ": (joints\\.[a-z_]+\\[0\\]: )?" + match):
        marker_set.load_markerset(p)


def test_unknown_marker_set_lists_markers(tmp_path, walker):
    names, pos = pair_markers(walker)
    p = write_trc(tmp_path / "w.trc", names, pos * 1000)
    with pytest.raises(
        ValueError,
        match=re.escape(str(p)) + r": no shipped marker set \(.*rajagopal2016.*\) matches; "
        r"the nearest, .*, lacks .*Markers in the file: l_hip\.a, l_hip\.b",
    ):
        mocap.load(p)


def test_shipped_markersets_parse():
    sets = marker_set.shipped_markersets()
    assert {"rajagopal2016", "plugin_gait"} <= set(sets)
    for name in sets:
        ms = marker_set.load_markerset(name)
        assert ms.name == name and ms.detect and ms.citation


# ---------------------------------------------------------------- C3D


def _write_c3d(path, names, pos_mm, rate=100.0, nan_at=None):
    c3d = pytest.importorskip("c3d")
    w = c3d.Writer(point_rate=rate)
    frames = []
    for t in range(pos_mm.shape[0]):
        p = np.zeros((len(names), 5), np.float32)
        ok = np.isfinite(pos_mm[t]).all(axis=1)
        p[ok, :3] = pos_mm[t, ok]
        p[~ok, 3] = -1.0  # C3D flags a missing point by a negative residual
        if nan_at is not None and t == nan_at[0]:
            p[nan_at[1], 0] = np.nan
        frames.append((p, np.zeros((0, 0), np.float32)))
    w.add_frames(frames)
    w.set_point_labels(list(names))
    with open(path, "wb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the package warns that there is no analog data
        w.write(fh)
    return path


def test_c3d_same_as_trc(tmp_path, walker):
    names, pos = pair_markers(walker[:60])
    pos[3, 2] = np.nan
    c = _write_c3d(tmp_path / "w.c3d", names, pos * 1000)
    t = write_trc(tmp_path / "w.trc", names, pos * 1000)
    mc, mt = mocap.load_markers(c), mocap.load_markers(t)
    assert mc.names == mt.names and mc.rate == 100.0 and mc.units == "mm"
    np.testing.assert_allclose(mc.positions, mt.positions, atol=1e-6, equal_nan=True)  # float32 in the C3D
    assert np.isnan(mc.positions[3, 2]).all()
    pc = mocap.probe(c, markerset=pair_markerset())
    assert pc.format == "c3d" and pc.missing == ()
    np.testing.assert_allclose(
        pc.motion.joints, mocap.load_world(t, markerset=pair_markerset()).joints, atol=1e-6, equal_nan=True
    )


def test_c3d_label_written_twice_keeps_its_copy_with_data(tmp_path, walker):
    """A second copy of a label that is missing in every frame is dropped with a warning
    (c3d.org's sample 10); two copies with data are refused, naming the points."""
    names, pos = pair_markers(walker[:30])
    empty = np.full_like(pos[:, :1], np.nan)
    c = _write_c3d(tmp_path / "twice.c3d", names + [names[2]], np.concatenate([pos, empty], axis=1) * 1000)
    with pytest.warns(UserWarning, match=re.escape(names[2]) + r" more than once; the copies missing in every"):
        mk = mocap.load_markers(c)
    assert mk.names == tuple(names)
    np.testing.assert_allclose(mk.positions, pos, atol=1e-6)
    both = _write_c3d(tmp_path / "both.c3d", names + [names[2]], np.concatenate([pos, pos[:, 2:3]], axis=1) * 1000)
    with pytest.raises(ValueError, match=rf"names {re.escape(names[2])} 2 times, 2 of them with data \(points 3, "):
        mocap.load_markers(both)


def test_a_chord_without_its_proximal_joint_falls_through_to_the_cluster():
    """`needs_static` follows `solve_joints`' order: a knee's chord whose hip no marker
    gives is not usable, so the cluster way after it needs the static trial."""
    names = ("K", "T", "A", "B", "C", "H2")
    mk = markers.Markers(np.zeros((2, len(names), 3)), names, 100.0, "m", "w.trc", {"KW": 100.0})
    chord = {"chord": "K", "wand": "T", "proximal": "l_hip", "width": "KW"}
    ms = {
        "name": "x",
        "segments": {"s": ["A", "B", "C"]},
        "joints": {"l_hip": [{"marker": "H"}], "l_knee": [chord, {"cluster": "s", "static": {"marker": "K"}}]},
    }
    assert marker_joints.needs_static(mk, ms)
    ms["joints"]["l_hip"] = [{"marker": "H2"}]  # with its hip the chord is used, no static trial
    assert not marker_joints.needs_static(mk, ms)


def test_missing_hips_name_what_each_way_lacks(tmp_path, walker):
    """Plug-in Gait markers without the back of the pelvis: the read stops at the hips,
    naming each way's absent markers and parameters (not at "no frame has both hips")."""
    J = walker[:20]
    names = ["LASI", "RASI", "LKNE", "RKNE", "LANK", "RANK", "LTOE", "RTOE"]
    at = ["l_hip", "r_hip", "l_knee", "r_knee", "l_heel", "r_heel", "l_heel", "r_heel"]
    pos = np.stack([J[:, body.JOINT_INDEX[j]] for j in at], axis=1)
    t = write_trc(tmp_path / "front.trc", names, pos * 1000)
    with pytest.raises(
        ValueError,
        match=re.escape(str(t)) + r": l_hip and r_hip missing with marker set plugin_gait: l_hip missing "
        r"\(davis1991 regression from RASI, LASI, RPSI, LPSI and the leg lengths: lacks RPSI, LPSI, LLEGLENGTH, "
        r"RLEGLENGTH; .*harrington2007 regression from RASI, LASI, SACR: lacks SACR\)",
    ):
        mocap.load(t)


def test_c3d_malformed(tmp_path, walker):
    names, pos = pair_markers(walker[:20])
    c = _write_c3d(tmp_path / "w.c3d", names, pos * 1000)
    data = c.read_bytes()
    cut = tmp_path / "cut.c3d"
    n_data = 20 * len(names) * 16  # float32 x, y, z, residual per point
    start = len(data) - -(-n_data // 512) * 512  # the point data fill the last 512-byte blocks
    cut.write_bytes(data[: start + n_data // 2])
    with pytest.raises(
        ValueError,
        match=re.escape(str(cut)) + r": C3D frame \d+: missing; the header says 20 "
        r"frames, the file holds \d+ \(file truncated\?\)",
    ):
        mocap.load_markers(cut)
    bad = _write_c3d(tmp_path / "nan.c3d", names, pos * 1000, nan_at=(7, 3))
    with pytest.raises(ValueError, match=re.escape(str(bad)) + r": C3D frame 8: marker r_hip\.b: non-finite"):
        mocap.load_markers(bad)
    junk = tmp_path / "junk.c3d"
    junk.write_bytes(b"not a c3d file" * 100)
    with pytest.raises(ValueError, match=re.escape(str(junk)) + ": not a C3D file"):
        mocap.load(junk)


# ---------------------------------------------------------------- the OpenSim walk (real markers)


@pytest.fixture(scope="module")
def opensim(data_root):
    d = data_root / "other" / "opensim"
    walk, static = d / "rajagopal_motion_capture_walk.trc", d / "rajagopal_static_walk_1.trc"
    if not walk.is_file() or not static.is_file():
        pytest.skip("OpenSim walk not in the data folder")
    return walk, static


@pytest.mark.realdata
def test_opensim_files_read(opensim):
    walk, static = opensim
    w, s = mocap.load_markers(walk), mocap.load_markers(static)
    assert w.positions.shape == (238, 41, 3) and s.positions.shape == (287, 64, 3)
    assert w.rate == s.rate == 100.0 and w.units == s.units == "mm"
    assert not np.isnan(w.positions).any()
    # the README: the pelvis moves about 2.97 m along +X
    sacrum = w.positions[:, w.names.index("S2")]
    assert 2.8 < sacrum[-1, 0] - sacrum[0, 0] < 3.1


@pytest.mark.realdata
def test_opensim_walk_joints(opensim):
    """Joints of the real walk: the set is detected, the static trial found beside it;
    thighs and shanks 0.3-0.6 m and within ±1 cm over the trial; hip centres inside the
    pelvis; the head (no markers) missing; one complete cycle."""
    walk, static = opensim
    pr = mocap.probe(walk)
    assert pr.markerset == "rajagopal2016" and pr.static == str(static)
    assert pr.missing == ("head",) and pr.up == "y"
    J = pr.motion.joints
    for a, b in (
        (body.L_HIP, body.L_KNEE),
        (body.R_HIP, body.R_KNEE),
        (body.L_KNEE, body.L_HEEL),
        (body.R_KNEE, body.R_HEEL),
    ):
        L = np.linalg.norm(J[:, b] - J[:, a], axis=-1)
        assert 0.3 < L.mean() < 0.6
        assert np.abs(L - np.median(L)).max() <= 0.010, (a, b, np.abs(L - np.median(L)).max())
    w = mocap.load_markers(walk)
    g = {n: w.positions[:, i] for i, n in enumerate(w.names)}
    for t in range(0, len(J), 10):
        ax, o = _pelvis_frame(g["R.ASIS"][t], g["L.ASIS"][t], (g["R.PSIS"][t] + g["L.PSIS"][t]) / 2)
        pw = np.linalg.norm(g["R.ASIS"][t] - g["L.ASIS"][t])
        pd = np.linalg.norm(o - (g["R.PSIS"][t] + g["L.PSIS"][t]) / 2)
        for joint, side in ((body.R_HIP, 1), (body.L_HIP, -1)):
            x, y, z = ax @ (J[t, joint] - o)
            assert -pd < x < 0 and -0.15 < y < 0 and 0 < side * z < pw / 2
    m = mocap.load(walk)
    cyc = mocap.cycles(m)
    assert len(cyc) == 1 and 0.9 < (cyc[0][1] - cyc[0][0]) / m.fps < 1.4
    assert 1.1 < mocap.mean_speed(J, m.fps) < 1.4


@pytest.mark.realdata
def test_opensim_static_harrington_against_hand(opensim):
    """On the static trial (which has the medial markers) knees and ankles are the
    midpoints, which the lab's virtual KneeJoint / AnkleJoint markers equal; the hips
    follow Harrington's equations evaluated here."""
    _, static = opensim
    s = mocap.load_markers(static)
    r = marker_joints.solve_joints(s)
    assert r.methods["r_knee"] == "midpoint of R.Knee, R.MKnee"
    g = {n: s.positions[:, i] for i, n in enumerate(s.names)}
    np.testing.assert_allclose(r.joints[:, body.R_KNEE], g["R.KneeJoint"], atol=1e-5)
    np.testing.assert_allclose(r.joints[:, body.L_HEEL], g["L.AnkleJoint"], atol=1e-5)
    t = 100
    back = (g["R.PSIS"][t] + g["L.PSIS"][t]) / 2
    ax, o = _pelvis_frame(g["R.ASIS"][t], g["L.ASIS"][t], back)
    PW = 1000 * np.linalg.norm(g["R.ASIS"][t] - g["L.ASIS"][t])
    PD = 1000 * np.linalg.norm(o - back)
    expect = o + np.array([-0.24 * PD - 9.9, -0.30 * PW - 10.9, 0.33 * PW + 7.3]) @ ax / 1000
    np.testing.assert_allclose(r.joints[t, body.R_HIP], expect, atol=1e-12)
    # the lab's own hip centres (virtual R_HJC, L_HJC) lie within 5 cm of the regression's
    for name, j in (("R_HJC", body.R_HIP), ("L_HJC", body.L_HIP)):
        assert np.linalg.norm(r.joints[:, j] - g[name], axis=-1).mean() < 0.05


@pytest.mark.realdata
def test_opensim_info(opensim, capsys):
    walk, _ = opensim
    assert cli.main(["info", str(walk), "--json"]) == 0
    out = capsys.readouterr().out
    assert "marker set rajagopal2016" in out and "units mm" in out and "joints missing 1: head" in out
    s = json.loads(out.strip().split("\n")[-1])["files"][0]
    assert s["format"] == "trc" and s["frames"] == 238 and s["fps"] == 100.0 and s["cycles"] == 1
    assert s["joints_missing"] == ["head"] and s["limb_lengths_mm"]["neck"] is None
    assert 300 < s["limb_lengths_mm"]["l_thigh"] < 600
    assert cli.main(["info", str(walk), "--static", str(walk)]) == 2  # the walk has no medial markers
    assert "static trial lacks marker(s) L.MElbow" in capsys.readouterr().err


# ---------------------------------------------------------------- synthetic markers on CMU skeletons

# clusters fixed in ASF bones: (bone, [(fraction along the bone, perpendicular offset m)])
_CLUSTERS = {
    "pelvis": (
        "lhipjoint",
        [
            (0.0, (0.12, 0.05, 0.08)),
            (0.0, (-0.12, 0.05, 0.08)),
            (0.0, (0.06, 0.08, -0.10)),
            (0.0, (-0.06, 0.08, -0.10)),
        ],
    ),
    "l_thigh": ("lfemur", [(0.3, (0.07, 0.0, 0.02)), (0.5, (0.06, 0.0, 0.06)), (0.7, (0.07, 0.0, -0.03))]),
    "r_thigh": ("rfemur", [(0.3, (-0.07, 0.0, 0.02)), (0.5, (-0.06, 0.0, 0.06)), (0.7, (-0.07, 0.0, -0.03))]),
    "l_shank": ("ltibia", [(0.3, (0.06, 0.0, 0.03)), (0.5, (0.05, 0.0, 0.06)), (0.7, (0.06, 0.0, -0.02))]),
    "r_shank": ("rtibia", [(0.3, (-0.06, 0.0, 0.03)), (0.5, (-0.05, 0.0, 0.06)), (0.7, (-0.06, 0.0, -0.02))]),
    "l_uarm": ("lhumerus", [(0.3, (0.0, 0.05, 0.03)), (0.5, (0.0, -0.05, 0.04)), (0.8, (0.0, 0.04, -0.04))]),
    "r_uarm": ("rhumerus", [(0.3, (0.0, 0.05, 0.03)), (0.5, (0.0, -0.05, 0.04)), (0.8, (0.0, 0.04, -0.04))]),
    "l_farm": ("lradius", [(0.2, (0.0, 0.04, 0.03)), (0.6, (0.0, -0.04, 0.03)), (0.9, (0.0, 0.03, -0.03))]),
    "r_farm": ("rradius", [(0.2, (0.0, 0.04, 0.03)), (0.6, (0.0, -0.04, 0.03)), (0.9, (0.0, 0.03, -0.03))]),
    "head": ("head", [(0.2, (0.08, 0.0, 0.05)), (0.5, (-0.08, 0.0, 0.05)), (0.8, (0.0, 0.0, -0.09))]),
}
# calibration pairs, static trial only: joint -> (cluster, bone, fraction, half-separation vector m)
_PAIRS = {
    "l_hip": ("pelvis", "lhipjoint", 1.0, (0.0, 0.0, 0.04)),
    "r_hip": ("pelvis", "rhipjoint", 1.0, (0.0, 0.0, 0.04)),
    "l_knee": ("l_thigh", "lfemur", 1.0, (0.05, 0.0, 0.0)),
    "r_knee": ("r_thigh", "rfemur", 1.0, (0.05, 0.0, 0.0)),
    "l_heel": ("l_shank", "ltibia", 1.0, (0.04, 0.0, 0.0)),
    "r_heel": ("r_shank", "rtibia", 1.0, (0.04, 0.0, 0.0)),
    "l_shoulder": ("l_uarm", "lhumerus", 0.0, (0.0, 0.04, 0.0)),
    "r_shoulder": ("r_uarm", "rhumerus", 0.0, (0.0, 0.04, 0.0)),
    "l_elbow": ("l_uarm", "lhumerus", 1.0, (0.0, 0.0, 0.03)),
    "r_elbow": ("r_uarm", "rhumerus", 1.0, (0.0, 0.0, 0.03)),
    "l_wrist": ("l_farm", "lradius", 1.0, (0.0, 0.0, 0.025)),
    "r_wrist": ("r_farm", "rradius", 1.0, (0.0, 0.0, 0.025)),
    "head": ("head", "head", 0.5, (0.09, 0.0, 0.0)),
}


def _cmu_markers(skel, amc, frames, with_pairs, rng, noise=0.001):
    """Markers fixed in the bones of a CMU motion (ASF forward kinematics), plus noise:
    (names, positions (T,M,3) m)."""
    W, starts, ends, _ = asf_amc.bone_transforms(skel, amc)
    W, starts, ends = W[frames], starts[frames], ends[frames]
    ix = {b: i for i, b in enumerate(skel.bones)}

    def fixed(bone, frac, off):
        b = ix[bone]
        seg = skel.directions[b] * skel.lengths[b] * skel.unit  # rest-pose bone vector = its body-frame one
        return starts[:, b] + np.einsum("tij,j->ti", W[:, b], frac * seg + np.asarray(off))

    names, pos = [], []
    for cl, (bone, pts) in _CLUSTERS.items():
        for k, (frac, off) in enumerate(pts):
            names.append(f"{cl}.{k}")
            pos.append(fixed(bone, frac, off))
    if with_pairs:
        for joint, (_, bone, frac, half) in _PAIRS.items():
            for s, tag in ((1, "lat"), (-1, "med")):
                names.append(f"{joint}.{tag}")
                pos.append(fixed(bone, frac, s * np.asarray(half)))
    pos = np.stack(pos, axis=1)
    return names, pos + rng.normal(scale=noise, size=pos.shape)


def _cmu_markerset():
    return {
        "name": "cmu-fixture",
        "segments": {cl: [f"{cl}.{k}" for k in range(len(p))] for cl, (_, p) in _CLUSTERS.items()},
        "joints": {
            j: [{"cluster": cl, "static": {"midpoint": [f"{j}.lat", f"{j}.med"]}}]
            for j, (cl, _, _, _) in _PAIRS.items()
        },
    }


@pytest.mark.realdata
@pytest.mark.parametrize("tid", ["16_15", "35_01"])
def test_synthetic_markers_on_cmu_give_back_the_joints(data_root, tmp_path, tid):
    """Markers at fixed offsets from the bones of a CMU walk (1 mm noise), through TRC
    files and the cluster-calibration path: every CMU joint back to within 1 cm."""
    path = datasets.trial_path(data_root, tid)
    skel = asf_amc.read_asf(asf_amc.skeleton_path(path))
    amc = asf_amc.read_amc(path, skel)
    truth = asf_amc.load_world_joints(path)
    rng = np.random.default_rng(1)
    walk = np.arange(60, 300)
    sn, sp = _cmu_markers(skel, amc, np.arange(0, 40), True, rng)  # the static trial: the first frames
    wn, wp = _cmu_markers(skel, amc, walk, False, rng)
    st = write_trc(tmp_path / f"{tid}_static.trc", sn, sp * 1000, rate=120.0)
    wt = write_trc(tmp_path / f"{tid}_walk.trc", wn, wp * 1000, rate=120.0)
    pr = mocap.probe(wt, markerset=_cmu_markerset())  # the static trial found beside it
    assert pr.static == str(st) and pr.missing == ()
    assert all(pr.methods[j].startswith("cluster") for j in _PAIRS)
    err = np.linalg.norm(pr.motion.joints - truth[walk], axis=-1)
    assert err.max() < 0.01, err.max(axis=0)
    assert np.median(err) < 0.003


def test_trc_damage_is_refused_or_loads_finite(tmp_path):
    """Random damage (a character changed, a line dropped or repeated, the file cut): the
    reader either loads (missing markers NaN, the rest finite) or raises ValueError
    naming the file, never anything else."""
    import random

    rng = random.Random(5)
    p, lines = _small(tmp_path)
    text = "\n".join(lines)
    seen = {"loaded": 0, "refused": 0}
    for case in range(150):
        t = text
        kind = case % 4
        if kind == 0:
            i = rng.randrange(len(t))
            t = t[:i] + rng.choice("0.-e\tx \n") + t[i + 1 :]
        elif kind == 1:
            L = t.split("\n")
            del L[rng.randrange(len(L))]
            t = "\n".join(L)
        elif kind == 2:
            L = t.split("\n")
            i = rng.randrange(len(L))
            t = "\n".join(L[:i] + [L[i]] + L[i:])
        else:
            t = t[: rng.randrange(len(t))]
        q = tmp_path / "fuzz.trc"
        q.write_text(t)
        try:
            m = mocap.load_markers(q)
        except ValueError as exc:
            assert str(q) in str(exc)
            seen["refused"] += 1
            continue
        finite = np.isfinite(m.positions).all(axis=-1) | np.isnan(m.positions).all(axis=-1)
        assert finite.all()
        seen["loaded"] += 1
    assert seen["refused"] and seen["loaded"]
