"""The start: the phase of Ψ̄, heading, depth and (unless the height is given) body
scale that best explain the first frames' keypoints, with nothing from the ground truth.

Every phase of Ψ̄ × heading × depth (× scale) is scored on the first frames with the
confidence-weighted eq. 5.10 (vectorised), assuming the performer advances one model
frame per input frame; a hypothesis places the body's centroid of observed joints on
the camera ray through the keypoints' centroid, at each depth, its lower heel on the
floor, so that a body too near or too far lands its feet at the wrong image rows.  The
finer stages score each frame's depths only near that frame's best depth of the coarse
stage, and every stage forms a posture × heading's camera coordinates once for all the
depths it tries (`depth_scores`), which keeps the search cheap."""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax.core import body
from aspace_jax.core.camera import MIN_DEPTH
from aspace_jax.core.camera import depth as camera_depth
from aspace_jax.prior.action_model import ActionModel
from aspace_jax.world.geometry import body_height, heading_matrix, posture_joints, world_joints
from aspace_jax.world.keypoint_likelihood import keypoint_weights, weighted_log_lik
from aspace_jax.world.state import WorldObservation, WorldParams

#: the body scales stage 2 searches about a given height (±2 sd, `WorldParams.height_sd`)
HEIGHT_STEPS = 9
#: the body scales stage 2 searches (`initial_search`, unless the height is given)
SCALE_RANGE = (0.85, 1.15)
#: the depths (m) stage 1 searches
DEPTH_RANGE = (1.0, 40.0)
#: a walker's pelvis height (m), where `edge_notes` measures the depth
PELVIS_HEIGHT = 1.0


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


def _centroid_rays(camera, obs: WorldObservation):
    """Unit-depth ray (3,) through the weighted mean of a frame's keypoints, the camera
    centre (3,), and whether the frame has any keypoint.  World coordinates."""
    w = keypoint_weights(obs)
    pts = jnp.where(jnp.isfinite(obs.points2d), obs.points2d, 0.0)
    n = jnp.sum(w)
    uv = jnp.sum(w[:, None] * pts, 0) / jnp.maximum(n, 1e-12)
    dc = jnp.concatenate([(uv - camera.c) / camera.f, jnp.ones((1,), uv.dtype)])
    return camera.R.T @ dc, -camera.R.T @ camera.t, n > 0


def hypotheses(rel, o: WorldObservation, camera, headings, depths, sc, gamma, foot_height):
    """Log-likelihoods (Z,F,K) and pelvis ground positions (Z,F,K,2) of postures rel
    (F,15,3) × headings (K,) × depths (Z,) at body scale sc, for one frame's keypoints:
    the body's centroid of observed joints is put on the camera ray through the
    keypoints' centroid at each depth, the lower heel on the floor."""
    ray, centre, _ = _centroid_rays(camera, o)
    w = keypoint_weights(o)
    rs = rel * sc
    cen = jnp.sum(w[:, None] * rs, 1) / jnp.maximum(jnp.sum(w), 1e-12)  # (F,3)
    cw = jnp.einsum("kij,fj->fki", heading_matrix(headings), cen)  # (F,K,3)
    pts = centre + depths[..., None] * ray  # (Z,3)
    ground = pts[:, None, None, :][..., jnp.array([0, 2])] - cw[None][..., jnp.array([0, 2])]  # (Z,F,K,2)
    J = world_joints(rs[None, :, None], ground, headings[None, None, :], foot_height * sc)
    # the mean: every searched frame weighs the same, however many keypoints it has
    return weighted_log_lik(J, o, camera, gamma, "mean"), ground


