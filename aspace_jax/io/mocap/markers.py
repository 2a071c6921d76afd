"""Marker trajectories: TRC and C3D files read into `Markers`, positions in metres.

`load_markers` reads OpenSim's TRC text format (strictly: the header fields, one X/Y/Z
triple per marker, three empty cells for a missing marker) or a C3D file (through the
optional ``c3d`` package).  The marker set that names what the markers are is
`marker_set`; the joints found from them, `marker_joints`.
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

from aspace_jax.io.mocap import conventions
from aspace_jax.io.text import ABSURD, NON_NUMERIC, cut_hint, number, parse_number, read_lines

#: header fields a TRC file must give (line 2 names them, line 3 their values)
TRC_REQUIRED = ("DataRate", "NumFrames", "NumMarkers", "Units")


class Markers(NamedTuple):
    """Marker trajectories: positions (T,M,3) metres in the lab frame (NaN: missing),
    names (M,), rate (frames/s), units (the file's unit name), source (the file),
    params (the subject's measurements a C3D file carries in its PROCESSING group, name
    -> number as written, mm for lengths: Plug-in Gait's LLEGLENGTH, LKNEEWIDTH, …; empty
    for TRC)."""

    positions: np.ndarray
    names: tuple[str, ...]
    rate: float
    units: str
    source: str
    params: dict = {}  # (never changed in place: a new dict per file read)


# ---------------------------------------------------------------- TRC


class _TrcHeader(NamedTuple):
    """The TRC header's values: rate (frames/s), frame and marker counts, the unit name
    and metres per unit, the marker names."""

    rate: float
    n_frames: int
    n_markers: int
    unit: str
    scale: float
    names: tuple


def _trc_header(path: str, lines: list) -> _TrcHeader:
    """The five header lines of a TRC file (`read_trc`)."""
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
    rate = number(path, 3, "DataRate", head["DataRate"])
    if not rate > 0:
        raise ValueError(
            f"{path}:3: DataRate: must be a positive number of frames per second, got {head['DataRate']!r}"
        )
    n_frames = number(path, 3, "NumFrames", head["NumFrames"], int)
    n_markers = number(path, 3, "NumMarkers", head["NumMarkers"], int)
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
    # some exporters (AddBiomechanics) leave line 5 empty: the columns keep the format's
    # X/Y/Z order; labels that are there must all be
    if labels and len(labels) != 3 * n_markers:
        raise ValueError(
            f"{path}:5: coordinate labels: expected {3 * n_markers} (X1 Y1 Z1 … for "
            f"{n_markers} markers), got {len(labels)}"
        )
    return _TrcHeader(rate, n_frames, n_markers, unit, scale, names)


def _trc_rows(path: str, lines: list, head: _TrcHeader) -> list:
    """The frame lines after the header as (line number, cells): tab- or
    space-separated, trailing empty cells dropped, blank lines only at the end."""
    n_markers = head.n_markers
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
    if not rows:
        raise ValueError(f"{path}:6: frames: no frame lines (the header's NumFrames says {head.n_frames})")
    if len(rows) != head.n_frames:
        # real files disagree with their headers (an exporter that counted before
        # trimming): the frame lines are what there is; a cut mid-line is refused above
        warnings.warn(
            f"{path}:{rows[-1][0]}: header NumFrames (line 3) says {head.n_frames} but the file has "
            f"{len(rows)} frame lines: reading the {len(rows)}"
            + (" (file truncated?)" if len(rows) < head.n_frames else ""),
            stacklevel=3,
        )
    return rows


def _trc_positions(path: str, lines: list, head: _TrcHeader, rows: list) -> np.ndarray:
    """Marker positions (T,M,3) in file units (NaN: missing) of the frame rows, whose
    Frame# must count up by one and whose Time must follow DataRate."""
    rate, n_markers, names = head.rate, head.n_markers, head.names
    pos = np.full((head.n_frames, n_markers, 3), np.nan)
    first = None
    t0 = None
    for i, (lineno, cells) in enumerate(rows):
        num = number(path, lineno, "Frame#", cells[0], int)
        if first is None:
            first = num
        elif num != first + i:
            raise ValueError(f"{path}:{lineno}: Frame#: expected {first + i}, got {num}")
        t = number(path, lineno, "Time", cells[1])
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
                v, fault = parse_number(c)
                if fault is not None:
                    why = (
                        cut_hint(lines, lineno) if fault == NON_NUMERIC else " (a missing marker is three empty cells)"
                    )
                    raise ValueError(f"{path}:{lineno}: marker {names[m]} {'XYZ'[k]}: {fault} value {c!r}{why}")
                pos[i, m, k] = v
    return pos


def read_trc(path: str | os.PathLike) -> Markers:
    """Parse a TRC file (module docstring).  ValueError naming file, line and field for
    a missing or inconsistent header field, a wrong cell count, a non-numeric or
    non-finite value (a missing marker is three empty cells, not NaN), a partly empty
    triple, frame numbers or times out of step, or no frame line.  Frame lines more or
    fewer than the header's NumFrames are read as they are, with a warning."""
    path = str(path)
    lines = read_lines(path)
    while lines and not lines[-1].strip():
        lines.pop()
    head = _trc_header(path, lines)
    rows = _trc_rows(path, lines, head)
    pos = _trc_positions(path, lines, head._replace(n_frames=len(rows)), rows)
    return Markers(pos * head.scale, head.names, float(head.rate), head.unit, path)


# ---------------------------------------------------------------- C3D

_C3D_PATCH = threading.Lock()  # one read at a time while the parameter rule is relaxed


@contextlib.contextmanager
def _first_of_duplicate_parameters(c3d_module, skipped: list):
    """While reading, a parameter that a group already holds keeps its first value and
    the repeat is recorded in ``skipped`` as (name, whether its value differs).  Vicon
    Nexus writes some parameters twice (PROCESSING:BODYMASS in Plug-in Gait trials),
    which the ``c3d`` package refuses with a KeyError; the pure-Python reader is kept
    (no compiled dependency for one rule) and this rule relaxed around it."""
    group = c3d_module.c3d.Group
    original = group.add_param

    def add_param(self, name, **kwargs):
        if isinstance(name, str) and name.upper() in self._params:
            first, again = self._params[name.upper()], c3d_module.c3d.Param(name.upper(), self._dtypes, **kwargs)
            skipped.append((name.upper(), first.bytes_value != again.bytes_value))
            return None
        return original(self, name, **kwargs)

    with _C3D_PATCH:
        group.add_param = add_param
        try:
            yield
        finally:
            group.add_param = original


def _processing_numbers(reader) -> dict:
    """The single numbers of a C3D's PROCESSING group (where Vicon keeps the subject's
    measurements), name -> float; an empty dict without the group."""
    group = reader.get("PROCESSING")
    if group is None:
        return {}
    out = {}
    for name, par in group.param_items():
        if par.dimensions in ([], [1]) and par.bytes_per_element in (2, 4) and par.total_bytes in (2, 4):
            v = float(par.float_value if par.bytes_per_element == 4 else par.int16_value)
            if math.isfinite(v):
                out[name.upper()] = v
    return out


def read_c3d(path: str | os.PathLike) -> Markers:
    """Read the 3D points of a C3D file with the ``c3d`` package (pip install
    'aspace_jax[c3d]'); points flagged invalid (negative residual) are missing.  A
    parameter written twice keeps its first value, with a warning.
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

    frames, repeated = [], []
    try:
        with open(path, "rb") as fh, warnings.catch_warnings(), _first_of_duplicate_parameters(c3d, repeated):
            warnings.simplefilter("ignore")  # the package warns about files without analog data
            reader = c3d.Reader(fh)
            labels = tuple(s.strip() for s in reader.point_labels)
            rate = float(reader.point_rate)
            par = reader.get("POINT:UNITS")
            units = (par.string_value.strip() if par is not None else "") or "mm"  # C3D's default unit
            n_expected = reader.last_frame - reader.first_frame + 1
            params = _processing_numbers(reader)
            for _, points, _ in reader.read_frames(copy=True, check_nan=False):
                frames.append(points)
    except Exception as exc:  # the package raises many kinds on a corrupt file; all mean unreadable
        where = f" frame {len(frames) + 1}" if frames else ""
        raise ValueError(f"{path}: C3D{where}: unreadable ({type(exc).__name__}: {exc})") from None
    if repeated:
        differ = sorted({n for n, d in repeated if d})
        warnings.warn(
            f"{path}: C3D: {len(repeated)} parameter(s) written twice ({', '.join(n for n, _ in repeated[:3])}"
            f"{', …' if len(repeated) > 3 else ''}); the first value of each is kept"
            + (f" (the second differs for {', '.join(differ)})" if differ else ""),
            stacklevel=2,
        )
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
    xyz, labels = _drop_empty_duplicates(path, xyz, labels)
    return Markers(xyz * scale, labels, rate, unit, path, params)


def _drop_empty_duplicates(path: str, xyz, labels: tuple):
    """A label the file names more than once keeps its one copy with data: copies that
    are missing in every frame are dropped, with a warning (c3d.org's sample 10 lists
    four knee and ankle labels a second time, empty).  ValueError when two copies hold
    data (which is the marker is then not known)."""
    dup = sorted({n for n in labels if labels.count(n) > 1})
    if not dup:
        return xyz, labels
    has_data = np.isfinite(xyz).all(axis=-1).any(axis=0)
    keep = np.ones(len(labels), bool)
    for name in dup:
        copies = [i for i, n in enumerate(labels) if n == name]
        full = [i for i in copies if has_data[i]]
        if len(full) > 1:
            raise ValueError(
                f"{path}: C3D: POINT:LABELS names {name} {len(copies)} times, {len(full)} of them with data "
                f"(points {', '.join(str(i + 1) for i in full)}): which is the marker is not known"
            )
        for i in copies:
            keep[i] = i == (full[0] if full else copies[0])
    warnings.warn(
        f"{path}: C3D: POINT:LABELS names {', '.join(dup)} more than once; the copies missing in every "
        f"frame are dropped",
        stacklevel=3,
    )
    return xyz[:, keep], tuple(n for n, k in zip(labels, keep) if k)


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


def unprefixed(markers: Markers) -> Markers:
    """The markers with a subject prefix shared by every label removed ("Sub01:LASI" ->
    "LASI", as Vicon Nexus writes C3D labels); unchanged otherwise."""
    heads = {n.rsplit(":", 1)[0] for n in markers.names if ":" in n}
    if len(heads) != 1 or not all(":" in n for n in markers.names):
        return markers
    names = tuple(n.rsplit(":", 1)[1] for n in markers.names)
    return markers._replace(names=names) if len(set(names)) == len(names) else markers
