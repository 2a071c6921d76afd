"""Marker data (TRC, C3D) and joint centres from markers.

`load_markers` reads OpenSim's TRC text format (strictly: the header fields, one X/Y/Z
triple per marker, three empty cells for a missing marker) or a C3D file (through the
optional ``c3d`` package) into `Markers`, positions in metres.

`joints_from_markers` turns them into the 15 joints of the body model with a marker-set
description (`load_markerset`: a TOML file; one ships per known set in
``markersets/``).  For each joint it lists ways of finding it, the first whose markers
the trial has being used:

- ``marker = "R.Wrist"``: the joint is at a marker;
- ``mean = [...]`` / ``midpoint = [a, b]``: the centroid of markers (lateral and
  medial knee markers: the knee);
- ``regression = "harrington2007"`` or ``"bell1990"`` (hips only), with ``asis = [right,
  left]`` and ``psis = [right, left]`` or ``sacrum = "S2"``: the hip joint centre in
  the pelvis frame (origin mid-ASIS, z to the right ASIS, x anterior, y = z × x) from
  pelvic width PW (ASIS to ASIS) and depth PD (mid-ASIS to mid-PSIS), in mm:
  Harrington et al. 2007 (J Biomech 40:595-602, the PW/PD equations):
  x = −0.24 PD − 9.9, y = −0.30 PW − 10.9, z = ±(0.33 PW + 7.3);
  Bell, Pedersen & Brand 1990 (Hum Mov Sci 9:3-16): x = −0.19 PW, y = −0.30 PW, z = ±0.36 PW;
- ``cluster = "r_thigh"`` with ``static = {way}``: the joint found by ``static`` in the
  static calibration trial, fixed in the frame of a segment's marker cluster (a
  least-squares rigid fit of the cluster's static shape to each frame, Söderkvist &
  Wedin 1993), for walking trials that carry only clusters.

A joint the markers cannot give (no head markers) is NaN and listed as missing; it is
never guessed.  The pelvis and neck are the midpoints of the hips and of the shoulders,
as for the other motion files.  The joints come out in the Y-up world frame (a Z-up lab,
as C3D files often are, is turned; given or inferred as for BVH, `conventions`).
"""

from __future__ import annotations

import math
import os
import tomllib
import warnings
from importlib import resources
from pathlib import Path
from typing import NamedTuple

import numpy as np

from aspace_jax.core import body
from aspace_jax.io.mocap import conventions
from aspace_jax.io.mocap.asf_amc import ABSURD, _lines, cut_hint
from aspace_jax.io.mocap.frames import Motion

#: header fields a TRC file must give (line 2 names them, line 3 their values)
TRC_REQUIRED = ("DataRate", "NumFrames", "NumMarkers", "Units")

#: regressions of the hip joint centre (module docstring)
REGRESSIONS = ("harrington2007", "bell1990")

_WAY_KINDS = ("marker", "mean", "midpoint", "regression", "cluster")


class Markers(NamedTuple):
    """Marker trajectories: positions (T,M,3) metres in the lab frame (NaN: missing),
    names (M,), rate (frames/s), units (the file's unit name), source (the file)."""

    positions: np.ndarray
    names: tuple[str, ...]
    rate: float
    units: str
    source: str


# ---------------------------------------------------------------- TRC


def _number(path, lineno, field, tok, kind=float):
    try:
        v = kind(tok)
    except ValueError:
        raise ValueError(
            f"{path}:{lineno}: {field}: expected {'an integer' if kind is int else 'a number'}, got {tok!r}"
        ) from None
    if kind is float and not math.isfinite(v):
        raise ValueError(f"{path}:{lineno}: {field}: non-finite value {tok!r}")
    return v


