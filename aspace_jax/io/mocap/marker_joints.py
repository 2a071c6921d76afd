"""Joint centres from markers: the 15 joints of the body model from a marker trial and
its marker set (`marker_set`; the ways of finding each joint are described there).

- a marker, a mean or midpoint of markers: their positions, frame by frame;
- a hip regression, Plug-in Gait's hip, chord function and upper body: `joint_centres`;
- a cluster: the joint found in the static calibration trial, fixed in the frame of the
  segment's marker cluster (a least-squares rigid fit of the cluster's static shape to
  each frame, `rigid_fit`, Söderkvist & Wedin 1993).

A joint the markers cannot give (no head markers) is NaN and listed as missing; it is
never guessed.  The pelvis and neck are the midpoints of the hips and of the shoulders,
as for the other motion files.  The joints come out in the Y-up world frame (a Z-up lab,
as C3D files often are, is turned; given or inferred as for BVH, `conventions`).
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

from aspace_jax.core import body
from aspace_jax.io.mocap import conventions
from aspace_jax.io.mocap.frames import Motion
from aspace_jax.io.mocap.joint_centres import (
    chord_joint,
    davis_hip,
    estimated_half_width,
    hip_regression,
    lateral_joint,
    marker_at,
    marker_radius_mm,
    pig_arm,
)
from aspace_jax.io.mocap.marker_set import (
    PIG_ARM,
    cluster_markers,
    detect_markersets,
    in_set_names,
    load_markerset,
    pig_markers,
    way_markers,
)
from aspace_jax.io.mocap.markers import Markers, unprefixed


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
    labels: dict = {}  # the set's marker name -> the file's label it was read from (`in_set_names`)


def _lacking(way, have, params, ms, joint: str) -> str:
    """A way that cannot be used and what it lacks: markers, subject parameters, the
    joints it builds on (as missing too)."""
    if "cluster" in way:
        present = len(cluster_markers(ms, way["cluster"], sorted(have)))
        return f"{_describe(way)}: has {present} of its markers, needs 3"
    absent = [m for m in way_markers(way) if m not in have] + _params_missing(way, params)
    what = ", ".join(absent) if absent else f"the {', '.join(_needs_joints(way, joint))}"
    return f"{_describe(way)}: lacks {what}"


def _needs_joints(way, joint: str) -> list[str]:
    """The joints a way builds on (found before it)."""
    if "chord" in way:
        return [way["proximal"]]
    if way.get("plugin_gait") in ("elbow", "wrist"):
        return [joint[:2] + ("shoulder" if way["plugin_gait"] == "elbow" else "elbow")]
    return []


def _usable(way, have, params) -> bool:
    """Whether a non-cluster way has its markers (``have``, a set of names) and subject
    parameters."""
    return all(m in have for m in way_markers(way)) and not _params_missing(way, params)


def _params_missing(way, params) -> list[str]:
    """The subject parameters a way needs that the trial does not carry."""
    if way.get("regression") == "davis1991":
        return [p for p in ("LLEGLENGTH", "RLEGLENGTH") if not params.get(p)]
    if "chord" in way:
        return [] if params.get(way["width"]) or "estimate" in way else [way["width"]]
    if "plugin_gait" in way:
        name = PIG_ARM[way["plugin_gait"]][1].format(s=way["side"])
        return [] if params.get(name) else [name]
    return []


def _chord_delta(way, markers: Markers) -> tuple[float, bool]:
    """(a chord's distance from its marker to the joint centre (m), whether the width was
    estimated): half the subject's width plus a marker radius, else the estimate."""
    if markers.params.get(way["width"]):
        return (0.5 * float(markers.params[way["width"]]) + marker_radius_mm(markers.params)) / 1000.0, False
    est = way["estimate"]
    return estimated_half_width(*(marker_at(markers, m) for m in est["along"]), est["ratio"]), True


