"""The person as an unknown of the tracker: a static posture offset estimated online.

Why.  People differ from each other by a posture offset that hardly changes while they
walk: how they hold the trunk, the head, the arms, how much the knees stay bent.  An
aSpace fitted to the training subjects' raw postures spends directions on that
difference between people, and still cannot represent a new person's offset, most of
which lies outside it: the reconstruction floor of a person never trained on is well
above that of a training subject, and that part of the error no particle can remove.

The model.  A posture is

    ψ = normalise_limbs(ψ̄ + δ + U φ)

with φ the aSpace motion the particle filter tracks and δ ∈ R³⁶ the person's static
offset.  Training (`from_motions.learn_from_motions(..., subjects=)`) removes every
training subject's own offset (`prior.population.subject_offsets`: their mean posture over their complete
cycles, which is independent of the phase, minus the mean over subjects) before the
aSpace is fitted, so U, Ψ̄, σ_t and Σ_t describe the motion and not who moves, and the
offsets' spread becomes the prior of a new person's δ (`prior.population.prior_cov`: their covariance,
shrunk towards a multiple of the identity, since eight or so people span few of the 36
directions and a new person's offset lies largely outside their span).

Estimating δ.  δ is a static unknown of the filter with a Gaussian belief N(m, P),
updated causally after every frame by an extended Kalman step (`update`): the frame's
2D observations against the projection of the filter's estimate φ̂_t, linearised in δ
at m (the Jacobian of reconstruction, kinematics and projection, by forward-mode
differentiation).  Distances are in metres at the subject's depth (as the likelihood's
γ), so the measurement noise ``obs_std`` does not depend on the image.  Because the
filter fits each frame's φ first, the residual the update sees is what φ cannot
explain; a swinging limb's phase error changes sign over a cycle and averages out of
the static belief, while a persistent misfit accumulates into δ.  ``obs_std`` sets how
fast: it stands for the misfit of one frame that is not the offset (tracking error,
and the strong correlation of neighbouring frames), so it is far larger than the pixel
noise.  The prediction step keeps δ static (``drift_std`` = 0) or lets it drift.

The next frame is tracked with the model whose aSpace mean is ψ̄ + m (`with_offset`):
reconstruction, the likelihood and the 3D output see the person's posture, while the
matching (eq. 5.4-5.5) and the posture filter (eq. 5.7) keep comparing φ with Ψ̄ in
offset-free coordinates.  ``in_span=False`` keeps δ orthogonal to the aSpace (U δ = 0),
so the aSpace coordinates keep their meaning; with True (default) the aSpace component
of δ moves the person's coordinate origin to the population's.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax.core import aspace as aspace_mod
from aspace_jax.core import body
from aspace_jax.core import camera as camera_mod
from aspace_jax.core.aspace import complement
from aspace_jax.prior.action_model import ActionModel
from aspace_jax.tracker import build, likelihood, sequence
from aspace_jax.tracker import observations as observations_mod
from aspace_jax.tracker.state import Observation, StepOutput, TrackerConfig, TrackerParams

#: the fewest observed joints with which the offset is estimated by default.  Three joints
#: (six numbers a frame) pin only the part of the 36-D offset that moves them, and the
#: prior keeps the rest near the population's.  Chosen over 8 by nested
#: leave-one-subject-out on the straight-walking subjects (configs/loso_nested.toml, its
#: numbers in REPORT.md); fewer than three joints were not tried
MIN_POINTS = 3


def observes_enough(joint_ids, min_points: int = MIN_POINTS) -> bool:
    """Whether a joint set (None: all 15; else the observed joint indices) observes at
    least ``min_points`` joints, the default rule for estimating the offset."""
    return (body.N_JOINTS if joint_ids is None else len(joint_ids)) >= int(min_points)


# ----------------------------------------------------------------------------- the filter


class PersonConfig(NamedTuple):
    """Settings of the online offset estimate (hashable: a static argument).

    obs_std: standard deviation (m, at the subject's depth) of one observed point's
    misfit that is not the offset (module docstring);  drift_std: per-frame random walk
    of δ (direction cosines; 0 = static);  prior_scale: factor on the model's prior
    standard deviations (1 = the training subjects' spread);  in_span: estimate the
    aSpace component of δ too (False keeps U δ = 0)."""

    obs_std: float = 0.05
    drift_std: float = 0.0
    prior_scale: float = 1.0
    in_span: bool = True

    def validate(self) -> "PersonConfig":
        for name in ("obs_std", "prior_scale"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a positive number, got {v!r}")
        if not (isinstance(self.drift_std, (int, float)) and np.isfinite(self.drift_std) and self.drift_std >= 0):
            raise ValueError(f"drift_std: expected a number >= 0, got {self.drift_std!r}")
        return self


class PersonState(NamedTuple):
    """The belief about the person's offset: mean (36,) and covariance (36,36)."""

    mean: jnp.ndarray
    cov: jnp.ndarray


def init(model: ActionModel, cfg: PersonConfig = PersonConfig()) -> PersonState:
    """The prior belief N(0, prior_scale² · person_cov) (projected off the aSpace with
    ``in_span=False``).  ValueError when the model carries no person prior."""
    if model.person_cov is None:
        raise ValueError(
            "model: has no person prior (person_cov); train it with the training subjects named "
            "(aspace_jax.prior.learn_from_motions(..., subjects=...))"
        )
    C = jnp.asarray(model.person_cov, model.mean.dtype) * float(cfg.prior_scale) ** 2
    if not cfg.in_span:
        C = complement(model.space, complement(model.space, C).T)  # (I − UUᵀ) C (I − UUᵀ)
    return PersonState(mean=jnp.zeros((body.N_PARAMS,), model.mean.dtype), cov=C)


def shifted_space(space: aspace_mod.ASpace, delta) -> aspace_mod.ASpace:
    """The aSpace whose reconstruction adds the offset: mean ψ̄ + δ.  delta (36,)."""
    return space._replace(mean=space.mean + jnp.asarray(delta, space.mean.dtype))


def with_offset(model: ActionModel, delta) -> ActionModel:
    """The model whose reconstruction adds the offset (`shifted_space`).  delta (36,)."""
    return model._replace(space=shifted_space(model.space, delta))


def projected_joints(space: aspace_mod.ASpace, estimate, delta, ctx):
    """The 2D joints (15,2) of aSpace posture ``estimate`` (b,) with offset ``delta``
    (36,) under the frame's context (camera, root, limb lengths)."""
    psi = body.normalise_limbs(space.mean + delta + space.basis @ estimate)
    return camera_mod.project(ctx.camera, body.forward(psi, ctx.lengths, ctx.root))


def update(
    ps: PersonState,
    space: aspace_mod.ASpace,
    estimate,
    observation: Observation,
    ctx,
    cfg: PersonConfig = PersonConfig(),
) -> PersonState:
    """One extended Kalman step of the offset belief on frame t's evidence (module
    docstring): the observed points (J = 15, labelled) against the projection of the
    estimate φ̂_t, in metres at the pelvis depth.  A frame with no observed point leaves
    the belief as it is (up to the drift).  -> PersonState."""
    if observation.points2d.shape[0] != body.N_JOINTS:
        raise ValueError(
            f"observation: the offset estimate needs labelled points, one per joint "
            f"({body.N_JOINTS}), got {observation.points2d.shape[0]}"
        )
    s = camera_mod.metres_per_pixel(ctx.camera, ctx.root)
    h = lambda d: projected_joints(space, estimate, d, ctx)  # noqa: E731
    return kalman_step(ps, space, h, observation.points2d, likelihood.valid_mask(observation), s, cfg)


def kalman_step(ps: PersonState, space, h, points2d, valid, metres_per_px, cfg: PersonConfig, point_weights=None):
    """The extended Kalman step of `update` for any projection of the offset (or of
    another static unknown of k numbers, the belief then N(mean (k,), cov (k,k))): h
    maps δ (36,) to the 2D joints (15,2) of the frame's estimate; points2d (15,2) the
    observations, valid (15,) which are observed, metres_per_px () the scale of pixels
    at the subject's depth; point_weights (15,) confidences in [0,1] or None (each
    observed point counts fully): a point of confidence c has its misfit's variance
    obs_std² / c.  -> PersonState."""
    dtype = ps.mean.dtype
    cov = ps.cov
    if cfg.drift_std > 0:
        cov = cov + float(cfg.drift_std) ** 2 * jnp.eye(cov.shape[0], dtype=dtype)
    flat = lambda d: h(d).reshape(-1)  # noqa: E731  (30,)
    y0, H = flat(ps.mean), jax.jacfwd(flat)(ps.mean)  # (30,), (30,36)
    if not cfg.in_span:
        H = complement(space, H)  # H (I − UUᵀ)
    valid = jnp.repeat(valid, 2)
    s = jnp.asarray(metres_per_px).astype(dtype)
    y = jnp.where(valid, points2d.reshape(-1).astype(dtype), 0.0)
    r = jnp.where(valid, y - y0, 0.0) * s
    H = jnp.where(valid[:, None], H, 0.0) * s
    if point_weights is not None:
        # whitening by √c: the point's noise variance obs_std² / c
        w = jnp.sqrt(jnp.repeat(jnp.clip(jnp.asarray(point_weights, dtype), 0.0, 1.0), 2))
        r, H = r * w, H * w[:, None]
    H = jnp.where(jnp.isfinite(H), H, 0.0)
    r = jnp.where(jnp.isfinite(r), r, 0.0)
    PHt = cov @ H.T  # (36,30)
    S = H @ PHt + float(cfg.obs_std) ** 2 * jnp.eye(H.shape[0], dtype=dtype)
    K = jnp.linalg.solve(S, PHt.T).T  # (36,30), S symmetric
    mean = ps.mean + K @ r
    cov = cov - K @ PHt.T
    return PersonState(mean=mean, cov=0.5 * (cov + cov.T))


class PersonOutput(NamedTuple):
    """`track`'s per-frame outputs (leading T axis) and the final belief.

    outputs: the filter's StepOutput (joints with the offset in force at that frame);
    offset: (T,36) the offset in force at each frame (before its own update);
    final: PersonState after the last frame."""

    outputs: StepOutput
    offset: jnp.ndarray
    final: PersonState


def track(
    key,
    model: ActionModel,
    initial_postures,
    observations: Observation,
    contexts,
    config: TrackerConfig,
    params: TrackerParams,
    cfg: PersonConfig = PersonConfig(),
    initial: PersonState | None = None,
) -> PersonOutput:
    """Track a sequence with the person's offset estimated online (module docstring).

    Each frame: the filter step (`tracker.build`) with the model shifted by the current
    offset mean (`with_offset`), then `update`.  initial_postures (d,b);
    observations / contexts with a leading T axis; initial: the starting belief
    (default `init`).  Pure and causal; jit with config and cfg static.
    -> PersonOutput."""

    ps = init(model, cfg) if initial is None else initial
    state = build(with_offset(model, ps.mean), config, params).init(key, initial_postures)

    def frame(carry, x):
        st, belief = carry
        obs, ctx = x
        trk = build(with_offset(model, belief.mean), config, params)
        st, out = trk.step(st, obs, ctx)
        return (st, update(belief, model.space, out.estimate, obs, ctx, cfg)), (out, belief.mean)

    (_, final), (outs, offs) = jax.lax.scan(frame, (state, ps), (observations, contexts))
    return PersonOutput(outputs=outs, offset=offs, final=final)


@partial(jax.jit, static_argnames=("config", "cfg"))
def _batch(keys, model, initial_postures, observations, contexts, config, params, cfg):
    return jax.vmap(lambda k: track(k, model, initial_postures, observations, contexts, config, params, cfg))(keys)


def track_sequence(
    key,
    model: ActionModel,
    joints_gt,
    camera="lateral",
    joint_ids=None,
    config: TrackerConfig | None = None,
    params: TrackerParams | None = None,
    runs: int = 30,
    cfg: PersonConfig = PersonConfig(),
    noise_px: float = 0.0,
):
    """`tracker.track_sequence` (the thesis's protocol: ground-truth root, limb lengths
    and first d postures) with the person's offset estimated online.  The same key (and
    noise_px, the observations' pixel noise) gives the same observations as
    `tracker.track_sequence`.
    -> (TrackResult, PersonOutput of the runs: offset (R,T,36), final beliefs)."""

    config = config or TrackerConfig.defaults()
    params = params or TrackerParams.defaults()
    cfg = cfg.validate()
    p = sequence.protocol(key, model, joints_gt, camera, joint_ids, config, params, runs, noise_px)
    T = p.observations.mask.shape[0]
    obs, ctxs = observations_mod.pad_frames(p.observations, p.contexts)  # causal: the real frames are unchanged
    out = _batch(p.keys, model, p.initial_postures, obs, ctxs, config, params, cfg)
    out = out._replace(outputs=jax.tree_util.tree_map(lambda a: a[:, :T], out.outputs), offset=out.offset[:, :T])
    return sequence.track_result(p, out.outputs), out


def oracle_offset(model: ActionModel, joints) -> np.ndarray:
    """The offset a person's own ground truth gives: the mean posture of ``joints``
    (T,15,3), best over complete cycles, minus the model's aSpace mean (the mean over
    the training subjects of offset-free postures).  -> (36,).  For the ceiling of an
    offset estimate, not for tracking: it needs the 3D truth.  Frames that miss a joint
    are left out of the mean; ValueError when none gives every joint."""
    joints = body.complete_frames(joints)
    if not len(joints):
        raise ValueError("joints: no frame gives every joint; the person's mean posture needs some")
    psi = np.asarray(body.directions(jnp.asarray(joints)), np.float64)
    return psi.mean(axis=0) - np.asarray(model.space.mean, np.float64)