def read_trc(path: str | os.PathLike) -> Markers:
    """Parse a TRC file (module docstring).  ValueError naming file, line and field for
    a missing or inconsistent header field, a wrong cell count, a non-numeric or
    non-finite value (a missing marker is three empty cells, not NaN), a partly empty
    triple, frame numbers or times out of step, or a frame count the header does not give."""
    path = str(path)
    lines = _lines(path)
    while lines and not lines[-1].strip():
        lines.pop()
    if len(lines) < 5:
        raise ValueError(
            f"{path}:{max(len(lines), 1)}: TRC header: expected 5 header lines "
            f"(PathFileType, field names, field values, marker names, X/Y/Z labels), "
            f"got {len(lines)} (file truncated?)"
        )
    if not lines[0].split() or lines[0].split()[0] != "PathFileType":
        raise ValueError(
            f"{path}:1: PathFileType: expected a TRC file starting 'PathFileType 4 (X/Y/Z) …', got {lines[0][:40]!r}"
        )
    keys, vals = lines[1].split(), lines[2].split()
    if len(keys) != len(vals):
        raise ValueError(
            f"{path}:3: header values: line 2 names {len(keys)} fields ({' '.join(keys)}), "
            f"line 3 gives {len(vals)} values"
        )
    head = dict(zip(keys, vals))
    for k in TRC_REQUIRED:
        if k not in head:
            raise ValueError(f"{path}:2: header fields: {k} missing (expected {', '.join(TRC_REQUIRED)})")
    rate = _number(path, 3, "DataRate", head["DataRate"])
    if not rate > 0:
        raise ValueError(
            f"{path}:3: DataRate: must be a positive number of frames per second, got {head['DataRate']!r}"
        )
    n_frames = _number(path, 3, "NumFrames", head["NumFrames"], int)
    n_markers = _number(path, 3, "NumMarkers", head["NumMarkers"], int)
    if n_frames < 1 or n_markers < 1:
        which = "NumFrames" if n_frames < 1 else "NumMarkers"
        raise ValueError(f"{path}:3: {which}: expected a positive integer, got {head[which]!r}")
    unit, scale = conventions.unit_scale(head["Units"], f"{path}:3: ")
    cells4 = [c.strip() for c in lines[3].split("\t")]
    if cells4[:2] != ["Frame#", "Time"]:
        raise ValueError(
            f"{path}:4: marker names: expected 'Frame#', 'Time' and the marker names, got {' '.join(cells4[:2])!r}"
        )
    names = tuple(c for c in cells4[2:] if c)
    if len(names) != n_markers:
        raise ValueError(
            f"{path}:4: marker names: header NumMarkers (line 3) says {n_markers}, line 4 names {len(names)}"
        )
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"{path}:4: marker names: {', '.join(dup)} named twice")
    labels = lines[4].split()
    if len(labels) != 3 * n_markers:
        raise ValueError(
            f"{path}:5: coordinate labels: expected {3 * n_markers} (X1 Y1 Z1 … for "
            f"{n_markers} markers), got {len(labels)}"
        )
    ncell = 2 + 3 * n_markers
    rows = []
    seen_blank_after = None
    for lineno in range(6, len(lines) + 1):
        line = lines[lineno - 1]
        if not line.strip():
            if rows:
                seen_blank_after = seen_blank_after or lineno
            continue
        if seen_blank_after is not None:
            raise ValueError(f"{path}:{seen_blank_after}: frames: blank line inside the data")
        cells = [c.strip() for c in (line.split("\t") if "\t" in line else line.split())]
        if len(cells) > ncell and not any(cells[ncell:]):
            cells = cells[:ncell]  # trailing tabs
        if len(cells) != ncell:
            raise ValueError(
                f"{path}:{lineno}: frame values: expected {ncell} cells (Frame#, Time and X/Y/Z of "
                f"{n_markers} markers), got {len(cells)}" + cut_hint(lines, lineno)
            )
        rows.append((lineno, cells))
    if len(rows) != n_frames:
        last = rows[-1][0] if rows else 5
        raise ValueError(
            f"{path}:{last}: frames: header NumFrames (line 3) says {n_frames} but the file has "
            f"{len(rows)} frame lines" + (" (file truncated?)" if len(rows) < n_frames else "")
        )
    pos = np.full((n_frames, n_markers, 3), np.nan)
    first = None
    t0 = None
    for i, (lineno, cells) in enumerate(rows):
        num = _number(path, lineno, "Frame#", cells[0], int)
        if first is None:
            first = num
        elif num != first + i:
            raise ValueError(f"{path}:{lineno}: Frame#: expected {first + i}, got {num}")
        t = _number(path, lineno, "Time", cells[1])
        if t0 is None:
            t0 = t
        elif abs(t - t0 - i / rate) > 0.5 / rate:
            raise ValueError(
                f"{path}:{lineno}: Time: {cells[1]} s is not frame {i} at DataRate {rate:g} after {t0:g} s"
            )
        for m in range(n_markers):
            tri = cells[2 + 3 * m : 5 + 3 * m]
            empty = [c == "" for c in tri]
            if all(empty):
                continue
            if any(empty):
                raise ValueError(
                    f"{path}:{lineno}: marker {names[m]}: {sum(empty)} of its 3 coordinates empty "
                    "(a missing marker leaves all three empty)" + cut_hint(lines, lineno)
                )
            for k, c in enumerate(tri):
                field = f"marker {names[m]} {'XYZ'[k]}"
                try:
                    v = float(c)
                except ValueError:
                    raise ValueError(
                        f"{path}:{lineno}: {field}: non-numeric value {c!r}" + cut_hint(lines, lineno)
                    ) from None
                if not math.isfinite(v) or abs(v) > ABSURD:
                    kind = "non-finite" if not math.isfinite(v) else "absurd"
                    raise ValueError(
                        f"{path}:{lineno}: {field}: {kind} value {c!r} (a missing marker is three empty cells)"
                    )
                pos[i, m, k] = v
    return Markers(pos * scale, names, float(rate), unit, path)