def depth_scores(rel, o: WorldObservation, camera, headings, depths, sc, gamma, foot_height):
    """The log-likelihoods of `hypotheses` in the search's fast layout, (P,K,Z): postures
    rel (P,15,3) × headings (K,) × depths (Z,), depth the minor axis.

    Placed on the ray, a hypothesis's joints are X(z) = A + z·(ray_x, 0, ray_z): A, the
    joints about their centroid turned to the heading, moved to the camera centre and
    lifted to the floor, does not depend on the depth. So the camera coordinates are
    a + z·β (a = R·A + t, β = R·(ray_x, 0, ray_z)), formed once per posture × heading,
    and each depth costs a multiply-add per axis, the division and the distance, along a
    long vectorised axis. The same sums as `hypotheses` in another order: equal to
    rounding."""
    ray, centre, _ = _centroid_rays(camera, o)
    w = keypoint_weights(o)
    n = jnp.sum(w)
    rs = rel * sc
    cen = jnp.sum(w[:, None] * rs, 1) / jnp.maximum(n, 1e-12)  # (P,3)
    c, s = jnp.cos(headings)[None, :, None], jnp.sin(headings)[None, :, None]  # (1,K,1)
    dx, dz = (rs[..., 0] - cen[:, 0:1])[:, None], (rs[..., 2] - cen[:, 2:3])[:, None]  # (P,1,15)
    heel = jnp.minimum(rs[:, body.L_HEEL, 1], rs[:, body.R_HEEL, 1])  # a yaw leaves heights alone
    A = (
        c * dx + s * dz + centre[0],
        (rs[..., 1] + (foot_height * sc - heel)[:, None])[:, None],
        c * dz - s * dx + centre[2],
    )
    R, t = camera.R, camera.t
    a = [R[i, 0] * A[0] + R[i, 1] * A[1] + R[i, 2] * A[2] + t[i] for i in range(3)]  # (P,K,15) each
    beta = [R[i, 0] * ray[0] + R[i, 2] * ray[2] for i in range(3)]
    z = depths  # (Z,)
    xc = [a[i][..., None] + z * beta[i] for i in range(3)]  # (P,K,15,Z)
    fz = camera.f / jnp.maximum(xc[2], MIN_DEPTH)
    pts = jnp.where((w > 0)[:, None], o.points2d, 0.0)  # a weight > 0 is a finite keypoint
    du = fz * xc[0] + camera.c[0] - pts[:, 0, None]
    dv = fz * xc[1] + camera.c[1] - pts[:, 1, None]
    dist = jnp.sqrt(jnp.maximum(du * du + dv * dv, 1e-30))
    total = jnp.sum(w[:, None] * dist, axis=-2)  # (P,K,Z)
    pelvis_depth = jnp.maximum(a[2][..., body.PELVIS, None] + z * beta[2], MIN_DEPTH)
    return jnp.where(n > 0, -gamma * (pelvis_depth / camera.f) * (total / jnp.maximum(n, 1e-12)), 0.0)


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
    rel = posture_joints(model.space, model.mean, lengths)  # (F,15,3) at scale 1

    def frame(t):
        o = jax.tree_util.tree_map(lambda a: a[t], obs)
        seen = jnp.any(o.weight > 0)
        r = rel[(phases + t) % F]
        z = depths[t] if depths.ndim == 2 else depths
        # frames and scales batched: `depth_scores` reduces over the joints in the same
        # fusion, so what is held is one (P,K,Z) score table per frame and scale
        ll = jax.vmap(lambda sc: jnp.max(depth_scores(r, o, camera, headings, z, sc, gamma, foot_height), axis=-1))(
            scales
        )
        return jnp.where(seen, ll, 0.0)

    return jnp.sum(jax.vmap(frame)(frames), axis=0)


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
    rel = posture_joints(model.space, model.mean, lengths)

    def frame(t):
        o = jax.tree_util.tree_map(lambda a: a[t], obs)
        r = rel[(phase + t) % F][None]
        z = depths[t] if depths.ndim == 2 else depths
        ll, g = hypotheses(r, o, camera, heading[None], z, scale, gamma, foot_height)
        i = jnp.argmax(ll[:, 0, 0])
        return g[i, 0, 0], z[i], jnp.any(o.weight > 0)

    return jax.lax.map(frame, jnp.arange(n))


_SEARCH_SECONDS = 0.5


def search_length(T: int, d: int, fps: float, seconds: float = _SEARCH_SECONDS) -> int:
    """Frames n the initial search scores: max(d, seconds·fps), fewer than the T given."""
    return max(int(d), min(int(round(seconds * fps)), int(T) - 1))


