"""The global pose's dynamics and the fixed-lag memory of each particle.

Each particle carries, beside the posture, the ground position (x, z) of its pelvis,
its heading θ, turn rate ω and walking speed v.  A constant-velocity model in unicycle
form moves them (`advance_global_pose`): the pelvis advances along the heading at speed
v, the heading turns at ω, all with Gaussian noise given per √s (`WorldParams`), so
they do not depend on the frame rate.

Fixed-lag smoothing: every particle also remembers its own ground position, heading and
posture over the last L frames (`lag_frames`); resampling carries that memory along its
lineage, so the weighted mean of the oldest entry (`lagged_estimate`) estimates frame
t − L + 1 from the evidence up to t.  A turn seen from the front shows only through the
path bending a few frames later, which the filter's own heading at t cannot know."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from aspace_jax.tracker import proposals, resampling
from aspace_jax.world.state import WorldParams

GLOBAL_KEYS = ("ground", "heading", "turn", "speed")
#: what each particle remembers of its own path over the lag window (`proposal`)
LAG_KEYS = ("lag_ground", "lag_heading", "lag_phi")


def advance_global_pose(key, aux, dt, wp: WorldParams):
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


def lag_frames(wp: WorldParams, fps: float) -> int:
    """Frames L of the lag window: round(lag_s·fps) + 1 (the frame itself); 1 = no lag."""
    return int(round(float(wp.lag_s) * float(fps))) + 1


def weighted_circular_mean(w, angles):
    """The direction of the weighted mean of the unit vectors at ``angles``: weights w
    (N,), angles (N,) rad -> () rad (arctan2's range, [−π, π])."""
    return jnp.arctan2(jnp.sum(w * jnp.sin(angles)), jnp.sum(w * jnp.cos(angles)))


def lagged_estimate(state, k: int):
    """Weighted means of the particles' remembered posture (b,), ground position (2,)
    and heading () ``k`` frames into their lag window (0 = the oldest)."""
    w = resampling.normalise(state.log_weights)
    theta = weighted_circular_mean(w, state.aux["lag_heading"][:, k])
    return (
        jnp.sum(w[:, None] * state.aux["lag_phi"][:, k], 0),
        jnp.sum(w[:, None] * state.aux["lag_ground"][:, k], 0),
        theta,
    )


def proposal(base: proposals.Proposal, initial, dt: float, wp: WorldParams, lag: int = 1) -> proposals.Proposal:
    """The posture proposal ``base`` plus the global pose: each prediction also moves its
    parent's ground position, heading, turn rate and speed (`advance_global_pose`).

    initial: dict of (N,…) arrays, the particles' global pose before the first frame;
    lag: L frames each particle remembers of its path (ground, heading, posture: aux
    ``LAG_KEYS``, (N,L,…), oldest first), its parent's shifted by one with its own
    values appended.  Resampling carries them with the particle, so the weighted mean
    of the oldest entry is the fixed-lag smoother's estimate of frame t − L + 1 given
    the evidence up to t (path-space smoothing)."""

    def sample(key, state, parents, ctx, tables):
        k_b, k_g = jax.random.split(key)
        phi, ok, aux = base.sample(k_b, state, parents, ctx, tables)
        glob = advance_global_pose(k_g, {k: state.aux[k][parents] for k in GLOBAL_KEYS}, dt, wp)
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
            # the window before the first tracked frame is never read out (`pipeline`)
            now = {"lag_ground": out["ground"], "lag_heading": out["heading"], "lag_phi": state.particles}
            out.update({k: jnp.repeat(v[:, None], lag, axis=1) for k, v in now.items()})
        return out

    def admissible(phi, aux):
        # the base's posture, and the path's newest posture to match it
        phi, aux = base.admissible(phi, aux)
        if lag > 1:
            aux = {**aux, "lag_phi": aux["lag_phi"].at[:, -1].set(phi)}
        return phi, aux

    return proposals.Proposal(
        cache=base.cache,
        prepare=base.prepare,
        sample=sample,
        can_reject=base.can_reject,
        init_aux=init_aux,
        admissible=None if base.admissible is None else admissible,
    )