# ---------------------------------------------------------------- C3D


def read_c3d(path: str | os.PathLike) -> Markers:
    """Read the 3D points of a C3D file with the ``c3d`` package (pip install
    'aspace_jax[c3d]'); points flagged invalid (negative residual) are missing.
    ValueError naming the file (and frame) for an unreadable file or bad values."""
    path = str(path)
    with open(path, "rb") as fh:
        head = fh.read(512)
    if len(head) < 512 or head[1] != 0x50:
        # every C3D header holds 0x50 in its second byte; without it the content is of no known type
        raise ValueError(f"{path}: not a C3D file (its header's second byte is not 0x50): unknown motion file type")
    try:
        import c3d
    except ImportError:
        raise ImportError(
            f"{path}: reading C3D files needs the 'c3d' package: pip install c3d (or pip install 'aspace_jax[c3d]')"
        ) from None

    frames = []
    try:
        with open(path, "rb") as fh, warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the package warns about files without analog data
            reader = c3d.Reader(fh)
            labels = tuple(s.strip() for s in reader.point_labels)
            rate = float(reader.point_rate)
            par = reader.get("POINT:UNITS")
            units = (par.string_value.strip() if par is not None else "") or "mm"  # C3D's default unit
            n_expected = reader.last_frame - reader.first_frame + 1
            for _, points, _ in reader.read_frames(copy=True, check_nan=False):
                frames.append(points)
    except Exception as exc:  # the package raises many kinds on a corrupt file; all mean unreadable
        where = f" frame {len(frames) + 1}" if frames else ""
        raise ValueError(f"{path}: C3D{where}: unreadable ({type(exc).__name__}: {exc})") from None
    if len(frames) != n_expected or not frames:
        raise ValueError(
            f"{path}: C3D frame {len(frames) + 1}: missing; the header says {n_expected} frames, the "
            f"file holds {len(frames)}" + (" (file truncated?)" if len(frames) < n_expected else "")
        )
    if not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"{path}: C3D: POINT:RATE must be a positive number, got {rate!r}")
    unit, scale = conventions.unit_scale(units, f"{path}: POINT:UNITS: ")
    pts = np.stack(frames)  # (T, M, 5): x y z residual cameras
    if pts.shape[1] != len(labels):
        raise ValueError(f"{path}: C3D: {len(labels)} POINT:LABELS for {pts.shape[1]} points")
    xyz = pts[:, :, :3].astype(np.float64)
    valid = pts[:, :, 3] >= 0
    bad = valid[..., None] & (~np.isfinite(xyz) | (np.abs(xyz) > ABSURD))
    if bad.any():
        t, m, _ = (int(i) for i in np.argwhere(bad)[0])
        raise ValueError(
            f"{path}: C3D frame {t + 1}: marker {labels[m]}: non-finite or absurd coordinate "
            f"{xyz[t, m].tolist()} (a missing marker is flagged by a negative residual)"
        )
    xyz[~valid] = np.nan
    dup = sorted({n for n in labels if labels.count(n) > 1})
    if dup:
        raise ValueError(f"{path}: C3D: POINT:LABELS names {', '.join(dup)} twice")
    return Markers(xyz * scale, labels, rate, unit, path)