def _best_scale_heading(model, obs, camera, lengths, phase, scales, headings, depths, gamma, foot, n, log_prior=None):
    """The best of phase () × scales (S,) × headings (K,) on frames 0..n−1 of obs, at
    the depths (n,Z) a row per frame (`_scores`), plus ``log_prior`` (S,) of the scales
    when given.  -> (scale, heading, its summed score)."""
    frames = jnp.arange(n)
    score = _scores(
        model, obs, camera, lengths, jnp.reshape(phase, (1,)), scales, headings, depths, frames, gamma, foot
    )
    if log_prior is not None:
        score = score + log_prior[:, None, None]
    s, _, k = jnp.unravel_index(jnp.argmax(score), score.shape)
    return scales[s], headings[k], score[s, 0, k]


def _speed_line(ground, seen, theta, fps, dtype):
    """The constant-velocity line along heading θ through per-frame pelvis positions
    ground (n,2) of the frames seen (n,) bool, times in frames at fps.  -> (the line's
    positions (n,2), its speed () m/s, at least 0)."""
    n = ground.shape[0]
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
    return mean + ((t - tm) * v / fps)[:, None] * fwd, v


def edge_notes(search: Search, camera, height_given: bool, given_scale=None, height_sd: float = 0.0) -> list[str]:
    """Where a `Search` (of `initial_search` at the default ranges) ended at the edge of
    what it searched, as sentences for a warning: a body scale at or past `SCALE_RANGE`'s
    ends (stage 3 refines one stage-2 step past them), or a searched frame's depth from
    the camera within 10 % of `DEPTH_RANGE`'s ends.  Either means the best hypothesis may
    lie outside: the size and depth found are not to be trusted.  Host-side (floats).
    camera: the `Camera`; height_given: the search was given the height (no scale
    search over `SCALE_RANGE`); given_scale, height_sd: that height as a body scale and
    its relative sd, when the search moved within ±2 sd of it: a scale found at that
    window's edge (beyond 1.9 sd) says the height fits badly.  -> [] when none."""
    notes = []
    lo, hi = SCALE_RANGE
    s = float(search.scale)
    if height_given and given_scale is not None and height_sd > 0:
        r = s / float(given_scale) - 1.0
        if abs(r) >= 1.9 * height_sd:
            notes.append(
                f"the given height fits badly: the keypoints fit best at {100 * r:+.1f} % of it, the edge of the "
                f"±{200 * height_sd:g} % searched; check the height (heel to head joint) and the camera"
            )
    if not height_given and not lo < s < hi:
        notes.append(
            f"the body scale {s:.3f} is at the edge of the search's range {lo:g}-{hi:g} (the model's body "
            f"times that: {'smaller' if s <= lo else 'larger'} may fit better); check the camera's focal "
            f"length and image size, or give the height"
        )
    g = np.asarray(search.ground, float)
    # the depth the search placed the body at is its centroid's: about pelvis height
    world = np.stack([g[:, 0], np.full(len(g), PELVIS_HEIGHT), g[:, 1]], axis=1)
    z = np.asarray(camera_depth(camera, world), float)
    near, far = DEPTH_RANGE
    if z.size and (z.min() < 1.1 * near or z.max() > far / 1.1):
        notes.append(
            f"the person's depth from the camera ({z.min():.1f}-{z.max():.1f} m) is at the edge of the "
            f"search's range {near:g}-{far:g} m; check the camera"
        )
    return notes


