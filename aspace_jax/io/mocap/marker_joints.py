"""Joint centres from markers: the 15 joints of the body model from a marker trial and
its marker set (`marker_set`; the ways of finding each joint are described there).

- a marker, a mean or midpoint of markers: their positions, frame by frame;
- a hip regression (`hip_regression`): the hip joint centre in the pelvis frame
  (origin mid-ASIS, z to the right ASIS, x anterior, y = z × x) from pelvic width PW
  (ASIS to ASIS) and depth PD (mid-ASIS to mid-PSIS), in mm:
  Harrington et al. 2007 (J Biomech 40:595-602, the PW/PD equations):
  x = −0.24 PD − 9.9, y = −0.30 PW − 10.9, z = ±(0.33 PW + 7.3);
  Bell, Pedersen & Brand 1990 (Hum Mov Sci 9:3-16): x = −0.19 PW, y = −0.30 PW, z = ±0.36 PW;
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
    return []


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