def load_markers(path: str | os.PathLike) -> Markers:
    """Markers of a ``.trc`` or ``.c3d`` file (`read_trc`, `read_c3d`)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such file")
    ext = p.suffix.lower()
    if ext == ".trc":
        return read_trc(p)
    if ext == ".c3d":
        return read_c3d(p)
    raise ValueError(f"{p}: unknown marker file type {ext!r} (expected .trc or .c3d)")


# ---------------------------------------------------------------- marker sets


class MarkerSet(NamedTuple):
    """A marker-set description: name, description, citation, detect (markers whose
    presence identifies the set), segments (cluster name -> markers), joints (body
    joint -> ways, each a dict; module docstring), source (the TOML file)."""

    name: str
    description: str
    citation: str
    detect: tuple[str, ...]
    segments: dict
    joints: dict
    source: str


def _check_way(src, joint, k, way, segments, nested=False):
    where = f"{src}: joints.{joint}[{k}]" + (".static" if nested else "")
    if not isinstance(way, dict):
        raise ValueError(f"{where}: expected a table (one of {', '.join(_WAY_KINDS)})")
    kinds = [w for w in _WAY_KINDS if w in way]
    if len(kinds) != 1:
        raise ValueError(f"{where}: expected exactly one of {', '.join(_WAY_KINDS)}, got {', '.join(kinds) or 'none'}")
    kind = kinds[0]
    allowed = (
        {kind, "note"}
        | ({"asis", "psis", "sacrum"} if kind == "regression" else set())
        | ({"static"} if kind == "cluster" else set())
    )
    extra = sorted(set(way) - allowed)
    if extra:
        raise ValueError(f"{where}: unknown key(s) {', '.join(extra)} for a {kind} way")

    def names(key, n=None):
        v = way.get(key)
        if (
            not isinstance(v, list)
            or not v
            or not all(isinstance(x, str) and x for x in v)
            or (n is not None and len(v) != n)
        ):
            raise ValueError(f"{where}: {key}: expected a list of {n or 'one or more'} marker names, got {v!r}")

    if kind == "marker" and not (isinstance(way["marker"], str) and way["marker"]):
        raise ValueError(f"{where}: marker: expected a marker name, got {way['marker']!r}")
    if kind == "mean":
        names("mean")
    if kind == "midpoint":
        names("midpoint", 2)
    if kind == "regression":
        if joint not in ("l_hip", "r_hip"):
            raise ValueError(f"{where}: regression: the regressions give hip joint centres, not {joint}")
        if way["regression"] not in REGRESSIONS:
            raise ValueError(f"{where}: regression: unknown {way['regression']!r} (expected {', '.join(REGRESSIONS)})")
        names("asis", 2)
        if ("psis" in way) == ("sacrum" in way):
            raise ValueError(f'{where}: regression: give psis = [right, left] or sacrum = "…", one of them')
        if "psis" in way:
            names("psis", 2)
        elif not (isinstance(way["sacrum"], str) and way["sacrum"]):
            raise ValueError(f"{where}: sacrum: expected a marker name, got {way['sacrum']!r}")
    if kind == "cluster":
        if nested:
            raise ValueError(f"{where}: a static way cannot itself be a cluster")
        if way["cluster"] not in segments:
            raise ValueError(
                f"{where}: cluster: unknown segment {way['cluster']!r} (segments: {', '.join(segments) or 'none'})"
            )
        if "static" not in way:
            raise ValueError(f"{where}: cluster: needs static = {{…}}, how the joint is found in the static trial")
        _check_way(src, joint, k, way["static"], segments, nested=True)


def parse_markerset(table: dict, src: str) -> MarkerSet:
    """A `MarkerSet` from a parsed TOML table; ValueError naming ``src`` and the key."""
    allowed = {"name", "description", "citation", "detect", "segments", "joints"}
    extra = sorted(set(table) - allowed)
    if extra:
        raise ValueError(f"{src}: unknown key(s) {', '.join(extra)} (expected {', '.join(sorted(allowed))})")
    name = table.get("name", Path(src).stem)
    segments = table.get("segments", {})
    if not isinstance(segments, dict):
        raise ValueError(f"{src}: segments: expected a table of name = [markers]")
    for s, ms in segments.items():
        if not isinstance(ms, list) or len(ms) < 3 or not all(isinstance(m, str) and m for m in ms):
            raise ValueError(f"{src}: segments.{s}: expected a list of at least 3 marker names, got {ms!r}")
    joints = table.get("joints", {})
    if not isinstance(joints, dict):
        raise ValueError(f"{src}: joints: expected a table of joint = [ways]")
    out = {}
    for j, ways in joints.items():
        if j in ("pelvis", "neck"):
            raise ValueError(
                f"{src}: joints.{j}: the {j} is the midpoint of the "
                f"{'hips' if j == 'pelvis' else 'shoulders'}, not found from markers"
            )
        if j not in body.JOINT_INDEX:
            raise ValueError(f"{src}: joints.{j}: not a joint of the body model ({', '.join(body.JOINTS)})")
        if isinstance(ways, dict):
            ways = [ways]
        if not isinstance(ways, list):
            raise ValueError(f"{src}: joints.{j}: expected a list of ways ([[joints.{j}]] tables)")
        for k, w in enumerate(ways):
            _check_way(src, j, k, w, segments)
        out[j] = tuple(ways)
    detect = table.get("detect", [])
    if not isinstance(detect, list) or not all(isinstance(m, str) for m in detect):
        raise ValueError(f"{src}: detect: expected a list of marker names")
    return MarkerSet(
        str(name),
        str(table.get("description", "")),
        str(table.get("citation", "")),
        tuple(detect),
        {k: tuple(v) for k, v in segments.items()},
        out,
        src,
    )


def shipped_markersets() -> dict[str, Path]:
    """The marker sets shipped with the package: name -> TOML path."""
    folder = resources.files("aspace_jax.io.mocap") / "markersets"
    return {Path(str(f)).stem: Path(str(f)) for f in folder.iterdir() if str(f).endswith(".toml")}


def load_markerset(spec) -> MarkerSet:
    """A marker set by shipped name ('rajagopal2016'), TOML path, dict or `MarkerSet`."""
    if isinstance(spec, MarkerSet):
        return spec
    if isinstance(spec, dict):
        return parse_markerset(spec, "markerset")
    shipped = shipped_markersets()
    p = shipped.get(str(spec), Path(os.fspath(spec)))
    if not p.is_file():
        raise FileNotFoundError(
            f"marker set {spec}: neither a shipped set ({', '.join(sorted(shipped))}) nor a TOML file"
        )
    try:
        with open(p, "rb") as fh:
            table = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{p}: marker set: not valid TOML ({exc})") from None
    return parse_markerset(table, str(p))


def unprefixed(markers: Markers) -> Markers:
    """The markers with a subject prefix shared by every label removed ("Sub01:LASI" ->
    "LASI", as Vicon Nexus writes C3D labels); unchanged otherwise."""
    heads = {n.rsplit(":", 1)[0] for n in markers.names if ":" in n}
    if len(heads) != 1 or not all(":" in n for n in markers.names):
        return markers
    names = tuple(n.rsplit(":", 1)[1] for n in markers.names)
    return markers._replace(names=names) if len(set(names)) == len(names) else markers


def detect_markerset(markers: Markers) -> MarkerSet:
    """The shipped marker set whose ``detect`` markers the trial all has (the one with
    most such markers); ValueError listing the markers and the nearest set when none."""
    have = set(unprefixed(markers).names)
    sets = [load_markerset(p) for p in shipped_markersets().values()]
    full = [s for s in sets if s.detect and set(s.detect) <= have]
    if full:
        return max(full, key=lambda s: len(s.detect))
    near = max(sets, key=lambda s: len(set(s.detect) & have) / max(len(s.detect), 1))
    lack = [m for m in near.detect if m not in have]
    raise ValueError(
        f"{markers.source}: no shipped marker set ({', '.join(s.name for s in sets)}) matches; the "
        f"nearest, {near.name}, lacks {', '.join(lack)}. Markers in the file: "
        f"{', '.join(markers.names)}. Pass a marker-set TOML (markerset= or --markerset FILE.toml)"
    )


# ---------------------------------------------------------------- joints from markers


class MarkerJoints(NamedTuple):
    """Joints found from markers: joints (T,15,3) metres, Y-up world frame (NaN where
    missing); markerset name; methods (joint -> how it was found); missing (joints no
    marker gives); coverage (joint -> share of frames that have it); static (the
    calibration trial's file or None); up ('y'/'z') and up_inferred."""

    joints: np.ndarray
    markerset: str
    methods: dict
    missing: tuple
    coverage: dict
    static: str | None
    up: str
    up_inferred: bool


def _way_markers(way) -> list[str]:
    if "marker" in way:
        return [way["marker"]]
    if "mean" in way:
        return list(way["mean"])
    if "midpoint" in way:
        return list(way["midpoint"])
    if "regression" in way:
        return list(way["asis"]) + (list(way["psis"]) if "psis" in way else [way["sacrum"]])
    return []


def _get(markers: Markers, name):
    return markers.positions[:, markers.names.index(name)]


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 1e-12, n, np.nan)


