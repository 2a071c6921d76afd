"""Marker-set descriptions: which markers a set has and how each joint is found from them.

A marker set is a TOML file (`load_markerset`; one ships per known set in
``markersets/``).  For each joint of the body model it lists ways of finding it, the
first whose markers the trial has being used (`marker_joints`):

- ``marker = "R.Wrist"``: the joint is at a marker;
- ``mean = [...]`` / ``midpoint = [a, b]``: the centroid of markers (lateral and
  medial knee markers: the knee);
- ``regression = "harrington2007"`` or ``"bell1990"`` (hips only, `REGRESSIONS`), with
  ``asis = [right, left]`` and ``psis = [right, left]`` or ``sacrum = "S2"``: the hip
  joint centre from the pelvis markers (`joint_centres.hip_regression`);
  ``"davis1991"``, Plug-in Gait's, also needs the subject's leg lengths (a C3D's
  LLEGLENGTH and RLEGLENGTH, `markers.Markers.params`; without them the next way is
  tried) (`joint_centres.davis_hip`);
- ``chord = "LKNE"`` with ``wand = "LTHI"``, ``proximal = "l_hip"`` and ``width =
  "LKNEEWIDTH"``: Plug-in Gait's chord function (`joint_centres.chord_joint`), the joint
  centre half the joint's width plus a marker radius medial of the marker, in the plane
  of the marker, the wand and the proximal joint (found before it), at a right angle
  between them; the width is the subject parameter of that name (without it the next
  way is tried, unless ``estimate = {along = ["LKNE", "LANK"], ratio = 0.29}`` gives
  the distance of the lateral and medial markers' centres as that share of the median
  distance between two markers: `joint_centres.estimated_half_width`);
- ``lateral = "LKNE"`` with ``along = ["LKNE", "LANK"]``, ``across = ["RASI",
  "LASI"]`` and ``ratio = 0.29``: a lateral landmark alone, the joint centre moved
  medially by the estimated half width, along the right-left axis of ``across``
  (right marker first) made perpendicular to the segment axis ``along``
  (`joint_centres.lateral_joint`);
- ``plugin_gait = "shoulder"`` (``"elbow"``, ``"wrist"``; on that joint): Plug-in Gait's
  construction of the arm's joint centres from its own marker names (CLAV, C7, STRN,
  T10, SHO, ELB, WRA, WRB of the joint's side) and the subject's shoulder offset, elbow
  and wrist widths (`joint_centres.pig_arm`; without them the next way is tried);
- ``cluster = "r_thigh"`` with ``static = {way}``: the joint found by ``static`` in the
  static calibration trial, fixed in the frame of a segment's marker cluster (the
  ``segments`` table names each cluster's markers), for walking trials that carry only
  clusters.

``detect`` lists the markers whose presence identifies the set (`detect_markersets`).
The pelvis and neck are the midpoints of the hips and of the shoulders, never found
from markers.
"""

from __future__ import annotations

import os
import warnings
from importlib import resources
from pathlib import Path
from typing import NamedTuple

from aspace_jax.core import body
from aspace_jax.core.files import read_toml
from aspace_jax.io.mocap.landmarks import key as label_key
from aspace_jax.io.mocap.landmarks import sided
from aspace_jax.io.mocap.markers import Markers, unprefixed

#: regressions of the hip joint centre (`joint_centres.hip_regression`)
REGRESSIONS = ("harrington2007", "bell1990", "davis1991")

_WAY_KINDS = ("marker", "mean", "midpoint", "regression", "chord", "lateral", "plugin_gait", "cluster")
_CHORD_KEYS = {"wand", "proximal", "width", "estimate"}
_LATERAL_KEYS = {"along", "across", "ratio"}


class MarkerSet(NamedTuple):
    """A marker-set description: name, description, citation, detect (markers whose
    presence identifies the set), segments (cluster name -> markers), joints (body
    joint -> ways, each a dict; module docstring), source (the TOML file),
    segment_words (cluster name -> (side letter, words): the trial's other markers of
    that side named so also belong to the cluster, `cluster_markers`)."""

    name: str
    description: str
    citation: str
    detect: tuple[str, ...]
    segments: dict
    joints: dict
    source: str
    segment_words: dict = {}


def _check_names(where: str, way: dict, key: str, n: int | None = None) -> None:
    """ValueError unless ``way[key]`` is a list of ``n`` (None: one or more) marker names."""
    v = way.get(key)
    if (
        not isinstance(v, list)
        or not v
        or not all(isinstance(x, str) and x for x in v)
        or (n is not None and len(v) != n)
    ):
        raise ValueError(f"{where}: {key}: expected a list of {n or 'one or more'} marker names, got {v!r}")


