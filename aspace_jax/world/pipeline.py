"""The world tracker's pipeline: the initial search, the filter's start around its
global pose, the filter over the remaining frames, and the fixed-lag readout.

The posture part of each particle is the tracker's own (PFT / NPFT proposal, posture
filter, subsequence matching at ``config.rates``' playback paces); the world proposal
(`dynamics.proposal`) wraps it and adds the global pose to the particles' ``aux``, the
likelihood scores their world joints (`keypoint_likelihood.likelihood`).  The model is
resampled to the input's frame rate first (`frame_rate.resample_rate`), and the
output of frame t is read ``lag_s`` seconds later (`WorldParams.lag_s`).  The playback
rates match the history against Ψ̄ played at several paces, so a walker faster or
slower than the mean cycle is followed; the root's speed is a state of its own, so a
posture at another pace does not carry the body's depth with it.

`track_arrays` is the whole pipeline as one traceable function (jit, vmap over keys or
sequences); `track` is the same pieces behind input checks, in chunks with a progress
callback, returning NumPy.  Both give world joints (T,15,3) for every frame."""

from __future__ import annotations

import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax.core import body
from aspace_jax.prior import frame_rate
from aspace_jax.prior.action_model import ActionModel
from aspace_jax.tracker import filter as filter_mod
from aspace_jax.tracker import person as person_mod
from aspace_jax.tracker import proposals, resampling
from aspace_jax.tracker.person import PersonConfig, PersonState
from aspace_jax.tracker.state import Context, TrackerConfig, TrackerParams
from aspace_jax.world import person_offset
from aspace_jax.world import proportions as proportions_mod
from aspace_jax.world.dynamics import lag_frames, lagged_estimate, proposal, weighted_circular_mean
from aspace_jax.world.geometry import body_height, posture_joints, world_joints
from aspace_jax.world.keypoint_likelihood import REDUCTION, likelihood
from aspace_jax.world.results import WorldResult, WorldTrack
from aspace_jax.world.search import Search, edge_notes, initial_search, search_length
from aspace_jax.world.state import WorldObservation, WorldParams


class _Begin(NamedTuple):
    """The search and the filter's start: search; lengths (12,) and foot () of the body
    found; postures (d,b) the first d; initial: the particles' global pose (dict of
    (N,…)); state: the filter's state before frame d; belief, props: the prior beliefs
    about the person's offset (`person.init`) and limb proportions (`proportions.init`),
    each None when it is not estimated."""

    search: Search
    lengths: jnp.ndarray
    foot: jnp.ndarray
    postures: jnp.ndarray
    initial: dict
    state: object
    belief: PersonState | None = None
    props: PersonState | None = None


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
        log_likelihood=likelihood(model.space, lengths, foot_height, config.reduction, wp.leg_swap),
    )


def _head(obs: WorldObservation, config, fps) -> WorldObservation:
    """The first frames of obs (T,…) that the initial search sees (`search.search_length`
    plus one, at most T): `_begin` gets no more, so its compilation does not depend on
    the sequence's length."""
    T = obs.weight.shape[0]
    k = min(T, search_length(T, int(config.d), fps) + 1)
    return jax.tree_util.tree_map(lambda a: a[:k], obs)


def _begin(
    key, model, obs: WorldObservation, camera, params, height, config, wp, fps, person=None, proportions=None
) -> _Begin:
    """The initial search on the first frames (`_head`) and the filter's state before
    frame d, its particles spread around the search's global pose (``init_*`` of wp),
    and the prior beliefs about the person's offset (person: a `PersonConfig`, or None
    for none) and limb proportions (proportions: a `ProportionsConfig` or None).  model:
    at fps; config, wp, fps, person, proportions static; d = config.d."""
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
    belief = None if person is None else person_mod.init(model, person)
    # a given height holds for the body's size: the ratios may reshape it only within
    # the height's prior (the search already weighed that prior against the keypoints)
    height_sd = None if height is None else float(wp.height_sd)
    props = None if proportions is None else proportions_mod.init(proportions, dtype, lengths, height_sd)
    return _Begin(search, lengths, foot, postures, initial, state._replace(aux=aux), belief, props)