def hip_regression(asis_r, asis_l, psis_mid, side: str, model: str = "harrington2007"):
    """Hip joint centre (T,3) m of ``side`` ('right'/'left') from the ASIS (T,3) and the
    PSIS midpoint or sacrum (T,3), metres (module docstring: frame and equations)."""
    origin = 0.5 * (asis_r + asis_l)
    z = _unit(asis_r - asis_l)
    a = origin - psis_mid
    x = _unit(a - np.sum(a * z, axis=-1, keepdims=True) * z)
    y = np.cross(z, x)
    pw = 1000.0 * np.linalg.norm(asis_r - asis_l, axis=-1, keepdims=True)  # the equations are in mm
    pd = 1000.0 * np.linalg.norm(a, axis=-1, keepdims=True)
    s = 1.0 if side == "right" else -1.0
    if model == "harrington2007":
        hx, hy, hz = -0.24 * pd - 9.9, -0.30 * pw - 10.9, s * (0.33 * pw + 7.3)
    elif model == "bell1990":
        hx, hy, hz = -0.19 * pw, -0.30 * pw, s * 0.36 * pw
    else:
        raise ValueError(f"hip regression: unknown model {model!r} (expected {', '.join(REGRESSIONS)})")
    return origin + (hx * x + hy * y + hz * z) / 1000.0


