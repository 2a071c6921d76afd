"""Tracking in the world without ground truth: root, heading and body size estimated
from 2D keypoints and a calibrated camera.

The thesis's experiment (and `tracker.track_sequence`) takes the root position, the
heading, the limb lengths and the first d postures from the ground truth.  Here none
of them is given:

- **The world.**  Metres, Y up, the floor is the plane y = 0; the camera
  (`camera.Camera`, X_c = R X + t) is calibrated in that frame.
- **The body.**  Limb lengths are the model's mean proportions (`ActionModel.lengths`)
  times a scale s: the person's height over the model body's height (`body_height`:
  heel to head joint of an upright body).  Given (``height``) or chosen by the
  initial search.
- **The global pose** of each particle: the ground position (x, z) of the pelvis, the
  heading θ (yaw about +y: θ = 0 faces world +x; a body's forward axis x′ points along
  (cos θ, 0, −sin θ)), the turn rate ω and the walking speed v.  A constant-velocity
  model in a unicycle form moves them (`propagate`): the pelvis advances along the
  heading at speed v, the heading turns at ω, all three with Gaussian noise whose
  standard deviations are given per √s (`WorldParams`), so they do not depend on the
  frame rate.
- **Floor contact** resolves monocular depth and the height of the pelvis: the lower
  heel of each posture touches the floor (its heel joint stands ``foot_height``·s above
  it), which sets the pelvis height; a body placed too near or too far then lands its
  feet at the wrong image rows.
- **The likelihood** is eq. 5.10 with the keypoints' confidences as weights: −γ ·
  (z_root / f) · Σ_j c_j ‖x_j − x̂_j‖ / Σ_j c_j, on each particle's world joints: the
  mean (`REDUCTION`), where the tracker on ground-truth roots sums over the joints.
  Here the particles also carry the root and heading, which a turn moves away from
  anything the straight-walk prior predicts; with the sum, sharper by the number of
  keypoints, one of three runs on a turning walk seen from the front (16_27) lost the
  heading for good (pelvis 56 → 130 mm), while lateral turns gained (16_27: 25 → 15°).
  ``config.reduction = "sum"`` gives that form.
- **Start.**  `initial_search` scores every phase of Ψ̄ × heading × depth (× body scale
  when the height is not given) on the first d frames (vectorised), assuming the
  performer advances one model frame per input frame; the best hypothesis gives the
  first d postures and the particles' global pose (spread by ``init_*`` noise).  The
  finer stages score each frame's depths only near that frame's best depth of the
  coarse stage, which keeps the whole search near 0.3 s on a 2-core CPU.
- **Frame rate.**  The model is resampled to the input's rate first
  (`frame_rate.resample_rate`).
- **Playback rates.**  ``config.rates`` (`TrackerConfig.rates`) matches the history
  against Ψ̄ played at several paces, as on ground-truth roots, so a walker faster or
  slower than the mean cycle is followed; `WorldResult.rate` is the particles' mean
  rate per frame.  The default is the one rate 1.  On held-out walks (the keypoints
  experiment's sequences and keys, 3 runs), rates 0.8, 1, 1.25 lowered the
  root-relative MPJPE of the fast turning walks (1.45-1.6 m/s) by 12-25 mm (16_27 seen
  from the front 79 → 65 mm, 16_30 81 → 55 mm) and left S1, S2, 16_17 and 16_20 within
  1.5 mm, but the pelvis seen from the front drifted in depth: 16_27 56 → 133 mm, S2
  71 → 93 mm.  The root's speed is a state of its own, so a posture at another pace
  does not carry the body's depth with it.
- **Fixed-lag smoothing.**  The output of frame t is read ``lag_s`` seconds later
  (`WorldParams.lag_s`, 0.25 s): every particle remembers its own ground position,
  heading and posture over the last L frames, resampling carries that memory along its
  lineage, and the weighted mean of the oldest entry is the smoothed estimate.  A turn
  shows from the front only through the path bending a few frames later, so the
  filter's own heading lags it; 0.25 s of hindsight lowered the worst heading error
  through 16_17's turn seen from the front from 29° to 19° (the heading state against
  the truth's hip line) and S2's frontal pelvis error from 109 to 73 mm (3 runs).
  lag_s = 0 gives the filter's estimate at t.

The posture part of each particle is the tracker's own (PFT / NPFT proposal, posture
filter, matching): the world proposal (`proposal`) wraps it and adds the global pose to
the particles' ``aux``.  `track_arrays` is the whole pipeline as one traceable function
(jit, vmap over keys or sequences); `track` is the same pieces behind input checks, in
chunks with a progress callback, returning NumPy.  Both give world joints (T,15,3) for
every frame.
"""

from __future__ import annotations

import json
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax.core import aspace as aspace_mod
from aspace_jax.core import body
from aspace_jax.core import camera as camera_mod
from aspace_jax.core.files import atomic_write
from aspace_jax.io import keypoints as kp_mod
from aspace_jax.prior import frame_rate
from aspace_jax.prior.action_model import ActionModel
from aspace_jax.tracker import filter as filter_mod
from aspace_jax.tracker import likelihood as likelihood_mod
from aspace_jax.tracker import proposals, resampling
from aspace_jax.tracker.state import Context, Observation, TrackerConfig, TrackerParams