def _check_ratio(where: str, table: dict) -> None:
    """ValueError unless ``table`` has ``along`` (two marker names) and ``ratio`` in (0, 1)."""
    _check_names(where, table, "along", 2)
    r = table.get("ratio")
    if isinstance(r, bool) or not isinstance(r, (int, float)) or not 0.0 < r < 1.0:
        raise ValueError(f"{where}: ratio: expected a number between 0 and 1, got {r!r}")


def _check_chord_or_lateral(where: str, joint: str, way: dict, nested: bool) -> None:
    """The keys of a chord way (and its width ``estimate``) or of a lateral way."""
    kind = "chord" if "chord" in way else "lateral"
    if kind == "chord":
        if nested:
            raise ValueError(f"{where}: a static way cannot be a chord (it builds on joints the static trial lacks)")
        for key in ("chord", "wand", "width"):
            if not (isinstance(way.get(key), str) and way[key]):
                what = "the name of a subject parameter" if key == "width" else "a marker name"
                raise ValueError(f"{where}: {key}: expected {what}, got {way.get(key)!r}")
        prox = way.get("proximal")
        # the pelvis and neck are the hips' and shoulders' midpoints, found after the others
        before = [j for j in body.JOINTS[: body.JOINT_INDEX[joint]] if j not in ("pelvis", "neck")]
        if prox not in before:
            raise ValueError(
                f"{where}: proximal: expected a joint found before {joint} ({', '.join(before)}), got {prox!r}"
            )
    if kind == "chord" and "estimate" in way:
        est = way["estimate"]
        if not isinstance(est, dict) or set(est) != {"along", "ratio"}:
            raise ValueError(f"{where}: estimate: expected {{along = [a, b], ratio = r}}, got {est!r}")
        _check_ratio(f"{where}: estimate", est)
    if kind == "lateral":
        if not (isinstance(way["lateral"], str) and way["lateral"]):
            raise ValueError(f"{where}: lateral: expected a marker name, got {way['lateral']!r}")
        if joint[:2] not in ("l_", "r_"):
            raise ValueError(f"{where}: lateral: gives a joint of one side, not {joint}")
        _check_names(where, way, "across", 2)
        _check_ratio(where, way)


def _check_way(src, joint, k, way, segments, nested=False):
    """ValueError naming ``joints.<joint>[k]`` unless ``way`` is one well-formed way."""
    where = f"{src}: joints.{joint}[{k}]" + (".static" if nested else "")
    if not isinstance(way, dict):
        raise ValueError(f"{where}: expected a table (one of {', '.join(_WAY_KINDS)})")
    kinds = [w for w in _WAY_KINDS if w in way]
    if len(kinds) != 1:
        # a misspelt kind (markr = "LKNE") is the usual cause of none: name what is there
        known = {"note", "asis", "psis", "sacrum", "static"} | _CHORD_KEYS | _LATERAL_KEYS
        unknown = sorted(set(way) - set(_WAY_KINDS) - known)
        got = ", ".join(kinds) or "none" + (f" (unknown key(s) {', '.join(unknown)})" if unknown else "")
        raise ValueError(f"{where}: expected exactly one of {', '.join(_WAY_KINDS)}, got {got}")
    kind = kinds[0]
    allowed = (
        {kind, "note"}
        | ({"asis", "psis", "sacrum"} if kind == "regression" else set())
        | ({"static"} if kind == "cluster" else set())
        | (_CHORD_KEYS if kind == "chord" else set())
        | (_LATERAL_KEYS if kind == "lateral" else set())
    )
    extra = sorted(set(way) - allowed)
    if extra:
        raise ValueError(f"{where}: unknown key(s) {', '.join(extra)} for a {kind} way")

    if kind == "marker" and not (isinstance(way["marker"], str) and way["marker"]):
        raise ValueError(f"{where}: marker: expected a marker name, got {way['marker']!r}")
    if kind == "mean":
        _check_names(where, way, "mean")
    if kind == "midpoint":
        _check_names(where, way, "midpoint", 2)
    if kind == "regression":
        if joint not in ("l_hip", "r_hip"):
            raise ValueError(f"{where}: regression: the regressions give hip joint centres, not {joint}")
        if way["regression"] not in REGRESSIONS:
            raise ValueError(f"{where}: regression: unknown {way['regression']!r} (expected {', '.join(REGRESSIONS)})")
        _check_names(where, way, "asis", 2)
        if ("psis" in way) == ("sacrum" in way):
            raise ValueError(f'{where}: regression: give psis = [right, left] or sacrum = "…", one of them')
        if "psis" in way:
            _check_names(where, way, "psis", 2)
        elif not (isinstance(way["sacrum"], str) and way["sacrum"]):
            raise ValueError(f"{where}: sacrum: expected a marker name, got {way['sacrum']!r}")
    if kind in ("chord", "lateral"):
        _check_chord_or_lateral(where, joint, way, nested)
    if kind == "plugin_gait":
        part = joint[2:]
        if part not in ("shoulder", "elbow", "wrist"):
            raise ValueError(f"{where}: plugin_gait: gives the shoulders, elbows and wrists, not {joint}")
        if way["plugin_gait"] != part:
            raise ValueError(f'{where}: plugin_gait: on joints.{joint} it is "{part}", got {way["plugin_gait"]!r}')
        if nested:
            raise ValueError(f"{where}: a static way cannot be plugin_gait")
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