def _chunk(
    carry, model, params, initial, obs, camera, lengths, foot_height, config, wp, fps, person=None, proportions=None
):
    """`lax.scan` of the world tracker's step over frames obs (leading axis K), from
    carry = (the filter's state, the beliefs about the person's offset and proportions,
    each None when not estimated).  With person (a `PersonConfig`) each frame is tracked
    with the model shifted by the belief's mean (`person.with_offset`), which is then
    updated on the frame's keypoints (`person_offset.update`); with proportions (a
    `ProportionsConfig`) likewise with the limb lengths of that belief's mean
    (`proportions.update`; ``lengths`` are the search's L₀).  The lagged readout of frame
    t − L + 1 places its posture with the beliefs in force at frame t (the latest).
    -> (carry, (estimate (K,b), joints (K,15,3), heading (K,), log_lik (K,), ess (K,),
    rate (K,), the particles' weighted covariance of the pelvis ground position about the
    estimate (K,2,2)))."""
    fixed = _tracker(model, params, initial, lengths, foot_height, config, wp, fps)
    ctx = Context(camera=camera, root=jnp.zeros(3, lengths.dtype), lengths=lengths)

    lag = lag_frames(wp, fps)

    def step(carry, o):
        st, belief, props = carry
        shifted = model if belief is None else person_mod.with_offset(model, belief.mean)
        L = lengths if props is None else proportions_mod.lengths(lengths, props.mean, proportions)
        same = belief is None and props is None
        trk = fixed if same else _tracker(shifted, params, initial, L, foot_height, config, wp, fps)
        st, out = trk.step(st, o, ctx)
        w = resampling.normalise(st.log_weights)
        # the filter's own estimate of frame t's global pose (unused, and left out of the
        # program, with the lag and neither estimate)
        ground_t = jnp.sum(w[:, None] * st.aux["ground"], 0)
        theta_t = weighted_circular_mean(w, st.aux["heading"])
        if belief is not None:
            # on the filter's own estimate of frame t, not the lagged readout
            belief = person_offset.update(
                belief, model.space, out.estimate, ground_t, theta_t, L, foot_height, o, camera, person
            )
        if props is not None:
            props = proportions_mod.update(
                props, shifted.space, out.estimate, ground_t, theta_t, lengths, foot_height, o, camera, proportions
            )
        if lag > 1:
            est, ground, theta = lagged_estimate(st, 0)  # frame t − L + 1
            cloud = st.aux["lag_ground"][:, 0]
        else:
            est, ground, theta = out.estimate, ground_t, theta_t
            cloud = st.aux["ground"]
        # the particles' spread about the estimate: how well the evidence pins the root
        dev = cloud - ground
        cov = jnp.einsum("n,ni,nj->ij", w, dev, dev)
        J = world_joints(posture_joints(shifted.space, est, L), ground, theta, foot_height)
        # a frame with no keypoint is no evidence: its log-likelihood (0) and ESS (N) would
        # flatter the fit statistics, so they are NaN, as on the search's frames
        seen = jnp.any((o.weight > 0) & jnp.all(jnp.isfinite(o.points2d), axis=-1))
        nan = jnp.asarray(jnp.nan, out.log_lik.dtype)
        outs = (est, J, theta, jnp.where(seen, out.log_lik, nan), jnp.where(seen, out.ess, nan), out.rate, cov)
        return (st, belief, props), outs

    return jax.lax.scan(step, carry, obs)


def _pad(obs: WorldObservation, k: int) -> WorldObservation:
    """``k`` frames without keypoints after the last: the steps that read the last
    frames out of the lag window (`_unlag`)."""
    if k <= 0:
        return obs
    dtype = obs.weight.dtype
    xp = np if isinstance(obs.weight, np.ndarray) else jnp  # NumPy in `track`: no compilation per length
    return WorldObservation(
        xp.concatenate([obs.points2d, xp.full((k, body.N_JOINTS, 2), np.nan, dtype)]),
        xp.concatenate([obs.weight, xp.zeros((k, body.N_JOINTS), dtype)]),
    )


def _unlag(out, lag: int, n: int):
    """`_chunk`'s outputs over n + lag − 1 steps -> n frames: step t's posture, joints,
    heading and root spread are those of frame t − lag + 1, its log-likelihood, ESS and
    rate its own."""
    est, J, theta, ll, ess, rate, cov = out
    k = lag - 1
    return est[k : k + n], J[k : k + n], theta[k : k + n], ll[:n], ess[:n], rate[:n], cov[k : k + n]