class WorldParams(NamedTuple):
    """Settings of the global pose (metres, radians, seconds).

    pos_std: random walk of the pelvis ground position beyond the motion along the
    heading (m/√s); speed_std (m/s/√s); heading_std (rad/√s); turn_std (rad/s/√s);
    foot_height: height of the heel joint above the floor in stance for a body of the
    model's size (m; 0.08 m on the CMU training walks), scaled with the body;
    init_pos_std, init_heading_std, init_speed_std: spread of the particles around the
    initial search's best hypothesis; max_turn: bound of |ω| (rad/s); lag_s: the
    fixed lag of the output (s; `lag_frames`): frame t is estimated from the evidence up
    to t + lag_s, 0 gives the filter's own estimate at t."""

    pos_std: float = 0.1
    speed_std: float = 0.5
    heading_std: float = 0.05
    turn_std: float = 4.0
    foot_height: float = 0.08
    init_pos_std: float = 0.05
    init_heading_std: float = 0.05
    init_speed_std: float = 0.5
    max_turn: float = 5.0
    lag_s: float = 0.25


class WorldObservation(NamedTuple):
    """2D keypoints of one frame.  points2d (15,2) pixels; weight (15,) confidence in
    [0,1], 0 where missing (NaN points must carry weight 0)."""

    points2d: jnp.ndarray
    weight: jnp.ndarray


class Search(NamedTuple):
    """The initial search's best hypothesis.

    phase: () index into Ψ̄ at frame 0; heading: () θ; scale: () body scale s;
    ground: (n,2) pelvis ground positions of the n frames searched, on the
    constant-velocity line fitted to each frame's best position; speed: () m/s along
    the heading (that line's slope); score: () its summed log-likelihood."""

    phase: jnp.ndarray
    heading: jnp.ndarray
    scale: jnp.ndarray
    ground: jnp.ndarray
    speed: jnp.ndarray
    score: jnp.ndarray


class WorldResult(NamedTuple):
    """`track`'s output, every leading axis T the input frames.

    joints: (T,15,3) world metres; root: (T,3) pelvis; heading: (T,) rad; estimate:
    (T,b) aSpace posture; log_lik: (T,) log mean weight; ess: (T,); rate: (T,) the
    particles' weighted mean playback rate (`TrackerConfig.rates`; 1 with the one
    rate); scale: () body scale; lengths: (12,) limb lengths (m); fps: () the rate
    tracked at; search: the `Search`; d: () frames taken by the initial search (their
    outputs come from it; log_lik, ess and rate NaN there)."""

    joints: np.ndarray
    root: np.ndarray
    heading: np.ndarray
    estimate: np.ndarray
    log_lik: np.ndarray
    ess: np.ndarray
    rate: np.ndarray
    scale: float
    lengths: np.ndarray
    fps: float
    search: Search
    d: int


# ----------------------------------------------------------------------------- geometry


def heading_matrix(theta):
    """Rotation about +y by θ: a body's (x′, y′, z′) into the world.  (…,) -> (…,3,3)."""
    c, s = jnp.cos(theta), jnp.sin(theta)
    z, o = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.stack([jnp.stack([c, z, s], -1), jnp.stack([z, o, z], -1), jnp.stack([-s, z, c], -1)], -2)


def body_height(lengths):
    """Height of an upright body, heel joint to head joint: shin + thigh + torso + neck
    (mean of both legs).  lengths (…,12) -> (…,)."""
    L = jnp.asarray(lengths)
    i = body.LIMB_INDEX
    leg = 0.5 * (L[..., i["l_thigh"]] + L[..., i["r_thigh"]] + L[..., i["l_leg"]] + L[..., i["r_leg"]])
    return leg + L[..., i["torso"]] + L[..., i["neck"]]


def world_joints(rel, ground, theta, foot_height):
    """Place body-frame joints in the world with the lower heel on the floor.

    rel (…,15,3) joints relative to the pelvis in the body frame (x′ forward, y′ up);
    ground (…,2) pelvis (x, z); theta (…,); foot_height (…,) or ().  -> (…,15,3).

    The yaw (`heading_matrix`) is written out elementwise: it broadcasts over the
    batch shapes of rel and theta alone, so a posture × heading is rotated once however
    many ground positions it is placed at (the start search's depths), and no batched
    3×3 product runs per placement (slow on CPU)."""
    th = jnp.asarray(theta)[..., None]
    c, s = jnp.cos(th), jnp.sin(th)
    x, y, z = rel[..., 0], rel[..., 1], rel[..., 2]
    w = jnp.stack([c * x + s * z, jnp.broadcast_to(y, jnp.broadcast_shapes(x.shape, c.shape)), c * z - s * x], -1)
    heel = jnp.minimum(w[..., body.L_HEEL, 1], w[..., body.R_HEEL, 1])
    shape = jnp.broadcast_shapes(w.shape[:-2], ground.shape[:-1])
    g = jnp.broadcast_to(ground, shape + (2,))
    root = jnp.stack([g[..., 0], jnp.broadcast_to(foot_height - heel, shape), g[..., 1]], -1)
    return w + root[..., None, :]


def _rel_joints(space, phi, lengths):
    """(…,b) aSpace postures -> (…,15,3) body-frame joints about the pelvis."""
    return body.forward(aspace_mod.reconstruct(space, phi), lengths, jnp.zeros(3, phi.dtype))


def _weights(obs: WorldObservation):
    """The keypoints' weights (15,): confidences in [0,1], 0 where missing or non-finite."""
    valid = likelihood_mod.valid_mask(Observation(obs.points2d, obs.weight > 0))
    return jnp.where(valid, jnp.clip(obs.weight, 0.0, 1.0), 0.0)


