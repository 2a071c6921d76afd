"""Gait parameters of a walk: speed, cadence, stride and step length, step width, the gait
events of each foot with its stance, swing and double support, the sagittal hip and knee
angles over the normalised gait cycle, and left/right symmetry.

Input: joints (T,15,3) in metres, order `body.JOINTS`, in a world frame with a vertical
axis (``up``), of a walk over the ground (on a treadmill the pelvis does not travel and
nothing here applies).  Every quantity is defined below; `gait_parameters` computes them.

**The foot.**  The body model's foot joint is its heel joint (`body.L_HEEL`,
`body.R_HEEL`), which the readers put at the lower end of the shank, the ankle (the ASF
tibia's end, a BVH's LeftFoot).  No joint lies on the foot itself, so there is no toe
marker for the toe-off and no foot segment for an ankle angle (left out: it cannot be
computed from these 15 joints).

**Foot contact**, per foot and frame t (`foot_contacts`):

- h(t): the foot's height above its floor level, the ``floor_percentile``-th percentile
  of its height over the motion (the stance frames, which are the lowest);
- s(t): its horizontal speed by central differences over ±k frames,
  ‖p(t+k) − p(t−k)‖ / (2k / fps), k = round(smooth_s · fps / 2) ≥ 1, the window cut at
  the ends of the motion;
- contact(t) = h(t) < height · L and s(t) < speed · V, with L the leg length (the mean
  hip-knee plus knee-heel distance) and V the walking pace, the median over frames of the
  pelvis's horizontal speed by central differences over ±½ s.  The speed decides the
  events (the ankle drops to within a few cm of its floor level well before the foot
  stops, and rises with the heel before the toe leaves); the height keeps a slow foot
  held in the air from counting as a contact.  With the default speed = 1 the foot is
  in contact while it moves slower than the body, so its events fall close to where its
  forward position relative to the pelvis turns: the extremes that the coordinate rule
  of Zeni et al. (Gait & Posture 27(4), 2008) takes for heel strike and toe-off, here of
  the ankle;
- then, in this order, the gaps between two contacts shorter than ``min_phase_s`` are
  filled and the contacts shorter than it dropped (flicker of noisy input); in frames,
  round(min_phase_s · fps).

**Events.**  A heel strike is the first frame of a contact (one starting at frame 0 is
not: the motion started inside it); a toe-off is the first frame after a contact (one
lasting to the last frame has none).  A **stride** of a foot runs from one of its heel
strikes HS₀ to its next HS₁ (frames [HS₀, HS₁)), at most ``max_stride_s`` long, and
holds exactly one heel strike HSₒ and one toe-off TOₒ of the other foot: strides that do
not (a stop, a start from standing, a shuffle) are no walking strides and are left out.
Its toe-off TO is the end of the contact that starts at HS₀.  Events are frames, not
interpolated between them: at 30 fps a share of a 1.1 s stride is known to about 3 %.

**Positions.**  A contact's position P is the mean of the foot's horizontal positions
over the contact's frames.  The walking direction d is the horizontal unit vector along
the sum of the stride vectors P(HS₁) − P(HS₀) of both feet; the lateral axis n = up × d.

**Per stride** (foot X, the other foot o), means over a foot's strides:

- stride length (P_X(HS₁) − P_X(HS₀)) · d; stride time (HS₁ − HS₀) / fps;
- step length of X (P_X(HS₁) − P_o(HSₒ)) · d, step width |(P_X(HS₁) − P_o(HSₒ)) · n|,
  step time (HS₁ − HSₒ) / fps: the step that ends at X's heel strike HS₁;
- stance = 100 (TO − HS₀) / (HS₁ − HS₀) % of the stride, swing = 100 − stance; the
  other foot's events at 100 (TOₒ − HS₀) / (HS₁ − HS₀) and 100 (HSₒ − HS₀) / (HS₁ − HS₀);
- double support: 100 × the share of the stride's frames in which both feet are in
  contact;
- sagittal angles (degrees) in the plane of d and up, of the limb vectors projected on
  it, for each frame: the thigh's angle from the downward vertical
  θ_thigh = atan2(thigh · d, −thigh · up) (thigh = knee − hip; positive forward) is the
  **hip flexion** (against the vertical: the 15 joints give the hip line but not the
  pelvis's tilt to measure it against), θ_shank likewise for shank = heel − knee, and
  **knee flexion** = θ_thigh − θ_shank, i.e. 180° − the angle at the knee between the
  projected thigh and shank (0 straight, positive flexed).  Each stride's curve is
  sampled at 101 points, 0-100 % of the stride (frame HS₀ + i/100 · (HS₁ − HS₀), linear
  interpolation between frames); curves are given as the mean and sample standard
  deviation (n − 1) over the strides; knee peak in swing = the largest knee flexion of
  the frames TO..HS₁, averaged over strides.

**The walk.**  Speed: the pelvis's displacement along d over the analysed span
[s, e] (s the first heel strike starting a stride, e the last ending one) divided by
(e − s) / fps.  Cadence: 60 / the mean step time of all steps (steps/min).  Stride and
step length, width and time, double support: means over the strides of both feet.
**Symmetry index** of a quantity with left and right means L and R:
SI = 200 |L − R| / (L + R) % (0: symmetric).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from aspace_jax.core import body, vectors
from aspace_jax.io.mocap.frames import check_fps

#: joints the gait parameters read, which every frame must have
NEEDED = (body.PELVIS, body.L_HIP, body.R_HIP, body.L_KNEE, body.R_KNEE, body.L_HEEL, body.R_HEEL)
#: (hip, knee, heel) of the left and the right leg
LEGS = ((body.L_HIP, body.L_KNEE, body.L_HEEL), (body.R_HIP, body.R_KNEE, body.R_HEEL))
SIDES = ("left", "right")
#: points of the normalised gait cycle, 0-100 %
CYCLE_POINTS = 101
#: the slowest pace (m/s) taken for a walk over the ground
MIN_PACE = 0.1
#: quantities whose left/right symmetry index `GaitParameters.symmetry` gives
SYMMETRY_OF = ("step_length", "step_time", "stance_pct", "swing_pct", "knee_peak_swing")


class EventConfig(NamedTuple):
    """Thresholds of the foot contacts (module docstring): height (× leg length) and
    speed (× walking pace) below which a foot is in contact, smooth_s (seconds of the
    speed's central difference), min_phase_s (shortest contact or swing kept),
    floor_percentile (the foot's floor level), max_stride_s (longest stride kept),
    min_strides (strides each foot needs)."""

    height: float = 0.15
    speed: float = 1.0
    smooth_s: float = 0.05
    min_phase_s: float = 0.1
    floor_percentile: float = 5.0
    max_stride_s: float = 2.0
    min_strides: int = 2

    def validate(self) -> EventConfig:
        """Itself; ValueError naming the first field out of its range (thresholds and
        durations positive, min_phase_s ≥ 0, floor_percentile in [0, 100], min_strides ≥ 2:
        a standard deviation over strides needs two)."""
        for name in ("height", "speed", "smooth_s", "max_stride_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"config.{name}: must be positive, got {getattr(self, name)!r}")
        if not self.min_phase_s >= 0 or not 0 <= self.floor_percentile <= 100:
            raise ValueError(
                f"config: min_phase_s must be >= 0 and floor_percentile in [0, 100], got "
                f"{self.min_phase_s!r} and {self.floor_percentile!r}"
            )
        if int(self.min_strides) != self.min_strides or self.min_strides < 2:
            raise ValueError(f"config.min_strides: must be an integer >= 2, got {self.min_strides!r}")
        return self


class Curve(NamedTuple):
    """An angle over the normalised gait cycle (degrees): mean and sd (101,) over the
    strides, strides (n,101) each stride's curve."""

    mean: np.ndarray
    sd: np.ndarray
    strides: np.ndarray


class SideGait(NamedTuple):
    """One foot's gait (module docstring for the definitions; means over its strides).

    strides (n,5) int frames: heel strike HS₀, toe-off TO, next heel strike HS₁, the other
    foot's heel strike HSₒ and toe-off TOₒ; stride_length, step_length, step_width (m);
    stride_time, step_time (s); stance_pct, swing_pct, double_support_pct,
    opposite_toe_off_pct, opposite_heel_strike_pct (% of the stride); hip, knee: `Curve`;
    knee_peak_swing (degrees)."""

    strides: np.ndarray
    stride_length: float
    step_length: float
    step_width: float
    stride_time: float
    step_time: float
    stance_pct: float
    swing_pct: float
    double_support_pct: float
    opposite_toe_off_pct: float
    opposite_heel_strike_pct: float
    hip: Curve
    knee: Curve
    knee_peak_swing: float


class GaitParameters(NamedTuple):
    """The gait of a walk (`gait_parameters`).

    speed (m/s), cadence (steps/min), stride_length, step_length, step_width (m),
    stride_time, step_time (s), double_support_pct (%): the walk's values; left, right:
    `SideGait`; symmetry: {quantity of `SYMMETRY_OF`: SI %}; direction (3,) the walking
    direction d (in the input's frame); span (2,) the analysed frames [s, e]; contact
    (T,2) bool, the contacts of the left and right foot; fps."""

    speed: float
    cadence: float
    stride_length: float
    step_length: float
    step_width: float
    stride_time: float
    step_time: float
    double_support_pct: float
    left: SideGait
    right: SideGait
    symmetry: dict
    direction: np.ndarray
    span: np.ndarray
    contact: np.ndarray
    fps: float


def as_y_up(joints, up: str = "y") -> np.ndarray:
    """Joints (…,3) with vertical axis ``up`` ('y' or 'z') in a right-handed frame whose
    y is up: (x, y, z) of a Z-up frame becomes (x, z, −y).  A new float64 array."""
    j = np.array(joints, dtype=np.float64)
    if up == "y":
        return j
    if up == "z":
        return j[..., [0, 2, 1]] * np.array([1.0, 1.0, -1.0])
    raise ValueError(f"up: expected 'y' or 'z' (the vertical axis of the joints), got {up!r}")


def from_y_up(vectors_y_up, up: str = "y") -> np.ndarray:
    """The inverse of `as_y_up`: vectors (…,3) of the y-up frame in the frame whose
    vertical axis is ``up``."""
    v = np.array(vectors_y_up, dtype=np.float64)
    return v if up == "y" else v[..., [0, 2, 1]] * np.array([1.0, -1.0, 1.0])


def checked_joints(joints, up: str = "y") -> np.ndarray:
    """The joints (T,15,3) as float64 with y up (`as_y_up`); ValueError for another shape,
    fewer than 3 frames, or a frame without one of the leg joints, hips or pelvis."""
    j = np.asarray(joints)
    if j.ndim != 3 or j.shape[1:] != (body.N_JOINTS, 3) or j.shape[0] < 3:
        raise ValueError(f"joints: expected shape (T,15,3) with T >= 3 frames, got {j.shape}")
    j = as_y_up(j, up)
    bad = ~np.isfinite(j[:, list(NEEDED)]).all(axis=(1, 2))
    if bad.any():
        names = ", ".join(body.JOINTS[i] for i in NEEDED)
        raise ValueError(
            f"joints: {int(bad.sum())} frame(s) (first {int(np.argmax(bad))}) lack one of {names}; "
            "the gait parameters need them in every frame"
        )
    return j


def horizontal_speed(points, fps: float, k: int) -> np.ndarray:
    """Horizontal (x, z) speed by central differences over ±k frames, the window cut at
    the ends.  points (T,3) y up -> (T,) m/s."""
    T = len(points)
    i = np.arange(T)
    a, b = np.clip(i - k, 0, T - 1), np.clip(i + k, 0, T - 1)
    dist = np.linalg.norm(points[b][:, [0, 2]] - points[a][:, [0, 2]], axis=-1)
    return dist * fps / np.maximum(b - a, 1)


def walking_pace(joints, fps: float) -> float:
    """V: the median over frames of the pelvis's horizontal speed by central differences
    over ±½ s (m/s).  joints (T,15,3) y up."""
    return float(np.median(horizontal_speed(joints[:, body.PELVIS], fps, max(1, int(round(0.5 * fps))))))


def leg_length(joints) -> float:
    """L: the mean over frames and both legs of hip-knee plus knee-heel distance (m)."""
    j = np.asarray(joints, float)
    total = [
        np.linalg.norm(j[:, k] - j[:, h], axis=-1) + np.linalg.norm(j[:, f] - j[:, k], axis=-1) for h, k, f in LEGS
    ]
    return float(np.mean(total))


def runs(mask) -> tuple[np.ndarray, np.ndarray]:
    """(starts, stops) of the runs of True in a boolean (T,) array, stops exclusive."""
    d = np.diff(np.concatenate([[0], np.asarray(mask, dtype=np.int8), [0]]))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def clean_phases(mask, n: int) -> np.ndarray:
    """Fill the gaps between two runs of True that are shorter than n frames, then drop
    the runs shorter than n.  (T,) bool -> (T,) bool, a new array."""
    m = np.array(mask, dtype=bool)
    a, b = runs(m)
    for stop, start in zip(b[:-1], a[1:]):
        if start - stop < n:
            m[stop:start] = True
    a, b = runs(m)
    for start, stop in zip(a, b):
        if stop - start < n:
            m[start:stop] = False
    return m


def foot_contacts(joints, fps: float, config: EventConfig = EventConfig()) -> np.ndarray:
    """The contacts of the left and right foot (module docstring).  joints (T,15,3) y up
    (`checked_joints`) -> (T,2) bool.  ValueError when the pelvis hardly travels."""
    pace = walking_pace(joints, fps)
    if pace < MIN_PACE:
        raise ValueError(
            f"joints: the pelvis travels at {pace:.3f} m/s (median over the motion); the gait parameters "
            f"need a walk over the ground, at least {MIN_PACE} m/s"
        )
    leg = leg_length(joints)
    k = max(1, int(round(config.smooth_s * fps / 2)))
    n = max(1, int(round(config.min_phase_s * fps)))
    out = []
    for _hip, _knee, foot in LEGS:
        p = joints[:, foot]
        h = p[:, 1] - np.percentile(p[:, 1], config.floor_percentile)
        s = horizontal_speed(p, fps, k)
        out.append(clean_phases((h < config.height * leg) & (s < config.speed * pace), n))
    return np.stack(out, axis=-1)


def strides(contact, fps: float, config: EventConfig = EventConfig()) -> list[np.ndarray]:
    """The walking strides of each foot (module docstring).  contact (T,2) bool ->
    [left (n_l,5), right (n_r,5)] int arrays of (HS₀, TO, HS₁, HSₒ, TOₒ)."""
    T = contact.shape[0]
    events = [runs(contact[:, s]) for s in range(2)]
    out = []
    for s in range(2):
        (a, b), (ao, bo) = events[s], events[1 - s]
        hs_o = ao[ao > 0]
        to_o = bo[bo < T]
        rows = []
        for i in range(len(a) - 1):
            h0, h1 = a[i], a[i + 1]
            if h0 == 0 or (h1 - h0) > config.max_stride_s * fps:
                continue
            o_hs = hs_o[(hs_o > h0) & (hs_o < h1)]
            o_to = to_o[(to_o > h0) & (to_o < h1)]
            if len(o_hs) == 1 and len(o_to) == 1:
                rows.append((h0, b[i], h1, o_hs[0], o_to[0]))
        out.append(np.array(rows, dtype=int).reshape(-1, 5))
    return out


def sagittal_angles(joints, direction) -> np.ndarray:
    """Hip and knee flexion (degrees) of both legs in the sagittal plane of ``direction``
    (module docstring).  joints (T,15,3) y up, direction (3,) horizontal unit ->
    (2,2,T): [side (left, right), angle (hip, knee), frame]."""
    up = np.array([0.0, 1.0, 0.0])
    out = []
    for hip, knee, foot in LEGS:
        thigh = joints[:, knee] - joints[:, hip]
        shank = joints[:, foot] - joints[:, knee]
        th = np.degrees(np.arctan2(thigh @ direction, -(thigh @ up)))
        sh = np.degrees(np.arctan2(shank @ direction, -(shank @ up)))
        out.append(np.stack([th, th - sh]))
    return np.stack(out)


def cycle_curve(angle, rows) -> Curve:
    """A per-frame angle (T,) over the normalised cycle of each stride (rows (n,5)):
    101 samples from HS₀ to HS₁, linear interpolation; mean and sd (n − 1) over strides."""
    u = np.linspace(0.0, 1.0, CYCLE_POINTS)
    frames = np.arange(len(angle))
    curves = np.stack([np.interp(h0 + u * (h1 - h0), frames, angle) for h0, _to, h1, _ho, _tt in rows])
    return Curve(curves.mean(axis=0), curves.std(axis=0, ddof=1), curves)


def contact_positions(joints, contact) -> list[dict]:
    """{start frame: P} for every contact of each foot: the mean of its horizontal
    positions over the contact's frames, (3,) with y = 0.  -> [left, right]."""
    out = []
    for s, (_hip, _knee, foot) in enumerate(LEGS):
        a, b = runs(contact[:, s])
        pos = {}
        for start, stop in zip(a, b):
            p = joints[start:stop, foot].mean(axis=0)
            p[1] = 0.0
            pos[int(start)] = p
        out.append(pos)
    return out


def symmetry_index(left: float, right: float) -> float:
    """SI = 200 |L − R| / (L + R) % (NaN when L + R = 0)."""
    total = left + right
    return float(200.0 * abs(left - right) / total) if total != 0 else float("nan")


def side_gait(s: int, rows, pos, contact, angles, d, n, fps: float) -> SideGait:
    """The `SideGait` of foot s (0 left, 1 right) from its strides ``rows`` (n,5), the
    contact positions ``pos`` (`contact_positions`), the contacts (T,2), the angles
    (`sagittal_angles`), the walking direction d and the lateral axis n."""
    h0, to, h1, ho, too = (rows[:, i].astype(float) for i in range(5))
    own, other = pos[s], pos[1 - s]
    stride_vec = np.stack([own[int(b)] - own[int(a)] for a, b in zip(h0, h1)])
    step_vec = np.stack([own[int(b)] - other[int(o)] for o, b in zip(ho, h1)])
    length = h1 - h0
    both = contact.all(axis=1)
    double = [both[int(a) : int(b)].mean() for a, b in zip(h0, h1)]
    knee = angles[s, 1]
    stance = 100.0 * np.mean((to - h0) / length)
    return SideGait(
        strides=rows,
        stride_length=float(np.mean(stride_vec @ d)),
        step_length=float(np.mean(step_vec @ d)),
        step_width=float(np.mean(np.abs(step_vec @ n))),
        stride_time=float(np.mean(length) / fps),
        step_time=float(np.mean(h1 - ho) / fps),
        stance_pct=float(stance),
        swing_pct=float(100.0 - stance),
        double_support_pct=float(100.0 * np.mean(double)),
        opposite_toe_off_pct=float(100.0 * np.mean((too - h0) / length)),
        opposite_heel_strike_pct=float(100.0 * np.mean((ho - h0) / length)),
        hip=cycle_curve(angles[s, 0], rows),
        knee=cycle_curve(knee, rows),
        knee_peak_swing=float(np.mean([knee[int(a) : int(b) + 1].max() for a, b in zip(to, h1)])),
    )


def gait_parameters(joints, fps: float, up: str = "y", config: EventConfig = EventConfig()) -> GaitParameters:
    """The gait parameters of a walk (module docstring for every definition).

    joints (T,15,3) metres, order `body.JOINTS`, vertical axis ``up`` ('y' or 'z'); fps
    frames per second; config: the `EventConfig` thresholds.  -> `GaitParameters`.
    ValueError for joints of another shape or missing leg joints, a pelvis that does not
    travel, or fewer than ``config.min_strides`` walking strides of either foot."""
    fps = check_fps("gait_parameters", "fps", fps)
    config = config.validate()
    j = checked_joints(joints, up)
    contact = foot_contacts(j, fps, config)
    rows = strides(contact, fps, config)
    for side, r in zip(SIDES, rows):
        if len(r) < config.min_strides:
            hs = runs(contact[:, SIDES.index(side)])[0]
            raise ValueError(
                f"joints: {len(r)} walking stride(s) of the {side} foot (heel strikes at frames "
                f"{', '.join(str(int(h)) for h in hs[hs > 0]) or 'none'}); the gait parameters need at "
                f"least {config.min_strides} per foot (min_strides)"
            )
    pos = contact_positions(j, contact)
    total = sum(pos[s][int(b)] - pos[s][int(a)] for s in range(2) for a, b in rows[s][:, [0, 2]])
    d = vectors.unit(total)
    if not np.linalg.norm(d) > 0:
        raise ValueError("joints: the feet's strides add up to no displacement; no walking direction")
    n = np.cross(np.array([0.0, 1.0, 0.0]), d)
    angles = sagittal_angles(j, d)
    left, right = (side_gait(s, rows[s], pos, contact, angles, d, n, fps) for s in range(2))
    start = int(min(r[:, 0].min() for r in rows))
    stop = int(max(r[:, 2].max() for r in rows))
    pelvis = j[stop, body.PELVIS] - j[start, body.PELVIS]
    both = np.concatenate(rows)
    step_times = np.concatenate([(r[:, 2] - r[:, 3]) / fps for r in rows])
    sides = (left, right)
    weights = np.array([len(r) for r in rows], float)

    def mean_of(name):
        return float(np.dot([getattr(g, name) for g in sides], weights) / weights.sum())

    return GaitParameters(
        speed=float(pelvis @ d / ((stop - start) / fps)),
        cadence=float(60.0 / np.mean(step_times)),
        stride_length=mean_of("stride_length"),
        step_length=mean_of("step_length"),
        step_width=mean_of("step_width"),
        stride_time=float(np.mean(both[:, 2] - both[:, 0]) / fps),
        step_time=float(np.mean(step_times)),
        double_support_pct=mean_of("double_support_pct"),
        left=left,
        right=right,
        symmetry={q: symmetry_index(getattr(left, q), getattr(right, q)) for q in SYMMETRY_OF},
        direction=from_y_up(d, up),
        span=np.array([start, stop]),
        contact=contact,
        fps=fps,
    )
