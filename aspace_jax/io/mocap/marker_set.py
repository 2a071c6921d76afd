"""Marker-set descriptions: which markers a set has and how each joint is found from them.

A marker set is a TOML file (`load_markerset`; one ships per known set in
``markersets/``).  For each joint of the body model it lists ways of finding it, the
first whose markers the trial has being used (`marker_joints`):

- ``marker = "R.Wrist"``: the joint is at a marker;
- ``mean = [...]`` / ``midpoint = [a, b]``: the centroid of markers (lateral and
  medial knee markers: the knee);
- ``regression = "harrington2007"`` or ``"bell1990"`` (hips only, `REGRESSIONS`), with
  ``asis = [right, left]`` and ``psis = [right, left]`` or ``sacrum = "S2"``: the hip
  joint centre from the pelvis markers (`marker_joints.hip_regression`);
  ``"davis1991"``, Plug-in Gait's, also needs the subject's leg lengths (a C3D's
  LLEGLENGTH and RLEGLENGTH, `markers.Markers.params`; without them the next way is
  tried) (`marker_joints.davis_hip`);
- ``chord = "LKNE"`` with ``wand = "LTHI"``, ``proximal = "l_hip"`` and ``width =
  "LKNEEWIDTH"``: Plug-in Gait's chord function (`marker_joints.chord_joint`), the joint
  centre half the joint's width plus a marker radius medial of the marker, in the plane
  of the marker, the wand and the proximal joint (found before it), at a right angle
  between them; the width is the subject parameter of that name (without it the next
  way is tried);
- ``plugin_gait = "shoulder"`` (``"elbow"``, ``"wrist"``; on that joint): Plug-in Gait's
  construction of the arm's joint centres from its own marker names (CLAV, C7, STRN,
  T10, SHO, ELB, WRA, WRB of the joint's side) and the subject's shoulder offset, elbow
  and wrist widths (`marker_joints.pig_arm`; without them the next way is tried);
- ``cluster = "r_thigh"`` with ``static = {way}``: the joint found by ``static`` in the
  static calibration trial, fixed in the frame of a segment's marker cluster (the
  ``segments`` table names each cluster's markers), for walking trials that carry only
  clusters.

``detect`` lists the markers whose presence identifies the set (`detect_markerset`).
The pelvis and neck are the midpoints of the hips and of the shoulders, never found
from markers.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path
from typing import NamedTuple

from aspace_jax.core import body
from aspace_jax.core.files import read_toml
from aspace_jax.io.mocap.markers import Markers, unprefixed

#: regressions of the hip joint centre (`marker_joints.hip_regression`)
REGRESSIONS = ("harrington2007", "bell1990", "davis1991")

_WAY_KINDS = ("marker", "mean", "midpoint", "regression", "chord", "plugin_gait", "cluster")
_CHORD_KEYS = {"wand", "proximal", "width"}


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


def _check_way(src, joint, k, way, segments, nested=False):
    """ValueError naming ``joints.<joint>[k]`` unless ``way`` is one well-formed way."""
    where = f"{src}: joints.{joint}[{k}]" + (".static" if nested else "")
    if not isinstance(way, dict):
        raise ValueError(f"{where}: expected a table (one of {', '.join(_WAY_KINDS)})")
    kinds = [w for w in _WAY_KINDS if w in way]
    if len(kinds) != 1:
        # a misspelt kind (markr = "LKNE") is the usual cause of none: name what is there
        unknown = sorted(set(way) - set(_WAY_KINDS) - {"note", "asis", "psis", "sacrum", "static"} - _CHORD_KEYS)
        got = ", ".join(kinds) or "none" + (f" (unknown key(s) {', '.join(unknown)})" if unknown else "")
        raise ValueError(f"{where}: expected exactly one of {', '.join(_WAY_KINDS)}, got {got}")
    kind = kinds[0]
    allowed = (
        {kind, "note"}
        | ({"asis", "psis", "sacrum"} if kind == "regression" else set())
        | ({"static"} if kind == "cluster" else set())
        | (_CHORD_KEYS if kind == "chord" else set())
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
    return parse_markerset(read_toml(p, "marker set"), str(p))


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
        f"{', '.join(markers.names)}. Pass a marker-set TOML (markerset=FILE.toml)"
    )