def weighted_log_lik(joints, obs: WorldObservation, camera, gamma, reduction: str = "sum"):
    """Eq. 5.10 with confidence weights on world joints: −γ · (metres per pixel at the
    pelvis depth) · Σ_j c_j ‖x_j − x^DS_j‖, or that over Σ_j c_j (``reduction="mean"``).
    joints (…,15,3) -> (…,)."""
    proj = camera_mod.project(camera, joints)
    dist = likelihood_mod.point_distances(proj, Observation(obs.points2d, obs.weight > 0))
    w = _weights(obs)
    n = jnp.sum(w)
    total = jnp.sum(w * dist, -1)
    d = total if reduction == "sum" else total / jnp.maximum(n, 1e-12)
    scale = camera_mod.depth(camera, joints[..., body.PELVIS, :]) / camera.f
    return jnp.where(n > 0, -gamma * scale * d, 0.0)


#: eq. 5.10 over the keypoints in `track`'s default config: their weighted mean (module docstring)
REDUCTION = "mean"


# ----------------------------------------------------------------------------- tracker parts


def propagate(key, aux, dt, wp: WorldParams):
    """One constant-velocity step of the global pose (unicycle form).  aux: dict of
    (M,…) 'ground' (M,2), 'heading', 'turn', 'speed' (M,).  -> the same dict."""
    k = jax.random.split(key, 4)
    M = aux["heading"].shape[0]
    dtype = aux["heading"].dtype
    sq = jnp.sqrt(jnp.asarray(dt, dtype))
    turn = jnp.clip(aux["turn"] + wp.turn_std * sq * jax.random.normal(k[0], (M,), dtype), -wp.max_turn, wp.max_turn)
    heading = aux["heading"] + dt * turn + wp.heading_std * sq * jax.random.normal(k[1], (M,), dtype)
    speed = jnp.maximum(aux["speed"] + wp.speed_std * sq * jax.random.normal(k[2], (M,), dtype), 0.0)
    fwd = jnp.stack([jnp.cos(heading), -jnp.sin(heading)], -1)
    ground = aux["ground"] + dt * speed[:, None] * fwd + wp.pos_std * sq * jax.random.normal(k[3], (M, 2), dtype)
    return {"ground": ground, "heading": heading, "turn": turn, "speed": speed}


GLOBAL_KEYS = ("ground", "heading", "turn", "speed")
#: what each particle remembers of its own path over the lag window (`proposal`)
LAG_KEYS = ("lag_ground", "lag_heading", "lag_phi")


def lag_frames(wp: "WorldParams", fps: float) -> int:
    """Frames L of the lag window: round(lag_s·fps) + 1 (the frame itself); 1 = no lag."""
    return int(round(float(wp.lag_s) * float(fps))) + 1


def _lagged(state, k: int):
    """Weighted means of the particles' remembered ground position (2,), heading () and
    posture (b,) ``k`` frames into their lag window (0 = the oldest)."""
    w = resampling.normalise(state.log_weights)
    h = state.aux["lag_heading"][:, k]
    theta = jnp.arctan2(jnp.sum(w * jnp.sin(h)), jnp.sum(w * jnp.cos(h)))
    return (
        jnp.sum(w[:, None] * state.aux["lag_phi"][:, k], 0),
        jnp.sum(w[:, None] * state.aux["lag_ground"][:, k], 0),
        theta,
    )


def proposal(base: proposals.Proposal, initial, dt: float, wp: WorldParams, lag: int = 1) -> proposals.Proposal:
    """The posture proposal ``base`` plus the global pose: each prediction also moves its
    parent's ground position, heading, turn rate and speed (`propagate`).

    initial: dict of (N,…) arrays, the particles' global pose before the first frame;
    lag: L frames each particle remembers of its path (ground, heading, posture: aux
    ``LAG_KEYS``, (N,L,…), oldest first), its parent's shifted by one with its own
    values appended.  Resampling carries them with the particle, so the weighted mean
    of the oldest entry is the fixed-lag smoother's estimate of frame t − L + 1 given
    the evidence up to t (path-space smoothing)."""

    def sample(key, state, parents, ctx, frame):
        k_b, k_g = jax.random.split(key)
        phi, ok, aux = base.sample(k_b, state, parents, ctx, frame)
        glob = propagate(k_g, {k: state.aux[k][parents] for k in GLOBAL_KEYS}, dt, wp)
        if lag > 1:
            now = {"lag_ground": glob["ground"], "lag_heading": glob["heading"], "lag_phi": phi}
            glob = {
                **glob,
                **{k: jnp.concatenate([state.aux[k][parents][:, 1:], v[:, None]], axis=1) for k, v in now.items()},
            }
        return phi, ok, {**aux, **glob}

    def init_aux(state):
        dtype = state.particles.dtype
        out = {**base.initial_aux(state), **{k: jnp.asarray(initial[k], dtype) for k in GLOBAL_KEYS}}
        if lag > 1:
            # the window before the first tracked frame is never read out (`_chunk`)
            now = {"lag_ground": out["ground"], "lag_heading": out["heading"], "lag_phi": state.particles}
            out.update({k: jnp.repeat(v[:, None], lag, axis=1) for k, v in now.items()})
        return out

    return proposals.Proposal(
        cache=base.cache, prepare=base.prepare, sample=sample, can_reject=base.can_reject, init_aux=init_aux
    )


def likelihood(space, lengths, foot_height, reduction: str = "sum") -> likelihood_mod.StateLikelihood:
    """The tracker part: `weighted_log_lik` of each particle's world joints (its posture
    placed by its global pose, floor contact); γ = params.gamma."""

    def fn(phi, aux, obs, ctx, params):
        joints = world_joints(_rel_joints(space, phi, lengths), aux["ground"], aux["heading"], foot_height)
        return weighted_log_lik(joints, obs, ctx.camera, params.gamma, reduction)

    return likelihood_mod.StateLikelihood(fn)


# ----------------------------------------------------------------------------- start