def _estimate_note(way, markers: Markers) -> str:
    """What an estimated width came to, for the joint's description ('' when none)."""
    if "lateral" in way:
        half = estimated_half_width(*(marker_at(markers, m) for m in way["along"]), way["ratio"])
    elif "chord" in way:
        half, estimated = _chord_delta(way, markers)
        if not estimated:
            return ""
    else:
        return ""
    return f" (estimated: the centre {half * 1000:.0f} mm medial of the marker)"


def _eval(way, markers: Markers, joint: str, found=None):
    """Positions (T,3) of a non-cluster way on a trial that has its markers and
    parameters; found: the joints (T,15,3) found so far (a chord's proximal joint)."""
    if "marker" in way:
        return marker_at(markers, way["marker"]).copy()
    if "mean" in way or "midpoint" in way:
        return np.mean([marker_at(markers, m) for m in way_markers(way)], axis=0)
    if "plugin_gait" in way:
        return pig_arm(way["plugin_gait"], way["side"], markers, found)
    if "chord" in way:
        delta = _chord_delta(way, markers)[0]
        prox = found[:, body.JOINT_INDEX[way["proximal"]]]
        return chord_joint(marker_at(markers, way["wand"]), prox, marker_at(markers, way["chord"]), delta)
    if "lateral" in way:
        half = estimated_half_width(*(marker_at(markers, m) for m in way["along"]), way["ratio"])
        right, left = (marker_at(markers, m) for m in way["across"])
        top, bottom = (marker_at(markers, m) for m in way["along"])
        side = "left" if joint.startswith("l_") else "right"
        return lateral_joint(marker_at(markers, way["lateral"]), right, left, top, bottom, half, side)
    ar, al = (marker_at(markers, m) for m in way["asis"])
    back = (
        0.5 * (marker_at(markers, way["psis"][0]) + marker_at(markers, way["psis"][1]))
        if "psis" in way
        else marker_at(markers, way["sacrum"])
    )
    side = "right" if joint == "r_hip" else "left"
    if way["regression"] == "davis1991":
        return davis_hip(ar, al, back, side, markers.params)
    return hip_regression(ar, al, back, side, way["regression"])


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


def _first_way(ms, joint: str, markers: Markers, static: Markers | None, out):
    """The joint by the first of its ways the trial can use.  -> (found: (positions
    (T,3), description) or None, the errors of cluster ways a given static trial cannot
    calibrate, whether a cluster way was passed over for want of a static trial).  A
    way whose result is NaN in every frame (an estimate without the frames it needs)
    is passed over too."""
    have = set(markers.names)
    unmet, skipped = [], False
    for way in ms.joints.get(joint, ()):
        if "cluster" in way:
            if len(cluster_markers(ms, way["cluster"], markers.names)) < 3:
                continue
            if static is None:
                skipped = True
                continue
            try:
                return _cluster_joint(ms, way, joint, markers, static), unmet, skipped
            except ValueError as exc:  # the static trial cannot calibrate it: try the next way
                unmet.append(exc)
        elif _usable(way, have, markers.params) and all(
            np.isfinite(out[:, body.JOINT_INDEX[j]]).any() for j in _needs_joints(way, joint)
        ):
            pos = _eval(way, markers, joint, out)
            if np.isfinite(pos).any():
                return (pos, _describe(way) + _estimate_note(way, markers)), unmet, skipped
    if skipped and not unmet:
        seg = next(w["cluster"] for w in ms.joints[joint] if "cluster" in w)
        unmet.append(
            ValueError(
                f"{markers.source}: {joint}: found by cluster {seg} calibrated on a static trial; give the static "
                "trial (static=FILE)"
            )
        )
    return None, unmet, skipped