def _eval(way, markers: Markers, joint: str):
    """Positions (T,3) of a non-cluster way on a trial that has its markers."""
    if "marker" in way:
        return _get(markers, way["marker"]).copy()
    if "mean" in way or "midpoint" in way:
        return np.mean([_get(markers, m) for m in _way_markers(way)], axis=0)
    ar, al = (_get(markers, m) for m in way["asis"])
    back = (
        0.5 * (_get(markers, way["psis"][0]) + _get(markers, way["psis"][1]))
        if "psis" in way
        else _get(markers, way["sacrum"])
    )
    return hip_regression(ar, al, back, "right" if joint == "r_hip" else "left", way["regression"])


def rigid_fit(ref, pts):
    """Least-squares rotations R (T,3,3) and translations t (T,3) with R·ref + t ≈ pts.

    ref (K,3), pts (T,K,3), K >= 3 not collinear (Kabsch / Söderkvist & Wedin)."""
    ca = ref.mean(axis=0)
    cb = pts.mean(axis=1)
    H = np.einsum("ki,tkj->tij", ref - ca, pts - cb[:, None])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("tji,tkj->tik", Vt, U)))  # det(V Uᵀ)
    D = np.broadcast_to(np.eye(3), H.shape).copy()
    D[:, 2, 2] = d
    R = np.einsum("tji,tjk,tlk->til", Vt, D, U)  # V D Uᵀ
    t = cb - np.einsum("tij,j->ti", R, ca)
    return R, t