def _centroid_rays(camera, obs: WorldObservation):
    """Unit-depth ray (3,) through the weighted mean of a frame's keypoints, the camera
    centre (3,), and whether the frame has any keypoint.  World coordinates."""
    w = _weights(obs)
    pts = jnp.where(jnp.isfinite(obs.points2d), obs.points2d, 0.0)
    n = jnp.sum(w)
    uv = jnp.sum(w[:, None] * pts, 0) / jnp.maximum(n, 1e-12)
    dc = jnp.concatenate([(uv - camera.c) / camera.f, jnp.ones((1,), uv.dtype)])
    return camera.R.T @ dc, -camera.R.T @ camera.t, n > 0


def _hypotheses(rel, o: WorldObservation, camera, headings, depths, sc, gamma, foot_height):
    """Log-likelihoods (Z,F,K) and pelvis ground positions (Z,F,K,2) of postures rel
    (F,15,3) × headings (K,) × depths (Z,) at body scale sc, for one frame's keypoints:
    the body's centroid of observed joints is put on the camera ray through the
    keypoints' centroid at each depth, the lower heel on the floor."""
    ray, centre, _ = _centroid_rays(camera, o)
    w = _weights(o)
    rs = rel * sc
    cen = jnp.sum(w[:, None] * rs, 1) / jnp.maximum(jnp.sum(w), 1e-12)  # (F,3)
    cw = jnp.einsum("kij,fj->fki", heading_matrix(headings), cen)  # (F,K,3)
    pts = centre + depths[..., None] * ray  # (Z,3)
    ground = pts[:, None, None, :][..., jnp.array([0, 2])] - cw[None][..., jnp.array([0, 2])]  # (Z,F,K,2)
    J = world_joints(rs[None, :, None], ground, headings[None, None, :], foot_height * sc)
    # the mean: every searched frame weighs the same, however many keypoints it has
    return weighted_log_lik(J, o, camera, gamma, "mean"), ground


@jax.jit
def _scores(
    model: ActionModel,
    obs: WorldObservation,
    camera,
    lengths,
    phases,
    scales,
    headings,
    depths,
    frames,
    gamma,
    foot_height,
):
    """Summed best-depth log-likelihoods (S,P,K) of phases (P,) at frame 0 × scales (S,)
    × headings (K,) over the frames (n,) indices; a frame's posture is the phase plus
    its index (one model frame per input frame).  depths: (Z,) for every frame, or
    (T,Z) a row per frame of obs."""
    F = model.mean.shape[0]
    rel = _rel_joints(model.space, model.mean, lengths)  # (F,15,3) at scale 1

    def frame(t):
        o = jax.tree_util.tree_map(lambda a: a[t], obs)
        seen = jnp.any(o.weight > 0)
        r = rel[(phases + t) % F]
        z = depths[t] if depths.ndim == 2 else depths
        # a loop over scales bounds the memory (Z·P·K·15 points per scale)
        ll = jax.lax.map(
            lambda sc: jnp.max(_hypotheses(r, o, camera, headings, z, sc, gamma, foot_height)[0], axis=0), scales
        )
        return jnp.where(seen, ll, 0.0)

    return jnp.sum(jax.lax.map(frame, frames), axis=0)


@partial(jax.jit, static_argnames=("n",))
def _fine(
    model: ActionModel,
    obs: WorldObservation,
    camera,
    lengths,
    phase,
    heading,
    scale,
    depths,
    gamma,
    foot_height,
    n: int,
):
    """Per frame 0..n−1 the best pelvis ground position (n,2) of one hypothesis over the
    depths ((Z,), or (T,Z) a row per frame), its depth (n,), and whether the frame had
    keypoints (n,)."""
    F = model.mean.shape[0]
    rel = _rel_joints(model.space, model.mean, lengths)

    def frame(t):
        o = jax.tree_util.tree_map(lambda a: a[t], obs)
        r = rel[(phase + t) % F][None]
        z = depths[t] if depths.ndim == 2 else depths
        ll, g = _hypotheses(r, o, camera, heading[None], z, scale, gamma, foot_height)
        i = jnp.argmax(ll[:, 0, 0])
        return g[i, 0, 0], z[i], jnp.any(o.weight > 0)

    return jax.lax.map(frame, jnp.arange(n))


_SEARCH_SECONDS = 0.5


def _search_length(T: int, d: int, fps: float, seconds: float = _SEARCH_SECONDS) -> int:
    """Frames n the initial search scores: max(d, seconds·fps), fewer than the T given."""
    return max(int(d), min(int(round(seconds * fps)), int(T) - 1))


