"""Joint centres from markers: the 15 joints of the body model from a marker trial and
its marker set (`marker_set`; the ways of finding each joint are described there).

- a marker, a mean or midpoint of markers: their positions, frame by frame;
- a hip regression (`hip_regression`): the hip joint centre in the pelvis frame
  (origin mid-ASIS, z to the right ASIS, x anterior, y = z × x) from pelvic width PW
  (ASIS to ASIS) and depth PD (mid-ASIS to mid-PSIS), in mm:
  Harrington et al. 2007 (J Biomech 40:595-602, the PW/PD equations):
  x = −0.24 PD − 9.9, y = −0.30 PW − 10.9, z = ±(0.33 PW + 7.3);
  Bell, Pedersen & Brand 1990 (Hum Mov Sci 9:3-16): x = −0.19 PW, y = −0.30 PW, z = ±0.36 PW;
- Plug-in Gait's hip (`davis_hip`, Davis et al. 1991 as Vicon implements it): in the
  pelvis frame (origin mid-ASIS, y to the left ASIS, x anterior, z = x × y), with the
  mean leg length L, the ASIS-trochanter distance A (the subject's, else 0.1288 L −
  48.56), C = 0.115 L − 15.3, θ = 0.5 rad, β = 0.314 rad and r the marker radius (all
  mm): x = C cos θ sin β − (A + r) cos β, y = ±(C sin θ − d/2) with d the ASIS distance,
  z = −C cos θ cos β − (A + r) sin β;
- Plug-in Gait's chord function (`chord_joint`): the knee from the hip, the thigh wand
  and the knee marker, the ankle from the knee, the tibia wand and the ankle marker;
- Plug-in Gait's upper body (`pig_arm`): the thorax frame from CLAV, C7, STRN and T10
  (z down from the mid-CLAV-C7 to the mid-STRN-T10, x forward, origin a marker radius
  behind CLAV); the shoulder centre by the chord function from the SHO marker, the
  thorax origin and a wand perpendicular to both, the shoulder offset plus a marker
  radius from SHO; the elbow by the chord function from ELB, the shoulder centre and a
  point off the plane of shoulder, elbow and wrist bar, half the elbow width plus a
  marker radius from ELB; the wrist half the wrist width plus a radius from the wrist
  bar's midpoint, across the bar and the forearm;
- a cluster: the joint found in the static calibration trial, fixed in the frame of the
  segment's marker cluster (a least-squares rigid fit of the cluster's static shape to
  each frame, `rigid_fit`, Söderkvist & Wedin 1993).

A joint the markers cannot give (no head markers) is NaN and listed as missing; it is
never guessed.  The pelvis and neck are the midpoints of the hips and of the shoulders,
as for the other motion files.  The joints come out in the Y-up world frame (a Z-up lab,
as C3D files often are, is turned; given or inferred as for BVH, `conventions`).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from aspace_jax.core import body, vectors
from aspace_jax.io.mocap import conventions
from aspace_jax.io.mocap.frames import Motion
from aspace_jax.io.mocap.marker_set import REGRESSIONS, detect_markerset, load_markerset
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


def _way_markers(way) -> list[str]:
    if "marker" in way:
        return [way["marker"]]
    if "mean" in way:
        return list(way["mean"])
    if "midpoint" in way:
        return list(way["midpoint"])
    if "regression" in way:
        return list(way["asis"]) + (list(way["psis"]) if "psis" in way else [way["sacrum"]])
    if "chord" in way:
        return [way["chord"], way["wand"]]
    if "plugin_gait" in way:
        return _pig_markers(way["plugin_gait"], way["side"])
    return []


#: the markers and the subject parameter of each Plug-in Gait arm construction
#: (`pig_arm`), "{s}" the side's letter
PIG_ARM = {
    "shoulder": (("CLAV", "C7", "STRN", "T10", "{s}SHO"), "{s}SHOULDEROFFSET"),
    "elbow": (("{s}ELB", "{s}WRA", "{s}WRB"), "{s}ELBOWWIDTH"),
    "wrist": (("{s}WRA", "{s}WRB"), "{s}WRISTWIDTH"),
}


def _pig_markers(part: str, side: str) -> list[str]:
    return [m.format(s=side) for m in PIG_ARM[part][0]]


#: Plug-in Gait's default marker diameter (mm); a C3D's MARKERDIAMETER overrides it
PIG_MARKER_DIAMETER_MM = 14.0


def _marker_radius_mm(params) -> float:
    return 0.5 * float(params.get("MARKERDIAMETER") or PIG_MARKER_DIAMETER_MM)


def _lacking(way, have, params, ms, joint: str) -> str:
    """A way that cannot be used and what it lacks: markers, subject parameters, the
    joints it builds on (as missing too)."""
    if "cluster" in way:
        present = sum(m in have for m in ms.segments[way["cluster"]])
        return f"{_describe(way)}: has {present} of its markers, needs 3"
    absent = [m for m in _way_markers(way) if m not in have] + _params_missing(way, params)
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
    return all(m in have for m in _way_markers(way)) and not _params_missing(way, params)


def _params_missing(way, params) -> list[str]:
    """The subject parameters a way needs that the trial does not carry."""
    if way.get("regression") == "davis1991":
        return [p for p in ("LLEGLENGTH", "RLEGLENGTH") if not params.get(p)]
    if "chord" in way:
        return [] if params.get(way["width"]) else [way["width"]]
    if "plugin_gait" in way:
        name = PIG_ARM[way["plugin_gait"]][1].format(s=way["side"])
        return [] if params.get(name) else [name]
    return []


def thorax_frame(clav, c7, strn, t10, radius):
    """Plug-in Gait's thorax: origin (T,3) a marker ``radius`` behind CLAV and the unit
    axes x (forward), y, z (down) (T,3) each, from the four trunk markers (T,3)."""
    z = _unit(0.5 * (strn + t10) - 0.5 * (clav + c7))
    x0 = _unit(0.5 * (clav + strn) - 0.5 * (t10 + c7))
    y = _unit(np.cross(z, x0))
    x = _unit(np.cross(y, z))
    return clav - radius * x, x, y, z


def pig_arm(part: str, side: str, markers: Markers, found):
    """A Plug-in Gait arm joint centre (T,3) m (module docstring): part 'shoulder',
    'elbow' or 'wrist', side 'L' or 'R', from the trial's markers and subject parameters
    (mm) and, for the elbow and wrist, the shoulder and elbow centres already in
    ``found`` (T,15,3)."""
    g = lambda name: _get(markers, name.format(s=side))  # noqa: E731
    r = _marker_radius_mm(markers.params) / 1000.0
    width = float(markers.params[PIG_ARM[part][1].format(s=side)]) / 1000.0
    left = side == "L"
    lower = "l" if left else "r"
    if part == "shoulder":
        origin, x, _, _ = thorax_frame(g("CLAV"), g("C7"), g("STRN"), g("T10"), r)
        sho = g("{s}SHO")
        out = _unit(sho - origin)
        # a wand perpendicular to the thorax's forward axis and the shoulder marker's direction
        wand = origin + _unit(np.cross(x, out) if left else np.cross(out, x))
        return chord_joint(wand, origin, sho, width + r)
    wri = 0.5 * (g("{s}WRA") + g("{s}WRB"))
    if part == "elbow":
        elb, sjc = g("{s}ELB"), found[:, body.JOINT_INDEX[f"{lower}_shoulder"]]
        normal = _unit(np.cross(_unit(sjc - elb), _unit(wri - elb)))
        # the construction point off the arm's plane; on the right the centre lies on its side
        point = elb + (0.5 if left else -0.5) * normal
        return chord_joint(point, sjc, elb, 0.5 * width + r)
    ejc = found[:, body.JOINT_INDEX[f"{lower}_elbow"]]
    across = _unit(np.cross(_unit(ejc - wri), _unit(g("{s}WRA") - g("{s}WRB"))))
    return wri + (-1.0 if left else 1.0) * (0.5 * width + r) * across


def _get(markers: Markers, name):
    return markers.positions[:, markers.names.index(name)]


def _unit(v):
    # NaN, not zero, where markers coincide: the joint they define is missing
    return vectors.unit(v, eps=1e-12, fill=np.nan)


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


def davis_hip(asis_r, asis_l, back, side: str, params):
    """Plug-in Gait's hip joint centre (T,3) m of ``side`` ('right'/'left') from the ASIS
    (T,3), the PSIS midpoint or sacrum (T,3), metres, and the subject's parameters (mm:
    LLEGLENGTH and RLEGLENGTH, optionally INTERASISDISTANCE, L/RASISTROCANTERDISTANCE and
    MARKERDIAMETER) (module docstring: frame and equations).  A zero parameter counts as
    absent, as Vicon writes it."""
    origin = 0.5 * (asis_r + asis_l)
    y = _unit(asis_l - asis_r)
    a = origin - back
    x = _unit(a - np.sum(a * y, axis=-1, keepdims=True) * y)
    z = np.cross(x, y)
    p = "R" if side == "right" else "L"
    leg = 0.5 * (float(params["LLEGLENGTH"]) + float(params["RLEGLENGTH"]))
    asis_d = params.get("INTERASISDISTANCE") or 1000.0 * np.linalg.norm(asis_r - asis_l, axis=-1, keepdims=True)
    troch = params.get(f"{p}ASISTROCANTERDISTANCE") or 0.1288 * float(params[f"{p}LEGLENGTH"]) - 48.56
    r = _marker_radius_mm(params)
    C = 0.115 * leg - 15.3
    theta, beta = 0.5, 0.314
    hx = C * np.cos(theta) * np.sin(beta) - (troch + r) * np.cos(beta)
    hy = (C * np.sin(theta) - 0.5 * asis_d) * (1.0 if side == "right" else -1.0)
    hz = -C * np.cos(theta) * np.cos(beta) - (troch + r) * np.sin(beta)
    return origin + (hx * x + hy * y + hz * z) / 1000.0


def chord_joint(wand, proximal, marker, delta):
    """Plug-in Gait's chord function: the joint centre J (T,3) at distance ``delta`` from
    ``marker``, in the plane of ``wand``, ``proximal`` and ``marker`` on the side away
    from the wand, with the angle proximal-J-marker a right angle (J on the circle whose
    diameter is proximal-marker).  All (T,3) in one unit, delta () or (T,1) in it; NaN
    where the three points are collinear or delta exceeds |proximal − marker|."""
    u = proximal - marker
    L = np.linalg.norm(u, axis=-1, keepdims=True)
    u = _unit(u)
    v = wand - marker
    w = -_unit(v - np.sum(v * u, axis=-1, keepdims=True) * u)
    c = delta / L
    with np.errstate(invalid="ignore"):
        return marker + delta * (c * u + np.sqrt(1.0 - c**2) * w)


def _eval(way, markers: Markers, joint: str, found=None):
    """Positions (T,3) of a non-cluster way on a trial that has its markers and
    parameters; found: the joints (T,15,3) found so far (a chord's proximal joint)."""
    if "marker" in way:
        return _get(markers, way["marker"]).copy()
    if "mean" in way or "midpoint" in way:
        return np.mean([_get(markers, m) for m in _way_markers(way)], axis=0)
    if "plugin_gait" in way:
        return pig_arm(way["plugin_gait"], way["side"], markers, found)
    if "chord" in way:
        delta = (0.5 * float(markers.params[way["width"]]) + _marker_radius_mm(markers.params)) / 1000.0
        prox = found[:, body.JOINT_INDEX[way["proximal"]]]
        return chord_joint(_get(markers, way["wand"]), prox, _get(markers, way["chord"]), delta)
    ar, al = (_get(markers, m) for m in way["asis"])
    back = (
        0.5 * (_get(markers, way["psis"][0]) + _get(markers, way["psis"][1]))
        if "psis" in way
        else _get(markers, way["sacrum"])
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


def _calibrate(segment, markers_used, way, joint, static: Markers):
    """Position (3,) of the joint in the static cluster shape (K,3), and that shape,
    from the static trial.  -> (local (3,), ref (K,3), spread m)."""
    need = [m for m in _way_markers(way["static"]) if m not in static.names]
    need += _params_missing(way["static"], static.params)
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
        return f"{way['regression']} regression from {', '.join(_way_markers(way))}" + (
            " and the leg lengths" if way["regression"] == "davis1991" else ""
        )
    if "chord" in way:
        return f"chord from {way['chord']}, {way['wand']} and the {way['proximal']}, width {way['width']}"
    if "plugin_gait" in way:
        markers_, param = _pig_markers(way["plugin_gait"], way["side"]), PIG_ARM[way["plugin_gait"]][1]
        return f"Plug-in Gait {way['plugin_gait']} from {', '.join(markers_)}, {param.format(s=way['side'])}"
    return f"cluster {way['cluster']}"


def solve_joints(
    markers: Markers, markerset=None, static: Markers | None = None, *, up: str | None = None
) -> MarkerJoints:
    """The 15 joints of a marker trial (`MarkerJoints`; `marker_set` for the ways).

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
            elif _usable(way, have, markers.params) and all(
                np.isfinite(out[:, body.JOINT_INDEX[j]]).any() for j in _needs_joints(way, joint)
            ):
                chosen = way
                break
        if chosen is None:
            missing.append(joint)
            need = "; ".join(_lacking(w, have, markers.params, ms, joint) for w in ways) or "no way in the marker set"
            methods[joint] = f"missing ({need})"
            continue
        k = body.JOINT_INDEX[joint]
        if "cluster" not in chosen:
            out[:, k] = _eval(chosen, markers, joint, out)
            methods[joint] = _describe(chosen)
            continue
        seg = chosen["cluster"]
        if static is None:
            raise ValueError(
                f"{markers.source}: {joint}: found by cluster {seg} calibrated on a static trial "
                f"({_describe(chosen['static'])}); give the static trial (static=FILE)"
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
    """Whether some joint of this trial would be found by a cluster way (needs a static
    trial): the ways tried in `solve_joints`' order, a way that builds on joints usable
    only when those would be found."""
    markers = unprefixed(markers)
    ms = detect_markerset(markers) if markerset is None else load_markerset(markerset)
    have, found = set(markers.names), set()
    for joint in body.JOINTS:
        for way in ms.joints.get(joint, ()):
            if "cluster" in way:
                if sum(m in have for m in ms.segments[way["cluster"]]) >= 3:
                    return True
            elif _usable(way, have, markers.params) and all(j in found for j in _needs_joints(way, joint)):
                found.add(joint)
                break
    return False