def _cluster_joint(ms, way, joint: str, markers: Markers, static: Markers | None):
    """A joint by a cluster way: calibrated in the static trial, carried by the cluster.
    -> (positions (T,3), description); ValueError when the static trial is not given or
    cannot calibrate it."""
    seg = way["cluster"]
    if static is None:
        raise ValueError(
            f"{markers.source}: {joint}: found by cluster {seg} calibrated on a static trial "
            f"({_describe(way['static'])}); give the static trial (static=FILE)"
        )
    used = [m for m in cluster_markers(ms, seg, markers.names) if m in static.names]
    if len(used) < 3:
        raise ValueError(
            f"{static.source}: static trial has {len(used)} of the markers of cluster {seg} "
            f"({', '.join(cluster_markers(ms, seg, markers.names))}) that {markers.source} has; 3 are needed"
        )
    p, ref, spread = _calibrate(seg, used, way, joint, static)
    C = np.stack([marker_at(markers, m) for m in used], axis=1)
    R, t, rms = _cluster_track(ref, C)
    med = np.nanmedian(rms) * 1000 if np.isfinite(rms).any() else float("nan")
    how = (
        f"cluster {seg} ({', '.join(used)}), calibrated on the static trial by "
        f"{_describe(way['static'])} (static spread {spread * 1000:.1f} mm, fit rms {med:.1f} mm)"
    )
    return np.einsum("tij,j->ti", R, p) + t, how


def _calibrate(segment, markers_used, way, joint, static: Markers):
    """Position (3,) of the joint in the static cluster shape (K,3), and that shape,
    from the static trial.  -> (local (3,), ref (K,3), spread m)."""
    need = [m for m in way_markers(way["static"]) if m not in static.names]
    need += _params_missing(way["static"], static.params)
    if need:
        raise ValueError(
            f"{static.source}: static trial lacks marker(s) {', '.join(need)} needed to calibrate "
            f"{joint} (cluster {segment})"
        )
    C = np.stack([marker_at(static, m) for m in markers_used], axis=1)  # (Ts,K,3)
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
        return f"{kind} of {', '.join(way_markers(way))}"
    if "regression" in way:
        return f"{way['regression']} regression from {', '.join(way_markers(way))}" + (
            " and the leg lengths" if way["regression"] == "davis1991" else ""
        )
    if "chord" in way:
        est = way.get("estimate")
        alt = f", else {est['ratio']} × the {'-'.join(est['along'])} distance" if est else ""
        return f"chord from {way['chord']}, {way['wand']} and the {way['proximal']}, width {way['width']}{alt}"
    if "lateral" in way:
        return (
            f"{way['lateral']} alone, moved medially (across {'-'.join(way['across'])}) by "
            f"{way['ratio']}/2 × the {'-'.join(way['along'])} distance"
        )
    if "plugin_gait" in way:
        markers_, param = pig_markers(way["plugin_gait"], way["side"]), PIG_ARM[way["plugin_gait"]][1]
        return f"Plug-in Gait {way['plugin_gait']} from {', '.join(markers_)}, {param.format(s=way['side'])}"
    return f"cluster {way['cluster']}"