def _scale_grid(s0, given: bool, sd: float, scale_range, n_scales: int, cast):
    """Stage 2's body scales, stage 3's offsets about the best (a function of their
    count; None: no stage 3) and the scales' log prior (a function; None for flat): over
    ``scale_range`` when no height is given; the given height's scale ``s0`` alone when
    ``sd`` is 0; else `HEIGHT_STEPS` scales within ±2 sd of it, Gaussian."""
    if not given:
        ds = (scale_range[1] - scale_range[0]) / (n_scales - 1)
        grid = cast(np.linspace(scale_range[0], scale_range[1], n_scales))
        return grid, lambda k: cast(np.linspace(-ds, ds, k)), lambda sc: None
    if sd <= 0:
        return jnp.reshape(s0, (1,)), None, lambda sc: None
    ds = 4.0 * sd / (HEIGHT_STEPS - 1)
    scales = s0 * (1.0 + cast(np.linspace(-2.0 * sd, 2.0 * sd, HEIGHT_STEPS)))
    return scales, lambda k: s0 * cast(np.linspace(-ds, ds, k)), lambda sc: -0.5 * ((sc / s0 - 1.0) / sd) ** 2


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
    depth_range=DEPTH_RANGE,
    scale_range=SCALE_RANGE,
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
    ``n_scales`` body scales over ``scale_range`` (with ``height`` given: `HEIGHT_STEPS`
    scales within ±2 ``wp.height_sd`` of it, each scored with its Gaussian log prior;
    ``height_sd`` 0: the height alone) × headings
    within half a step of the best × ``n_window`` depths within ×/÷ ``depth_window`` of
    each frame's best depth of stage 1's hypothesis (about 8× finer than stage 1's
    steps; the scales move the best depth by their own ratio, well inside), on all n
    frames: size and depth, alike in the image, are told apart by the floor contact;
    (3) unless ``n_refine`` < 2 or the height is held, ``n_refine`` scales within a
    stage-2 step of its best (the same prior) × 5 headings within half a stage-2
    heading step of its best, the same frames and depths.  The best hypothesis's
    pelvis positions give its speed (a line along the heading, `_speed_line`).
    obs: WorldObservation, frames first; lengths (12,) the model body's; height: None or
    the person's `body_height` (m); d: the model's history length (default
    int(model.d); give it when the model is traced).  All but model, obs, camera,
    lengths, gamma and height are static.  -> Search (ground over the n frames)."""
    d = int(model.d) if d is None else int(d)
    n = search_length(obs.weight.shape[0], d, fps, seconds)
    dtype = model.mean.dtype
    cast = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    obs_n = jax.tree_util.tree_map(lambda a: cast(a[:n]), obs)
    cam = jax.tree_util.tree_map(cast, camera)
    lengths, gamma, foot = cast(lengths), cast(gamma), cast(wp.foot_height)
    s_model = jnp.reshape(cast(height) / body_height(lengths) if height is not None else cast(1.0), (1,))
    depths = cast(np.geomspace(depth_range[0], depth_range[1], n_depths))
    # 1. phase × heading × depth at the given (or the model's) size, on a few frames
    frames = jnp.asarray(np.unique(np.linspace(0, n - 1, min(n, 6)).round().astype(int)))
    headings = cast(np.arange(n_headings) * (2 * np.pi / n_headings))
    score = _scores(model, obs_n, cam, lengths, jnp.arange(model.F), s_model, headings, depths, frames, gamma, foot)
    _, f, k = jnp.unravel_index(jnp.argmax(score), score.shape)
    # 2. scale × heading near the best × fine depth, on every frame (floor contact tells size from depth)
    step = 2 * np.pi / n_headings
    near = headings[k] + cast(np.linspace(-0.5, 0.5, 9) * step)
    sd = float(wp.height_sd)
    scales, offsets, prior = _scale_grid(s_model[0], height is not None, sd, scale_range, n_scales, cast)
    # each frame's depth window, centred on its best depth for stage 1's hypothesis
    _, z1, _ = _fine(model, obs_n, cam, lengths, f, headings[k], s_model[0], depths, gamma, foot, n)
    fine = z1[:, None] * cast(np.geomspace(1.0 / depth_window, depth_window, n_window))  # (n,Zw)
    scale, theta, best = _best_scale_heading(
        model, obs_n, cam, lengths, f, scales, near, fine, gamma, foot, n, prior(scales)
    )
    if offsets is not None and n_refine > 1:
        # 3. the scale a stage-2 step apart is too coarse: ``n_refine`` scales within one
        # step of the best × headings within half a stage-2 step of its best (the same
        # frames and depths); the grid holds stage 2's best, so the score never drops
        scales3 = scale + offsets(n_refine)
        near3 = theta + cast(np.linspace(-0.5, 0.5, 5) * step / 8)
        scale, theta, best = _best_scale_heading(
            model, obs_n, cam, lengths, f, scales3, near3, fine, gamma, foot, n, prior(scales3)
        )
    ground, _, seen = _fine(model, obs_n, cam, lengths, f, theta, scale, fine, gamma, foot, n)
    line, v = _speed_line(ground, seen, theta, fps, dtype)
    return Search(phase=f, heading=theta, scale=scale, ground=line, speed=v, score=best)