def initial_search(
    model: ActionModel,
    obs: WorldObservation,
    camera,
    lengths,
    gamma,
    wp: WorldParams,
    fps: float,
    height=None,
    n_headings: int = 36,
    n_depths: int = 48,
    n_scales: int = 13,
    depth_range=(1.0, 40.0),
    scale_range=(0.85, 1.15),
    seconds: float = _SEARCH_SECONDS,
    n_refine: int = 11,
    d: int | None = None,
    depth_window: float = 1.3,
    n_window: int = 49,
) -> Search:
    """Best phase × heading × depth (× scale) on the first frames (vectorised, traceable).

    Three stages on the first n = max(d, seconds·fps) frames, each frame at its own best
    depth (the performer moves): (1) every phase of Ψ̄ at frame 0 × ``n_headings``
    headings × ``n_depths`` geometric depths over ``depth_range`` metres, at the model
    body's size (or ``height``), on up to 6 of the frames, a frame's posture being the
    phase plus its index (one model frame per input frame); (2) at the best phase,
    ``n_scales`` body scales over ``scale_range`` (unless ``height`` is given) × headings
    within half a step of the best × ``n_window`` depths within ×/÷ ``depth_window`` of
    each frame's best depth of stage 1's hypothesis (about 8× finer than stage 1's
    steps; the scales move the best depth by their own ratio, well inside), on all n
    frames: size and depth, alike in the image, are told apart by the floor contact;
    (3) unless ``height`` is
    given or ``n_refine`` < 2, ``n_refine`` scales within one stage-2 step of its best ×
    5 headings within half a stage-2 heading step of its best, the same frames and
    depths.  The best hypothesis's per-frame pelvis positions give its speed (a line
    fitted along the heading).
    obs: WorldObservation with a leading axis of frames; lengths (12,) the model
    body's; height: None or the person's `body_height` (m, () array or number); d: the
    model's history length (default int(model.d); give it when the model is traced).
    Every argument but model, obs, camera, lengths, gamma and height is static.  -> Search
    (ground over the n frames).
    """
    d = int(model.d) if d is None else int(d)
    n = _search_length(obs.weight.shape[0], d, fps, seconds)
    dtype = model.mean.dtype
    F = model.F
    cast = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    obs_n = jax.tree_util.tree_map(lambda a: cast(a[:n]), obs)
    cam = jax.tree_util.tree_map(cast, camera)
    lengths, gamma, foot = cast(lengths), cast(gamma), cast(wp.foot_height)
    s_model = jnp.reshape(cast(height) / body_height(lengths) if height is not None else cast(1.0), (1,))
    depths_np = np.geomspace(depth_range[0], depth_range[1], n_depths)
    depths = cast(depths_np)
    # 1. phase × heading × depth at the given (or the model's) size, on a few frames
    frames = jnp.asarray(np.unique(np.linspace(0, n - 1, min(n, 6)).round().astype(int)))
    headings = cast(np.arange(n_headings) * (2 * np.pi / n_headings))
    score = _scores(model, obs_n, cam, lengths, jnp.arange(F), s_model, headings, depths, frames, gamma, foot)
    _, f, k = jnp.unravel_index(jnp.argmax(score), score.shape)
    # 2. scale × heading near the best × fine depth, on every frame; size and depth are
    # told apart by the floor contact
    step = 2 * np.pi / n_headings
    near = headings[k] + cast(np.linspace(-0.5, 0.5, 9) * step)
    scales = s_model if height is not None else cast(np.linspace(scale_range[0], scale_range[1], n_scales))
    # each frame's depth window, centred on its best depth for stage 1's hypothesis
    _, z1, _ = _fine(model, obs_n, cam, lengths, f, headings[k], s_model[0], depths, gamma, foot, n)
    fine = z1[:, None] * cast(np.geomspace(1.0 / depth_window, depth_window, n_window))  # (n,Zw)
    score2 = _scores(model, obs_n, cam, lengths, jnp.reshape(f, (1,)), scales, near, fine, jnp.arange(n), gamma, foot)
    s, _, k2 = jnp.unravel_index(jnp.argmax(score2), score2.shape)
    scale, theta, best = scales[s], near[k2], score2[s, 0, k2]
    if height is None and n_refine > 1:
        # 3. the scale 2.5 % apart is too coarse: ``n_refine`` scales within one step of
        # the best × headings within half a stage-2 step of its best (the same frames
        # and depths); the grid holds stage 2's best, so the score never drops
        ds = (scale_range[1] - scale_range[0]) / (n_scales - 1)
        scales3 = scale + cast(np.linspace(-ds, ds, n_refine))
        near3 = theta + cast(np.linspace(-0.5, 0.5, 5) * step / 8)
        score3 = _scores(
            model, obs_n, cam, lengths, jnp.reshape(f, (1,)), scales3, near3, fine, jnp.arange(n), gamma, foot
        )
        s3, _, k3 = jnp.unravel_index(jnp.argmax(score3), score3.shape)
        scale, theta, best = scales3[s3], near3[k3], score3[s3, 0, k3]
    ground, _, seen = _fine(model, obs_n, cam, lengths, f, theta, scale, fine, gamma, foot, n)
    fwd = jnp.stack([jnp.cos(theta), -jnp.sin(theta)])
    t = jnp.arange(n, dtype=dtype)
    wt = seen.astype(dtype)
    tm = jnp.sum(wt * t) / jnp.maximum(jnp.sum(wt), 1)
    along = ground @ fwd
    am_ = jnp.sum(wt * along) / jnp.maximum(jnp.sum(wt), 1)
    v = jnp.maximum(jnp.sum(wt * (t - tm) * (along - am_)) / jnp.maximum(jnp.sum(wt * (t - tm) ** 2), 1e-12) * fps, 0.0)
    # each frame's own best position is a depth-grid step and the image noise off (5-20
    # cm); the constant-velocity line through all n of them is the start the filter
    # gets: a start off by 10 cm stays in the pelvis error for seconds
    mean = jnp.sum(wt[:, None] * ground, 0) / jnp.maximum(jnp.sum(wt), 1)
    line = mean + ((t - tm) * v / fps)[:, None] * fwd
    return Search(phase=f, heading=theta, scale=scale, ground=line, speed=v, score=best)


# ----------------------------------------------------------------------------- the pipeline


class WorldTrack(NamedTuple):
    """`track_arrays`'s output (arrays only, so it maps under jit / vmap), every leading
    axis T the input frames (a vmap adds its own in front).

    joints: (T,15,3) world metres; root: (T,3) pelvis; heading: (T,) rad; estimate:
    (T,b) aSpace posture; log_lik: (T,) log mean weight (NaN on frames 0..d−1); ess:
    (T,) (NaN likewise); rate: (T,) the particles' weighted mean playback rate (NaN
    likewise); scale: () body scale; lengths: (12,) limb lengths (m); search: the
    `Search` (frames 0..d−1 come from it)."""

    joints: jnp.ndarray
    root: jnp.ndarray
    heading: jnp.ndarray
    estimate: jnp.ndarray
    log_lik: jnp.ndarray
    ess: jnp.ndarray
    rate: jnp.ndarray
    scale: jnp.ndarray
    lengths: jnp.ndarray
    search: Search