def _parse_segments(segments, src: str) -> tuple[dict, dict]:
    """``[segments]``: (name -> markers, name -> (side, words)) from ``name = [markers]``
    or ``name = {markers = [...], words = [...], side = "L"}`` tables."""
    if not isinstance(segments, dict):
        raise ValueError(f"{src}: segments: expected a table of name = [markers]")
    names, words = {}, {}
    for s, seg in segments.items():
        if isinstance(seg, dict):
            extra = sorted(set(seg) - {"markers", "words", "side", "note"})
            listed, ws, side = seg.get("markers", []), seg.get("words"), seg.get("side")
            if extra or side not in ("L", "R") or not isinstance(ws, list) or not ws:
                raise ValueError(
                    f'{src}: segments.{s}: expected {{markers = [...], words = [...], side = "L" or "R"}}, got {seg!r}'
                )
            if not all(isinstance(w, str) and w.isalnum() for w in ws) or not all(
                isinstance(m, str) and m for m in listed
            ):
                raise ValueError(f"{src}: segments.{s}: words must be letters and digits, markers names, got {seg!r}")
            names[s], words[s] = tuple(listed), (side, tuple(w.lower() for w in ws))
        elif isinstance(seg, list) and len(seg) >= 3 and all(isinstance(m, str) and m for m in seg):
            names[s] = tuple(seg)
        else:
            raise ValueError(f"{src}: segments.{s}: expected a list of at least 3 marker names, got {seg!r}")
    return names, words


def cluster_markers(ms: MarkerSet, segment: str, names) -> tuple[str, ...]:
    """The markers of a cluster in a trial with marker ``names``: those the set lists
    that the trial has, then the trial's markers of the segment's side named by one of
    its words (a word, or a word and a number: ``thigh`` takes ``R.Thigh.Front`` and
    ``r_thigh2``, ``tb`` takes ``RTB1``), in the trial's order."""
    have = set(names)
    out = [m for m in ms.segments[segment] if m in have]
    if segment in ms.segment_words:
        side, ws = ms.segment_words[segment]
        out += [n for n in names if n not in out and _named_by(n, side, ws)]
    return tuple(out)


def _named_by(label: str, side: str, ws) -> bool:
    """Whether a label is of ``side`` and its first word (after the side) is one of
    ``ws``, alone or followed by a number."""
    label_side, parts = sided(label)
    if not label_side and parts and parts[0][:1] in ("l", "r"):
        label_side, parts = parts[0][0].upper(), [parts[0][1:]] + parts[1:]  # glued: RTB1
    return bool(parts) and label_side == side and any(parts[0].rstrip("0123456789") == w for w in ws)