def _spread(ref) -> bool:
    """Whether cluster points ref (K,3) span a plane (K >= 3, not collinear)."""
    if len(ref) < 3:
        return False
    s = np.linalg.svd(ref - ref.mean(axis=0), compute_uv=False)
    return s[1] > 1e-3 * max(s[0], 1e-12) and s[1] > 1e-4  # 0.1 mm


def _cluster_track(ref, pts):
    """Per-frame rigid fits of ref (K,3) to pts (T,K,3) using the markers each frame has
    (NaN rows missing).  -> R (T,3,3), t (T,3) (NaN where < 3 markers or collinear), rms (T,)."""
    T = pts.shape[0]
    R = np.full((T, 3, 3), np.nan)
    t = np.full((T, 3), np.nan)
    rms = np.full(T, np.nan)
    have = np.isfinite(pts).all(axis=-1)  # (T,K)
    for mask in np.unique(have, axis=0):
        rows = np.flatnonzero((have == mask).all(axis=1))
        if not _spread(ref[mask]):
            continue
        Rm, tm = rigid_fit(ref[mask], pts[rows][:, mask])
        R[rows], t[rows] = Rm, tm
        res = np.einsum("tij,kj->tki", Rm, ref[mask]) + tm[:, None] - pts[rows][:, mask]
        rms[rows] = np.sqrt(np.mean(np.sum(res**2, axis=-1), axis=1))
    return R, t, rms


def _calibrate(segment, markers_used, way, joint, static: Markers):
    """Position (3,) of the joint in the static cluster shape (K,3), and that shape,
    from the static trial.  -> (local (3,), ref (K,3), spread m)."""
    need = [m for m in _way_markers(way["static"]) if m not in static.names]
    if need:
        raise ValueError(
            f"{static.source}: static trial lacks marker(s) {', '.join(need)} needed to calibrate "
            f"{joint} (cluster {segment})"
        )
    C = np.stack([_get(static, m) for m in markers_used], axis=1)  # (Ts,K,3)
    J = _eval(way["static"], static, joint)
    ok = np.isfinite(C).all(axis=(1, 2)) & np.isfinite(J).all(axis=1)
    if not ok.any():
        raise ValueError(
            f"{static.source}: static trial: no frame has every marker of cluster {segment} "
            f"({', '.join(markers_used)}) and the {joint} calibration markers"
        )
    # the cluster's shape: every static frame brought onto the first and averaged (one
    # Procrustes step), so a subject who sways during the static trial blurs nothing
    R0, t0 = rigid_fit(C[ok][0], C[ok])
    ref = np.einsum("tji,tkj->tki", R0, C[ok] - t0[:, None]).mean(axis=0)
    if not _spread(ref):
        raise ValueError(
            f"{static.source}: static trial: cluster {segment} markers are collinear; they define no frame"
        )
    R, t = rigid_fit(ref, C[ok])
    local = np.einsum("tji,tj->ti", R, J[ok] - t)  # Rᵀ (J − t)
    p = local.mean(axis=0)
    spread = float(np.sqrt(np.mean(np.sum((local - p) ** 2, axis=-1))))
    return p, ref, spread


def _describe(way) -> str:
    if "marker" in way:
        return f"marker {way['marker']}"
    if "mean" in way or "midpoint" in way:
        kind = "midpoint" if "midpoint" in way else "mean"
        return f"{kind} of {', '.join(_way_markers(way))}"
    if "regression" in way:
        return f"{way['regression']} regression from {', '.join(_way_markers(way))}"
    return f"cluster {way['cluster']}"