def _assemble(model, begin: _Begin, out, belief=None, props=None, proportions=None) -> WorldTrack:
    """Frames 0..d−1 from the search, the rest from the filter's outputs ``out``
    (`_chunk`'s, T−d frames); belief, props: the final beliefs about the person's
    offset and proportions, or None; proportions: the `ProportionsConfig` of props.
    Outputs ``out`` as NumPy arrays (`track`) are joined in NumPy, so that no eager
    operation compiles for the clip's length.  -> WorldTrack."""
    est, J, theta, ll, ess, rate, cov = out
    xp = np if isinstance(J, np.ndarray) else jnp
    d = begin.postures.shape[0]
    dtype = begin.lengths.dtype
    search = begin.search
    J0 = world_joints(
        posture_joints(model.space, begin.postures, begin.lengths),
        search.ground[:d],
        jnp.full((d,), search.heading),
        begin.foot,
    )
    joints = xp.concatenate([xp.asarray(J0), J])
    nan = xp.full((d,), np.nan, dtype)
    # the search's heading in the filter's range (arctan2's [−π, π]): the grid it searched is [0, 2π)
    heading0 = xp.asarray(jnp.full((d,), jnp.arctan2(jnp.sin(search.heading), jnp.cos(search.heading))))
    return WorldTrack(
        joints=joints,
        root=joints[:, body.PELVIS],
        heading=xp.concatenate([heading0, theta]),
        estimate=xp.concatenate([xp.asarray(begin.postures), est]),
        log_lik=xp.concatenate([nan, ll]),
        ess=xp.concatenate([nan, ess]),
        rate=xp.concatenate([nan, xp.asarray(rate, dtype)]),
        scale=search.scale,
        lengths=begin.lengths if props is None else proportions_mod.lengths(begin.lengths, props.mean, proportions),
        search=search,
        root_cov=xp.concatenate([xp.full((d, 2, 2), np.nan, dtype), cov]),
        person=belief,
        proportions=props,
    )


_STATIC = ("config", "wp", "fps", "person", "proportions")
#: frames per jitted call of `track`'s filter. Every clip runs in chunks of this length,
#: the last one padded, so one compiled program serves clips of any length (a length of
#: its own cost a compilation of several seconds per clip); the padding costs at most
#: CHUNK_FRAMES − 1 empty steps, and a chunk of 16 costs no more per frame than longer ones.
CHUNK_FRAMES = 16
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
    person: PersonConfig | None = None,
    proportions: proportions_mod.ProportionsConfig | None = proportions_mod.ProportionsConfig(),
) -> WorldTrack:
    """The whole world track as one traceable function: initial search, start and a
    `lax.scan` over every frame (`track` without its checks, chunks and NumPy).

    observations: WorldObservation of (T,15,2) pixels and (T,15) weights (0 where a
    point is missing or NaN: `track` makes them so); camera: the calibrated `Camera`;
    model: the action model at ``fps`` (`frame_rate.resample_rate`), of one action
    with lengths, concrete (closed over); fps, config (its d the model's), wp: static;
    params: traced or closed over (default `TrackerParams.defaults`); height: None
    (static: the scale is searched) or the person's `body_height` (() m); person
    (static): a `PersonConfig` to estimate the person's posture offset online (the
    model needs a person prior, `train --person`), None (default) for none;
    proportions (static): the `ProportionsConfig` of the limb proportions estimated
    online (`aspace_jax.world.proportions`; default its defaults), None for the model's
    proportions at the searched scale.  Bind the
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
    person = None if person is None else person.validate()
    proportions = None if proportions is None else proportions.validate()
    begin = _begin(
        key, model, _head(obs, config, float(fps)), cam, params, height, config, wp, float(fps), person, proportions
    )
    lag = lag_frames(wp, fps)
    tracked = _pad(jax.tree_util.tree_map(lambda a: a[d:], obs), lag - 1)
    (_, belief, props), out = _chunk(
        (begin.state, begin.belief, begin.props),
        model,
        params,
        begin.initial,
        tracked,
        cam,
        begin.lengths,
        begin.foot,
        config,
        wp,
        float(fps),
        person,
        proportions,
    )
    return _assemble(model, begin, _unlag(out, lag, T - d), belief, props, proportions)


def _checked_inputs(points2d, weight, height):
    """`track`'s inputs checked (ValueError naming the argument): points2d (T,15,2) and
    weight (T,15) as float arrays, a non-finite point's weight 0."""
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
    return pts, w


