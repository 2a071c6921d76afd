"""Joint centres from anatomical markers: the geometric constructions the marker-set
ways use (`marker_joints` chooses the way and solves a trial).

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
- the half width of a joint estimated from a segment's length (`estimated_half_width`),
  for a chord without the subject's width or a lateral landmark alone
  (`lateral_joint`);
- Plug-in Gait's upper body (`pig_arm`): the thorax frame from CLAV, C7, STRN and T10
  (z down from the mid-CLAV-C7 to the mid-STRN-T10, x forward, origin a marker radius
  behind CLAV); the shoulder centre by the chord function from the SHO marker, the
  thorax origin and a wand perpendicular to both, the shoulder offset plus a marker
  radius from SHO; the elbow by the chord function from ELB, the shoulder centre and a
  point off the plane of shoulder, elbow and wrist bar, half the elbow width plus a
  marker radius from ELB; the wrist half the wrist width plus a radius from the wrist
  bar's midpoint, across the bar and the forearm;

All positions are (T,3) arrays in one unit (metres in the library; the regressions' own
constants are in mm and scaled); NaN where the markers that define a frame coincide.
"""

from __future__ import annotations

import numpy as np

from aspace_jax.core import body, vectors
from aspace_jax.io.mocap.marker_set import PIG_ARM, REGRESSIONS
from aspace_jax.io.mocap.markers import Markers

#: Plug-in Gait's default marker diameter (mm); a C3D's MARKERDIAMETER overrides it
PIG_MARKER_DIAMETER_MM = 14.0


def marker_radius_mm(params) -> float:
    return 0.5 * float(params.get("MARKERDIAMETER") or PIG_MARKER_DIAMETER_MM)


def thorax_frame(clav, c7, strn, t10, radius):
    """Plug-in Gait's thorax: origin (T,3) a marker ``radius`` behind CLAV and the unit
    axes x (forward), y, z (down) (T,3) each, from the four trunk markers (T,3)."""
    z = unit(0.5 * (strn + t10) - 0.5 * (clav + c7))
    x0 = unit(0.5 * (clav + strn) - 0.5 * (t10 + c7))
    y = unit(np.cross(z, x0))
    x = unit(np.cross(y, z))
    return clav - radius * x, x, y, z


def pig_arm(part: str, side: str, markers: Markers, found):
    """A Plug-in Gait arm joint centre (T,3) m (module docstring): part 'shoulder',
    'elbow' or 'wrist', side 'L' or 'R', from the trial's markers and subject parameters
    (mm) and, for the elbow and wrist, the shoulder and elbow centres already in
    ``found`` (T,15,3)."""
    g = lambda name: marker_at(markers, name.format(s=side))  # noqa: E731
    r = marker_radius_mm(markers.params) / 1000.0
    width = float(markers.params[PIG_ARM[part][1].format(s=side)]) / 1000.0
    left = side == "L"
    lower = "l" if left else "r"
    if part == "shoulder":
        origin, x, _, _ = thorax_frame(g("CLAV"), g("C7"), g("STRN"), g("T10"), r)
        sho = g("{s}SHO")
        out = unit(sho - origin)
        # a wand perpendicular to the thorax's forward axis and the shoulder marker's direction
        wand = origin + unit(np.cross(x, out) if left else np.cross(out, x))
        return chord_joint(wand, origin, sho, width + r)
    wri = 0.5 * (g("{s}WRA") + g("{s}WRB"))
    if part == "elbow":
        elb, sjc = g("{s}ELB"), found[:, body.JOINT_INDEX[f"{lower}_shoulder"]]
        normal = unit(np.cross(unit(sjc - elb), unit(wri - elb)))
        # the construction point off the arm's plane; on the right the centre lies on its side
        point = elb + (0.5 if left else -0.5) * normal
        return chord_joint(point, sjc, elb, 0.5 * width + r)
    ejc = found[:, body.JOINT_INDEX[f"{lower}_elbow"]]
    across = unit(np.cross(unit(ejc - wri), unit(g("{s}WRA") - g("{s}WRB"))))
    return wri + (-1.0 if left else 1.0) * (0.5 * width + r) * across


def marker_at(markers: Markers, name):
    """The positions (T,3) of one named marker of a trial."""
    return markers.positions[:, markers.names.index(name)]


def unit(v):
    """Unit vectors along the last axis (NaN where a vector is zero)."""
    # NaN, not zero, where markers coincide: the joint they define is missing
    return vectors.unit(v, eps=1e-12, fill=np.nan)


def hip_regression(asis_r, asis_l, psis_mid, side: str, model: str = "harrington2007"):
    """Hip joint centre (T,3) m of ``side`` ('right'/'left') from the ASIS (T,3) and the
    PSIS midpoint or sacrum (T,3), metres (module docstring: frame and equations)."""
    origin = 0.5 * (asis_r + asis_l)
    z = unit(asis_r - asis_l)
    a = origin - psis_mid
    x = unit(a - np.sum(a * z, axis=-1, keepdims=True) * z)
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
    y = unit(asis_l - asis_r)
    a = origin - back
    x = unit(a - np.sum(a * y, axis=-1, keepdims=True) * y)
    z = np.cross(x, y)
    p = "R" if side == "right" else "L"
    leg = 0.5 * (float(params["LLEGLENGTH"]) + float(params["RLEGLENGTH"]))
    asis_d = params.get("INTERASISDISTANCE") or 1000.0 * np.linalg.norm(asis_r - asis_l, axis=-1, keepdims=True)
    troch = params.get(f"{p}ASISTROCANTERDISTANCE") or 0.1288 * float(params[f"{p}LEGLENGTH"]) - 48.56
    r = marker_radius_mm(params)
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
    u = unit(u)
    v = wand - marker
    w = -unit(v - np.sum(v * u, axis=-1, keepdims=True) * u)
    c = delta / L
    with np.errstate(invalid="ignore"):
        return marker + delta * (c * u + np.sqrt(1.0 - c**2) * w)


def estimated_half_width(a, b, ratio: float) -> float:
    """Half the distance between a joint's lateral and medial markers' centres, estimated
    as ``ratio`` times the median over frames of the distance between markers ``a`` and
    ``b`` (T,3) (the shank's lateral knee and ankle markers for the knee and ankle):
    what a chord's width/2 plus a marker radius stands for.  NaN when no frame has
    both."""
    d = np.linalg.norm(a - b, axis=-1)
    d = d[np.isfinite(d)]
    return 0.5 * ratio * float(np.median(d)) if d.size else float("nan")


def lateral_joint(marker, right, left, top, bottom, half: float, side: str):
    """A joint centre from a lateral landmark alone: ``marker`` (T,3) moved medially by
    ``half``, along the body's right-left axis (from ``left`` to ``right``, e.g. the
    ASIS markers) made perpendicular to the segment's axis (``top`` to ``bottom``).
    side: 'left' or 'right', the joint's.  A thigh or shank turned about its own axis
    against the pelvis (up to 10-15 degrees in gait) turns the medial direction with it,
    which the pelvis cannot see: an estimate for trials that lack medial markers."""
    lr = unit(right - left)
    medial = lr if side == "left" else -lr
    axis = unit(bottom - top)
    medial = unit(medial - np.sum(medial * axis, axis=-1, keepdims=True) * axis)
    return marker + half * medial