def solve_joints(
    markers: Markers, markerset=None, static: Markers | None = None, *, up: str | None = None
) -> MarkerJoints:
    """The 15 joints of a marker trial (`MarkerJoints`; `marker_set` for the ways).

    markerset: name, TOML path, dict or `MarkerSet` (None: `choose_markerset`); static:
    the static calibration trial (`Markers`), needed by cluster ways; up: the lab's up
    axis 'y' or 'z' (None: inferred).  Without a static trial the cluster ways give way
    to the joints' next ways (one warning names the joints); a given static trial that
    cannot calibrate a joint gives way likewise, with a warning; either is a ValueError
    naming the joint when no later way finds it."""
    markers = unprefixed(markers)
    static = None if static is None else unprefixed(static)
    ms = choose_markerset(markers, static is not None) if markerset is None else load_markerset(markerset)
    markers, labels = in_set_names(markers, ms)
    static, static_labels = (None, {}) if static is None else in_set_names(static, ms)
    T = markers.positions.shape[0]
    out = np.full((T, body.N_JOINTS, 3), np.nan)
    methods, missing, uncalibrated = {}, [], []
    for joint in body.JOINTS:
        if joint in ("pelvis", "neck"):
            continue
        found, unmet, skipped = _first_way(ms, joint, markers, static, out)
        if found is None and unmet:
            raise unmet[0]
        if found is None:
            missing.append(joint)
            have, ways = set(markers.names), ms.joints.get(joint, ())
            need = "; ".join(_lacking(w, have, markers.params, ms, joint) for w in ways) or "no way in the marker set"
            methods[joint] = f"missing ({need})"
            continue
        for exc in unmet:
            warnings.warn(f"{exc}; {joint} found by the next way: {found[1]}", stacklevel=2)
        if skipped:
            uncalibrated.append(joint)
        out[:, body.JOINT_INDEX[joint]], methods[joint] = found
    if uncalibrated:
        # one line for the trial, not one per joint: the static trial is what is missing
        warnings.warn(
            f"{markers.source}: no static trial: {', '.join(uncalibrated)} found by later ways of marker set "
            f"{ms.name} instead of their clusters (give the static trial, static=FILE)",
            stacklevel=2,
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
    methods = {j: _with_labels(how, static_labels | labels) for j, how in methods.items()}
    source = None if static is None else static.source
    return MarkerJoints(out, ms.name, methods, missing, coverage, source, up_axis, inferred, labels)


def _with_labels(how: str, labels: dict) -> str:
    """A joint's description with each marker read from another label named with it:
    "midpoint of LKNE (L.Knee), LKNM (L.Knee.Med)"."""
    if not labels:
        return how
    pattern = re.compile(r"(?<![\w.])(" + "|".join(map(re.escape, labels)) + r")(?![\w.])")
    return pattern.sub(lambda m: f"{m.group(1)} ({labels[m.group(1)]})", how)


def joints_from_markers(markers: Markers, markerset=None, static: Markers | None = None, *, up=None):
    """The joints of a marker trial as a `Motion` (world frame, Y up; NaN: missing joint)."""

    res = solve_joints(markers, markerset, static, up=up)
    return Motion(joints=res.joints, fps=markers.rate, name=Path(markers.source).stem, source=markers.source)


def _found_joints(markers: Markers, ms, static: bool = True) -> tuple[set, set, bool]:
    """(the joints a marker set finds in this trial, those of them found by an estimate
    (a lateral way, a chord without the subject's width), whether one of them would be
    found by a cluster way): the ways tried in `solve_joints`' order, a way that builds
    on joints usable only when those are found; a cluster way counts only with a static
    trial (``static``).  The markers are spelt as the set spells them."""
    have, found, estimated, cluster = set(markers.names), set(), set(), False
    for joint in body.JOINTS:
        for way in ms.joints.get(joint, ()):
            if "cluster" in way:
                if len(cluster_markers(ms, way["cluster"], markers.names)) >= 3:
                    cluster = True
                    if static:
                        found.add(joint)
                        break
            elif _usable(way, have, markers.params) and all(j in found for j in _needs_joints(way, joint)):
                found.add(joint)
                if "lateral" in way or ("chord" in way and not markers.params.get(way["width"])):
                    estimated.add(joint)
                break
    return found, estimated, cluster


def choose_markerset(markers: Markers, static: bool = True):
    """The shipped marker set for a trial: of those it matches (`detect_markersets`),
    the one that finds most joints without an estimate, then most joints, then the one
    with most ``detect`` markers; cluster ways count only with a static trial
    (``static``: one is given or lies beside the trial)."""
    markers = unprefixed(markers)

    def score(ms):
        found, estimated, _ = _found_joints(in_set_names(markers, ms)[0], ms, static)
        return len(found - estimated), len(found)

    return max(detect_markersets(markers), key=score)


def needs_static(markers: Markers, markerset=None) -> bool:
    """Whether some joint of this trial would be found by a cluster way (needs a static
    trial)."""
    markers = unprefixed(markers)
    ms = choose_markerset(markers) if markerset is None else load_markerset(markerset)
    return _found_joints(in_set_names(markers, ms)[0], ms)[2]