def _chunked(
    begin: _Begin, model, params, tracked, cam, config, wp, fps, chunk_frames, progress, person=None, proportions=None
):
    """`_chunk_jit` over the frames tracked (leading axis K) from begin's state, in
    chunks of ``chunk_frames`` whatever K (one compilation for every length of clip), the
    last one padded with empty frames (after the last real one, so they change nothing
    before it); progress(done, K) after each.  -> (`_chunk`'s outputs over the K frames,
    the final beliefs about the person's offset and proportions, each None when not
    estimated).  tracked and the outputs are NumPy arrays: slicing and joining them
    eagerly in JAX would compile an operation for every new length."""
    total = tracked.weight.shape[0]
    chunk = int(chunk_frames)
    carry, outs = (begin.state, begin.belief, begin.props), []
    for a in range(0, total, chunk):
        o = jax.tree_util.tree_map(lambda x: np.asarray(x)[a : a + chunk], tracked)
        k = o.weight.shape[0]
        o = _pad(o, chunk - k)
        carry, out = _chunk_jit(
            carry,
            model,
            params,
            begin.initial,
            o,
            cam,
            begin.lengths,
            begin.foot,
            config=config,
            wp=wp,
            fps=fps,
            person=person,
            proportions=proportions,
        )
        outs.append((k, out))
        if progress is not None:
            progress(a + k, total)
    # read back once the chunks are all dispatched, so that they run back to back
    outs = [jax.tree_util.tree_map(lambda x: np.asarray(x)[:k], out) for k, out in jax.device_get(outs)]
    return tuple(np.concatenate(parts) for parts in zip(*outs)), carry[1:]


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
    chunk_frames: int = CHUNK_FRAMES,
    progress=None,
    person: PersonConfig | None = None,
    proportions: proportions_mod.ProportionsConfig | None = proportions_mod.ProportionsConfig(),
) -> WorldResult:
    """Track 2D keypoints with nothing but the camera: root, heading, body size, first
    postures and (by default) limb proportions estimated (`aspace_jax.world`).

    points2d (T,15,2) pixels (NaN where missing); weight (T,15) confidences in [0,1];
    camera: the calibrated `Camera` (world Y up, floor y = 0); fps: the keypoints' rate
    (the model is resampled to it); config / params: the posture tracker's (its d must
    be the resampled model's, `frame_rate.resample_rate`; its rates are the match's
    playback rates; default PFT with the mean over the keypoints, `REDUCTION`, at the
    one rate); height: the person's
    `body_height` in metres, a prior of relative sd ``wp.height_sd`` (a warning when the
    keypoints fit best at the edge of its ±2 sd), or None to estimate it; chunk_frames: frames per jitted
    call, the clip padded to a whole number of them (`CHUNK_FRAMES`; progress(done, total)
    is called after each); person: a `PersonConfig` to
    estimate the person's posture offset online (`track_arrays`), None for none;
    proportions: the `ProportionsConfig` of the limb proportions estimated online
    (default its defaults), None for the model's proportions at the searched scale.
    The same pieces as
    `track_arrays`, whose result it equals for the same key, checked and in chunks.
    -> WorldResult (frames 0..d−1 from the initial search, the rest filtered).
    """
    _check_model(model)
    if int(chunk_frames) < 1:
        raise ValueError(f"chunk_frames: expected an int >= 1, got {chunk_frames!r}")
    pts, w = _checked_inputs(points2d, weight, height)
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
    obs = WorldObservation(np.asarray(pts, dtype), np.asarray(w, dtype))  # NumPy: sliced and padded on the host
    h = None if height is None else jnp.asarray(height, dtype)
    person = None if person is None else person.validate()
    proportions = None if proportions is None else proportions.validate()
    begin = _begin_jit(
        key,
        m,
        _head(obs, config, fps),
        cam,
        params,
        h,
        config=config,
        wp=wp,
        fps=fps,
        person=person,
        proportions=proportions,
    )
    given = None if height is None else float(height) / float(body_height(np.asarray(m.lengths, float)))
    for note in edge_notes(jax.device_get(begin.search), camera, height is not None, given, float(wp.height_sd)):
        warnings.warn(f"start search: {note}", stacklevel=2)
    lag = lag_frames(wp, fps)
    tracked = _pad(jax.tree_util.tree_map(lambda x: x[d:], obs), lag - 1)
    out, (belief, props) = _chunked(
        begin, m, params, tracked, cam, config, wp, fps, chunk_frames, progress, person, proportions
    )
    res = jax.device_get(_assemble(m, begin, _unlag(out, lag, T - d), belief, props, proportions))
    return _result(res, fps, begin.search, d, camera)


def _result(res: WorldTrack, fps: float, search: Search, d: int, camera) -> WorldResult:
    """`track`'s output from the assembled track ``res`` (NumPy)."""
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
        search=search,
        d=d,
        root_std=root_spread(res.root_cov, camera),
        person=res.person,
        proportions=res.proportions,
    )


def root_spread(cov, camera) -> np.ndarray:
    """Standard deviations (T,2) m of ground-position covariances cov (T,2,2) over (x,
    z): along the camera's line of sight projected on the floor (the depth a single
    camera pins worst) and across it.  A camera looking straight down has no such line:
    x and z are taken then."""
    R = np.asarray(camera.R, float)
    f = np.array([R[2, 0], R[2, 2]])
    f = f / np.linalg.norm(f) if np.linalg.norm(f) > 1e-9 else np.array([1.0, 0.0])
    s = np.array([-f[1], f[0]])
    C = np.asarray(cov, float)
    var = lambda u: np.einsum("i,tij,j->t", u, C, u)  # noqa: E731
    return np.sqrt(np.maximum(np.stack([var(f), var(s)], axis=1), 0.0))