def parse_markerset(table: dict, src: str) -> MarkerSet:
    """A `MarkerSet` from a parsed TOML table; ValueError naming ``src`` and the key."""
    allowed = {"name", "description", "citation", "detect", "segments", "joints"}
    extra = sorted(set(table) - allowed)
    if extra:
        raise ValueError(f"{src}: unknown key(s) {', '.join(extra)} (expected {', '.join(sorted(allowed))})")
    name = table.get("name", Path(src).stem)
    segments, words = _parse_segments(table.get("segments", {}), src)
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
        # a Plug-in Gait construction reads the markers of its joint's side
        out[j] = tuple(w | {"side": j[0].upper()} if "plugin_gait" in w else w for w in ways)
    detect = table.get("detect", [])
    if not isinstance(detect, list) or not all(isinstance(m, str) for m in detect):
        raise ValueError(f"{src}: detect: expected a list of marker names")
    return MarkerSet(
        str(name),
        str(table.get("description", "")),
        str(table.get("citation", "")),
        tuple(detect),
        segments,
        out,
        src,
        words,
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
    return parse_markerset(read_toml(p, "marker set"), str(p))


def detect_markersets(markers: Markers) -> list[MarkerSet]:
    """The shipped marker sets whose ``detect`` markers the trial all has, by exact
    label or by anatomical landmark (`landmarks.key`: ``L.ASIS`` is ``LASI``), those
    with most such markers first; ValueError listing the markers and the nearest set
    when none.  (`marker_joints.choose_markerset` picks among them.)"""
    names = unprefixed(markers).names
    have = set(names) | {label_key(n) for n in names}

    def present(m: str) -> bool:
        return m in have or label_key(m) in have

    sets = [load_markerset(p) for p in shipped_markersets().values()]
    full = [s for s in sets if s.detect and all(present(m) for m in s.detect)]
    if full:
        return sorted(full, key=lambda s: -len(s.detect))
    near = max(sets, key=lambda s: sum(map(present, s.detect)) / max(len(s.detect), 1))
    lack = [m for m in near.detect if not present(m)]
    raise ValueError(
        f"{markers.source}: no shipped marker set ({', '.join(s.name for s in sets)}) matches; the "
        f"nearest, {near.name}, lacks {', '.join(lack)}. Markers in the file: "
        f"{', '.join(markers.names)}. Pass a marker-set TOML (markerset=FILE.toml)"
    )


#: the markers and the subject parameter of each Plug-in Gait arm construction
#: (`joint_centres.pig_arm`), "{s}" the side's letter
PIG_ARM = {
    "shoulder": (("CLAV", "C7", "STRN", "T10", "{s}SHO"), "{s}SHOULDEROFFSET"),
    "elbow": (("{s}ELB", "{s}WRA", "{s}WRB"), "{s}ELBOWWIDTH"),
    "wrist": (("{s}WRA", "{s}WRB"), "{s}WRISTWIDTH"),
}


def pig_markers(part: str, side: str) -> list[str]:
    """The markers of a Plug-in Gait arm construction ('shoulder', 'elbow', 'wrist') of a
    side ('L', 'R')."""
    return [m.format(s=side) for m in PIG_ARM[part][0]]


def way_markers(way) -> list[str]:
    """The markers a way reads (a cluster way: none of its own; `cluster_markers`)."""
    if "marker" in way:
        return [way["marker"]]
    if "mean" in way:
        return list(way["mean"])
    if "midpoint" in way:
        return list(way["midpoint"])
    if "regression" in way:
        return list(way["asis"]) + (list(way["psis"]) if "psis" in way else [way["sacrum"]])
    if "chord" in way:
        return [way["chord"], way["wand"]] + list(way.get("estimate", {}).get("along", ()))
    if "lateral" in way:
        return [way["lateral"]] + list(way["along"]) + list(way["across"])
    if "plugin_gait" in way:
        return pig_markers(way["plugin_gait"], way["side"])
    return []


def set_marker_names(ms) -> list[str]:
    """Every marker name a marker set mentions (detect, segments, ways), in order, once."""
    names = list(ms.detect) + [m for seg in ms.segments.values() for m in seg]
    for ways in ms.joints.values():
        for way in ways:
            names += way_markers(way) + (way_markers(way["static"]) if "static" in way else [])
    return list(dict.fromkeys(names))


def in_set_names(markers: Markers, ms) -> tuple[Markers, dict]:
    """The markers with their labels spelt as the marker set spells them, where both
    name the same anatomical landmark (`landmarks.landmark`: ``L.Knee`` in the file,
    ``LKNE`` in the set) or differ only in how they are written (`landmarks.key`:
    ``r_sh2`` and ``R.SH2``).  -> (markers, {set name: file label} of the labels read so).

    A set name the file has exactly keeps that marker; a landmark that two of the
    file's labels name (``LKNE`` and ``L_Knee`` where the set says ``L.Knee``) is left
    unread, with a warning, rather than one chosen."""
    have, wanted = set(markers.names), set_marker_names(ms)
    by_landmark: dict[str, list[str]] = {}
    for n in markers.names:
        if n not in wanted:  # a label the set itself names stays what it is
            by_landmark.setdefault(label_key(n), []).append(n)
    rename, taken = {}, set()
    for name in wanted:
        if name in have:
            continue
        labels = [n for n in by_landmark.get(label_key(name), ()) if n not in taken]
        # "Matt:LANK" is LANK though "Matt:LMAL" reads as the same landmark
        labels = [n for n in labels if n.rsplit(":", 1)[-1] == name] or labels
        if len(labels) > 1:
            # stacklevel 1: one warning however many times a trial is matched to the set
            warnings.warn(f"{markers.source}: {', '.join(labels)} could each be {name}; none is read so", stacklevel=1)
        elif labels:
            rename[labels[0]] = name
            taken.add(labels[0])
    if not rename:
        return markers, {}
    names = tuple(rename.get(n, n) for n in markers.names)
    return markers._replace(names=names), {v: k for k, v in rename.items()}