class _Begin(NamedTuple):
    """The search and the filter's start: search; lengths (12,) and foot () of the body
    found; postures (d,b) the first d; initial: the particles' global pose (dict of
    (N,…)); state: the filter's state before frame d."""

    search: Search
    lengths: jnp.ndarray
    foot: jnp.ndarray
    postures: jnp.ndarray
    initial: dict
    state: object


def _check_model(model: ActionModel) -> None:
    """Refuse a model keypoint tracking cannot use (ValueError naming the field)."""
    if model.lengths is None:
        raise ValueError("model: has no body proportions (field 'lengths'); retrain it with this version")
    if model.segments is not None:
        # the start search scans one action's phases
        raise ValueError(
            f"model: keypoint tracking takes a model of one action, this one has "
            f"{list(model.action_names)}; pick one with aspace_jax.prior.select(model, name)"
        )


def _tracker(model, params, initial, lengths, foot_height, config, wp, fps):
    base = proposals.for_variant(config.variant, model, params, min(int(config.b_filt), model.b), rates=config.rates)
    prop = proposal(base, initial, 1.0 / fps, wp, lag_frames(wp, fps))
    return filter_mod.build(
        model,
        config,
        params,
        proposal=prop,
        log_likelihood=likelihood(model.space, lengths, foot_height, config.reduction),
    )


def _head(obs: WorldObservation, config, fps) -> WorldObservation:
    """The first frames of obs (T,…) that the initial search sees (`_search_length`
    plus one, at most T): `_begin` gets no more, so its compilation does not depend on
    the sequence's length."""
    T = obs.weight.shape[0]
    k = min(T, _search_length(T, int(config.d), fps) + 1)
    return jax.tree_util.tree_map(lambda a: a[:k], obs)


def _begin(key, model, obs: WorldObservation, camera, params, height, config, wp, fps) -> _Begin:
    """The initial search on the first frames (`_head`) and the filter's state before
    frame d, its particles spread around the search's global pose (``init_*`` of wp).
    model: at fps; config, wp, fps static; d = config.d."""
    d, N = int(config.d), int(config.n_particles)
    dtype = model.mean.dtype
    lengths0 = jnp.asarray(model.lengths, dtype)
    search = initial_search(model, obs, camera, lengths0, params.gamma, wp, fps, height=height, d=d)
    s = search.scale
    lengths = lengths0 * s
    foot = jnp.asarray(wp.foot_height, dtype) * s
    postures = model.mean[(search.phase + jnp.arange(d)) % model.F]
    initial = {
        "ground": jnp.broadcast_to(search.ground[d - 1], (N, 2)),
        "heading": jnp.full((N,), search.heading),
        "turn": jnp.zeros((N,), dtype),
        "speed": jnp.full((N,), search.speed),
    }
    trk = _tracker(model, params, initial, lengths, foot, config, wp, fps)
    k_init, k_spread = jax.random.split(key)
    state = trk.init(k_init, postures)
    ks = jax.random.split(k_spread, 3)
    aux = dict(state.aux)
    aux["ground"] = aux["ground"] + wp.init_pos_std * jax.random.normal(ks[0], (N, 2), dtype)
    aux["heading"] = aux["heading"] + wp.init_heading_std * jax.random.normal(ks[1], (N,), dtype)
    aux["speed"] = jnp.maximum(aux["speed"] + wp.init_speed_std * jax.random.normal(ks[2], (N,), dtype), 0.0)
    return _Begin(search, lengths, foot, postures, initial, state._replace(aux=aux))


def _chunk(state, model, params, initial, obs, camera, lengths, foot_height, config, wp, fps):
    """`lax.scan` of the world tracker's step over frames obs (leading axis K).  ->
    (state, (estimate (K,b), joints (K,15,3), heading (K,), log_lik (K,), ess (K,),
    rate (K,)))."""
    trk = _tracker(model, params, initial, lengths, foot_height, config, wp, fps)
    ctx = Context(camera=camera, root=jnp.zeros(3, lengths.dtype), lengths=lengths)

    lag = lag_frames(wp, fps)

    def step(st, o):
        st, out = trk.step(st, o, ctx)
        if lag > 1:
            est, ground, theta = _lagged(st, 0)  # frame t − L + 1
        else:
            w = resampling.normalise(st.log_weights)
            est = out.estimate
            ground = jnp.sum(w[:, None] * st.aux["ground"], 0)
            theta = jnp.arctan2(jnp.sum(w * jnp.sin(st.aux["heading"])), jnp.sum(w * jnp.cos(st.aux["heading"])))
        J = world_joints(_rel_joints(model.space, est, lengths), ground, theta, foot_height)
        return st, (est, J, theta, out.log_lik, out.ess, out.rate)

    return jax.lax.scan(step, state, obs)


def _pad(obs: WorldObservation, k: int) -> WorldObservation:
    """``k`` frames without keypoints after the last: the steps that read the last
    frames out of the lag window (`_unlag`)."""
    if k <= 0:
        return obs
    dtype = obs.weight.dtype
    return WorldObservation(
        jnp.concatenate([obs.points2d, jnp.full((k, body.N_JOINTS, 2), jnp.nan, dtype)]),
        jnp.concatenate([obs.weight, jnp.zeros((k, body.N_JOINTS), dtype)]),
    )