def solve_joints(
    markers: Markers, markerset=None, static: Markers | None = None, *, up: str | None = None
) -> MarkerJoints:
    """The 15 joints of a marker trial (`MarkerJoints`; module docstring for the ways).

    markerset: name, TOML path, dict or `MarkerSet` (None: `detect_markerset`); static:
    the static calibration trial (`Markers`), needed by cluster ways; up: the lab's up
    axis 'y' or 'z' (None: inferred).  ValueError naming the joint when a cluster way
    needs a static trial that is not given or lacks its markers."""
    markers = unprefixed(markers)
    static = None if static is None else unprefixed(static)
    ms = detect_markerset(markers) if markerset is None else load_markerset(markerset)
    have = set(markers.names)
    T = markers.positions.shape[0]
    out = np.full((T, body.N_JOINTS, 3), np.nan)
    methods, missing = {}, []
    for joint in body.JOINTS:
        if joint in ("pelvis", "neck"):
            continue
        ways = ms.joints.get(joint, ())
        chosen = None
        for way in ways:
            if "cluster" in way:
                used = [m for m in ms.segments[way["cluster"]] if m in have]
                if len(used) >= 3:
                    chosen = way
                    break
            elif all(m in have for m in _way_markers(way)):
                chosen = way
                break
        if chosen is None:
            missing.append(joint)
            need = "; ".join(_describe(w) for w in ways) or "no way in the marker set"
            methods[joint] = f"missing ({need})"
            continue
        k = body.JOINT_INDEX[joint]
        if "cluster" not in chosen:
            out[:, k] = _eval(chosen, markers, joint)
            methods[joint] = _describe(chosen)
            continue
        seg = chosen["cluster"]
        if static is None:
            raise ValueError(
                f"{markers.source}: {joint}: found by cluster {seg} calibrated on a static trial "
                f"({_describe(chosen['static'])}); give the static trial (static= or --static FILE)"
            )
        used = [m for m in ms.segments[seg] if m in have and m in static.names]
        if len(used) < 3:
            raise ValueError(
                f"{static.source}: static trial has {len(used)} of the markers of cluster {seg} "
                f"({', '.join(ms.segments[seg])}) that {markers.source} has; 3 are needed"
            )
        p, ref, spread = _calibrate(seg, used, chosen, joint, static)
        C = np.stack([_get(markers, m) for m in used], axis=1)
        R, t, rms = _cluster_track(ref, C)
        out[:, k] = np.einsum("tij,j->ti", R, p) + t
        med = np.nanmedian(rms) * 1000 if np.isfinite(rms).any() else float("nan")
        methods[joint] = (
            f"cluster {seg} ({', '.join(used)}), calibrated on the static trial by "
            f"{_describe(chosen['static'])} (static spread {spread * 1000:.1f} mm, "
            f"fit rms {med:.1f} mm)"
        )
    out[:, body.PELVIS] = 0.5 * (out[:, body.L_HIP] + out[:, body.R_HIP])
    out[:, body.NECK] = 0.5 * (out[:, body.L_SHOULDER] + out[:, body.R_SHOULDER])
    for joint, twins in (("pelvis", "hips"), ("neck", "shoulders")):
        methods[joint] = f"midpoint of the {twins}"
        if np.isnan(out[:, body.JOINT_INDEX[joint]]).all():
            missing.append(joint)
    if up is None:
        up_axis, inferred = conventions.infer_up(out), True
    else:
        up_axis, inferred = conventions.check_up(up, f"{markers.source}: "), False
    out = conventions.to_y_up(out, up_axis)
    coverage = {j: float(np.isfinite(out[:, i]).all(axis=-1).mean()) for i, j in enumerate(body.JOINTS)}
    missing = tuple(j for j in body.JOINTS if j in missing)
    return MarkerJoints(
        out, ms.name, methods, missing, coverage, None if static is None else static.source, up_axis, inferred
    )


def joints_from_markers(markers: Markers, markerset=None, static: Markers | None = None, *, up=None):
    """The joints of a marker trial as a `Motion` (world frame, Y up; NaN: missing joint)."""

    res = solve_joints(markers, markerset, static, up=up)
    return Motion(joints=res.joints, fps=markers.rate, name=Path(markers.source).stem, source=markers.source)


def needs_static(markers: Markers, markerset=None) -> bool:
    """Whether some joint of this trial would be found by a cluster way (needs a static trial)."""
    markers = unprefixed(markers)
    ms = detect_markerset(markers) if markerset is None else load_markerset(markerset)
    have = set(markers.names)
    for ways in ms.joints.values():
        for way in ways:
            if "cluster" in way:
                if sum(m in have for m in ms.segments[way["cluster"]]) >= 3:
                    return True
            elif all(m in have for m in _way_markers(way)):
                break
    return False