def _unlag(out, lag: int, n: int):
    """`_chunk`'s outputs over n + lag − 1 steps -> n frames: step t's posture, joints
    and heading are those of frame t − lag + 1, its log-likelihood, ESS and rate its
    own."""
    est, J, theta, ll, ess, rate = out
    k = lag - 1
    return est[k : k + n], J[k : k + n], theta[k : k + n], ll[:n], ess[:n], rate[:n]


def _assemble(model, begin: _Begin, out) -> WorldTrack:
    """Frames 0..d−1 from the search, the rest from the filter's outputs ``out``
    (`_chunk`'s, T−d frames).  -> WorldTrack."""
    est, J, theta, ll, ess, rate = out
    d = begin.postures.shape[0]
    dtype = begin.lengths.dtype
    search = begin.search
    J0 = world_joints(
        _rel_joints(model.space, begin.postures, begin.lengths),
        search.ground[:d],
        jnp.full((d,), search.heading),
        begin.foot,
    )
    joints = jnp.concatenate([J0, J])
    nan = jnp.full((d,), jnp.nan, dtype)
    return WorldTrack(
        joints=joints,
        root=joints[:, body.PELVIS],
        heading=jnp.concatenate([jnp.full((d,), search.heading), theta]),
        estimate=jnp.concatenate([begin.postures, est]),
        log_lik=jnp.concatenate([nan, ll]),
        ess=jnp.concatenate([nan, ess]),
        rate=jnp.concatenate([nan, jnp.asarray(rate, dtype)]),
        scale=search.scale,
        lengths=begin.lengths,
        search=search,
    )


_STATIC = ("config", "wp", "fps")
_begin_jit = jax.jit(_begin, static_argnames=_STATIC)
_chunk_jit = jax.jit(_chunk, static_argnames=_STATIC)


def track_arrays(
    key,
    observations: WorldObservation,
    camera,
    *,
    model: ActionModel,
    fps: float,
    config: TrackerConfig,
    params: TrackerParams | None = None,
    wp: WorldParams = WorldParams(),
    height=None,
) -> WorldTrack:
    """The whole world track as one traceable function: initial search, start and a
    `lax.scan` over every frame (`track` without its checks, chunks and NumPy).

    observations: WorldObservation of (T,15,2) pixels and (T,15) weights (0 where a
    point is missing or NaN: `track` makes them so); camera: the calibrated `Camera`;
    model: the action model at ``fps`` (`frame_rate.resample_rate`), of one action
    with lengths, concrete (closed over); fps, config (its d the model's), wp: static;
    params: traced or closed over (default `TrackerParams.defaults`); height: None
    (static: the scale is searched) or the person's `body_height` (() m).  Bind the
    keyword arguments with `functools.partial` to jit it, vmap it over keys, over
    observations (and cameras) of equal T, or both.  -> WorldTrack."""
    _check_model(model)
    params = TrackerParams.defaults() if params is None else params
    d = int(config.d)
    if not isinstance(model.d, jax.core.Tracer) and int(model.d) != d:
        raise ValueError(f"config.d: the model has d={int(model.d)}, got d={d}")
    T = observations.weight.shape[0]
    if T <= d:
        raise ValueError(f"observations: need more than d={d} frames, got {T}")
    dtype = model.mean.dtype
    cast = lambda tree: jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), tree)  # noqa: E731
    obs, cam = cast(observations), cast(camera)
    height = None if height is None else jnp.asarray(height, dtype)
    begin = _begin(key, model, _head(obs, config, float(fps)), cam, params, height, config, wp, float(fps))
    lag = lag_frames(wp, fps)
    tracked = _pad(jax.tree_util.tree_map(lambda a: a[d:], obs), lag - 1)
    _, out = _chunk(
        begin.state, model, params, begin.initial, tracked, cam, begin.lengths, begin.foot, config, wp, float(fps)
    )
    return _assemble(model, begin, _unlag(out, lag, T - d))


def track(
    key,
    model: ActionModel,
    points2d,
    weight,
    camera,
    fps: float,
    config: TrackerConfig | None = None,
    params: TrackerParams | None = None,
    wp: WorldParams = WorldParams(),
    height=None,
    chunk_frames: int = 256,
    progress=None,
) -> WorldResult:
    """Track 2D keypoints with nothing but the camera: root, heading, body size, first
    postures estimated (module docstring).

    points2d (T,15,2) pixels (NaN where missing); weight (T,15) confidences in [0,1];
    camera: the calibrated `Camera` (world Y up, floor y = 0); fps: the keypoints' rate
    (the model is resampled to it); config / params: the posture tracker's (its d must
    be the resampled model's, `frame_rate.resample_rate`; its rates are the match's
    playback rates; default PFT with the mean over the keypoints, `REDUCTION`, at the
    one rate); height: the person's
    `body_height` in metres, or None to estimate it; chunk_frames: frames per jitted
    call (progress(done, total) is called after each).  The same pieces as
    `track_arrays`, whose result it equals for the same key, checked and in chunks.
    -> WorldResult (frames 0..d−1 from the initial search, the rest filtered).
    """
    _check_model(model)
    pts = np.asarray(points2d, float)
    w = np.asarray(weight, float)
    if pts.ndim != 3 or pts.shape[1:] != (body.N_JOINTS, 2):
        raise ValueError(f"points2d: expected shape (T, {body.N_JOINTS}, 2), got {pts.shape}")
    if w.shape != pts.shape[:2]:
        raise ValueError(f"weight: expected shape {pts.shape[:2]}, got {w.shape}")
    if np.any(~np.isfinite(w)) or np.any((w < 0) | (w > 1)):
        raise ValueError("weight: confidences must be finite and in [0, 1]")
    w = np.where(np.all(np.isfinite(pts), -1), w, 0.0)
    if height is not None and not (np.isfinite(height) and height > 0):
        raise ValueError(f"height: expected a positive number of metres, got {height}")
    m = frame_rate.resample_rate(model, fps)
    config = config or TrackerConfig.defaults("pft", d=int(m.d), reduction=REDUCTION)
    params = params or TrackerParams.defaults()
    d = int(m.d)
    if int(config.d) != d:
        raise ValueError(f"config.d: the model at {fps:g} fps has d={d}, got d={config.d}")
    T = pts.shape[0]
    if T <= d:
        raise ValueError(f"points2d: need more than d={d} frames, got {T}")
    dtype = m.mean.dtype
    fps = float(fps)
    cam = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), camera)
    obs = WorldObservation(jnp.asarray(pts, dtype), jnp.asarray(w, dtype))
    h = None if height is None else jnp.asarray(height, dtype)
    begin = _begin_jit(key, m, _head(obs, config, fps), cam, params, h, config=config, wp=wp, fps=fps)
    # chunks of a fixed length (one compilation), the last one padded with empty frames
    # (after the last real one, so they change nothing before it); progress(done, total)
    # after each
    n_track = T - d
    lag = lag_frames(wp, fps)
    tracked = _pad(jax.tree_util.tree_map(lambda x: x[d:], obs), lag - 1)
    total = n_track + lag - 1
    chunk = int(min(chunk_frames, total))
    state, outs = begin.state, []
    for a in range(0, total, chunk):
        o = jax.tree_util.tree_map(lambda x: x[a : a + chunk], tracked)
        k = o.weight.shape[0]
        o = _pad(o, chunk - k)
        state, out = _chunk_jit(
            state, m, params, begin.initial, o, cam, begin.lengths, begin.foot, config=config, wp=wp, fps=fps
        )
        outs.append(jax.tree_util.tree_map(lambda x: x[:k], out))
        if progress is not None:
            progress(a + k, total)
    out = _unlag(tuple(jnp.concatenate(parts) for parts in zip(*outs)), lag, n_track)
    res = jax.device_get(_assemble(m, begin, out))
    return WorldResult(
        joints=res.joints,
        root=res.root,
        heading=res.heading,
        estimate=res.estimate,
        log_lik=res.log_lik,
        ess=res.ess,
        rate=res.rate,
        scale=float(res.scale),
        lengths=res.lengths,
        fps=fps,
        search=begin.search,
        d=d,
    )


# ----------------------------------------------------------------------------- from files, to files


def track_keypoints(
    key,
    model: ActionModel,
    kp,
    spec,
    fps: float,
    config: TrackerConfig | None = None,
    params: TrackerParams | None = None,
    wp: WorldParams = WorldParams(),
    height=None,
    min_confidence: float = 0.0,
    progress=None,
) -> WorldResult:
    """`track` on a `keypoints.Keypoints` record seen by a `camera.CameraSpec`: pixels
    brought to square pixels (`camera.square_pixels`), keypoints under
    ``min_confidence`` masked, confidences as the likelihood's weights."""

    if min_confidence > 0:
        kp = kp_mod.mask_low_confidence(kp, min_confidence)
    pts = np.asarray(camera_mod.square_pixels(np.asarray(kp.points, float), spec))
    return track(
        key,
        model,
        pts,
        np.asarray(kp.confidence, float),
        spec.camera,
        fps,
        config,
        params,
        wp,
        height=height,
        progress=progress,
    )


def result_dict(res: WorldResult, frames=None) -> dict:
    """The JSON output of a world track: fps, joint_names, frames, joints (T,15,3) world
    metres, root (T,3), heading (T,) rad, log_likelihood and ess per frame (None for the
    initial search's frames), the body scale, its height and limb lengths."""
    T = res.joints.shape[0]
    frames = np.arange(T) if frames is None else np.asarray(frames)
    none_nan = lambda a: [None if not np.isfinite(v) else float(v) for v in np.asarray(a, float)]  # noqa: E731
    return {
        "fps": float(res.fps),
        "joint_names": list(body.JOINTS),
        "frames": [int(f) for f in frames],
        "joints": np.round(res.joints, 6).tolist(),
        "root": np.round(res.root, 6).tolist(),
        "heading": np.round(res.heading, 6).tolist(),
        "log_likelihood": none_nan(res.log_lik),
        "ess": none_nan(res.ess),
        "rate": none_nan(res.rate),
        "scale": float(res.scale),
        "height_m": float(body_height(res.lengths)),
        "lengths": dict(zip(body.LIMB_NAMES, np.round(res.lengths, 6).tolist())),
        "initial_frames": int(res.d),
    }


def write_json(path, res: WorldResult, frames=None, extra: dict | None = None) -> None:
    """`result_dict` (plus ``extra``) as strict JSON, written whole (`data.atomic_write`)."""

    obj = {**result_dict(res, frames), **(extra or {})}
    atomic_write(path, lambda fh: json.dump(obj, fh, allow_nan=False), binary=False)


def write_csv(path, res: WorldResult, frames=None) -> None:
    """The world joints as CSV rows ``frame,joint,x,y,z`` (metres)."""

    T = res.joints.shape[0]
    frames = np.arange(T) if frames is None else np.asarray(frames)

    def write(fh):
        fh.write("frame,joint,x,y,z\n")
        for t in range(T):
            for j, name in enumerate(body.JOINTS):
                x, y, z = res.joints[t, j]
                fh.write(f"{int(frames[t])},{name},{x:.6f},{y:.6f},{z:.6f}\n")

    atomic_write(path, write, binary=False)
