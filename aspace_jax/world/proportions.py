"""The person's limb proportions as an unknown of keypoint tracking.

Why.  With no ground truth the body starts as the model's mean limb lengths times one
scale, the person's height over the model body's (the start search finds it).  People
differ in proportions, not only in size: a longer torso, shorter forearms, wider hips.  The tracker with the root given
takes each person's own limb lengths from the truth; from keypoints, a body of the
wrong proportions misplaces the joints even in the right posture, and the particle
filter cannot remove that part of the error, since no posture of the aSpace changes a
bone's length.

The model.  The limb lengths are L = L₀ · exp(ρ), L₀ the search's body (the model's
proportions at the person's scale), ρ the log ratios, one per limb or, with
``symmetric`` (default), one per left-right pair (8: hip, torso, shoulder, neck,
thigh, leg, arm, forearm).  ρ ~ N(0, sd² I) a priori, ``sd`` the spread of people's
proportions.  Each frame, after the filter step, ρ's belief takes the extended Kalman
step of `tracker.person.kalman_step` on the frame's keypoints, the estimate placed by
the particles' weighted ground position and heading with the floor contact (which a
longer leg lifts), each keypoint weighed by its confidence; the next frame is tracked
with the lengths of the belief's mean, held within ``bound`` prior standard deviations.
Scale and proportions overlap (all ratios up is
a taller person at the same depth); the prior keeps ρ near the search's scale unless
the keypoints say otherwise.  A height given to the tracker is kept: the prior is then
conditioned on the height (`init`'s ``height_sd``), so the ratios reshape the body
within it."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax.core import body
from aspace_jax.tracker import person as person_mod
from aspace_jax.world import person_offset
from aspace_jax.world.geometry import body_height, posture_joints, world_joints
from aspace_jax.world.state import WorldObservation

#: the ratio of each limb (`body.LIMB_NAMES`) with left and right tied: hip, torso,
#: shoulder, neck, thigh, leg, arm, forearm
SYMMETRIC = (0, 1, 2, 3, 4, 4, 5, 5, 6, 6, 7, 7)


class ProportionsConfig(NamedTuple):
    """Settings of the proportions estimate (hashable: a static argument).

    sd: prior standard deviation of each log length ratio (0.08: about the spread of
    the CMU subjects' proportions);  obs_std: one keypoint's misfit that is not the
    proportions (m at the subject's depth, as `PersonConfig.obs_std`);  bound: the
    belief's mean is held within ± bound · sd;  symmetric: left and right limbs share a
    ratio."""

    sd: float = 0.08
    obs_std: float = 0.1
    bound: float = 3.0
    symmetric: bool = True

    def validate(self) -> "ProportionsConfig":
        for name in ("sd", "obs_std", "bound"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a positive number, got {v!r}")
        return self


def n_ratios(cfg: ProportionsConfig) -> int:
    """The number of unknowns: 8 with ``symmetric``, else one per limb (12)."""
    return 8 if cfg.symmetric else body.N_LIMBS


def height_weights(base, cfg: ProportionsConfig):
    """∂ log H / ∂ρ at ρ = 0, H the heel-to-head height (`geometry.body_height`) of the
    lengths L₀ · exp(ρ): base (12,) L₀ -> (k,), the same for any size of L₀."""
    k = n_ratios(cfg)
    return jax.grad(lambda r: jnp.log(body_height(lengths(base, r, cfg))))(jnp.zeros((k,), jnp.asarray(base).dtype))


def init(cfg: ProportionsConfig, dtype=jnp.float64, base=None, height_sd=None) -> person_mod.PersonState:
    """The prior belief about the log ratios ρ: N(0, sd² I); with ``height_sd`` (the
    relative sd of a height the person was given) that belief conditioned on the
    linearised log height staying at L₀'s, log H(L₀ · exp(ρ)) − log H(L₀) = wᵀρ = 0 ±
    height_sd (w = `height_weights`): Σ = sd² (I − sd² w wᵀ / (sd² wᵀw + height_sd²)),
    singular for height_sd = 0 (the height held).  The ratios then change the body's
    shape within the height, not its size.  base (12,): L₀, needed with height_sd."""
    k = n_ratios(cfg)
    s2 = float(cfg.sd) ** 2
    cov = s2 * jnp.eye(k, dtype=dtype)
    if height_sd is not None:
        if base is None:
            raise ValueError("proportions.init: a height_sd needs the base lengths (base=)")
        w = height_weights(jnp.asarray(base, dtype), cfg)
        cov = cov - s2**2 * jnp.outer(w, w) / (s2 * jnp.dot(w, w) + float(height_sd) ** 2)
    return person_mod.PersonState(mean=jnp.zeros((k,), dtype), cov=cov)


def lengths(base, rho, cfg: ProportionsConfig):
    """Limb lengths (12,) L₀ · exp(ρ) of the ratios rho (8,) or (12,)."""
    e = jnp.asarray(rho)[jnp.asarray(SYMMETRIC)] if cfg.symmetric else jnp.asarray(rho)
    return jnp.asarray(base) * jnp.exp(e)


def update(
    ps: person_mod.PersonState,
    space,
    estimate,
    ground,
    heading,
    base_lengths,
    foot_height,
    obs: WorldObservation,
    camera,
    cfg: ProportionsConfig = ProportionsConfig(),
) -> person_mod.PersonState:
    """One step of the belief about ρ on frame t's keypoints (`person_offset.keypoint_step`),
    its mean then held within ± bound · sd.  space: the aSpace the frame was tracked in
    (offset included); estimate (b,) the filter's estimate at t; ground (2,), heading ()
    its global pose; base_lengths (12,) L₀ (m); foot_height (); obs (15,2) pixels and
    (15,) confidences; camera: the calibrated `Camera`; cfg: the `ProportionsConfig`.
    -> the updated belief."""

    def joints_of(rho):
        return world_joints(
            posture_joints(space, estimate, lengths(base_lengths, rho, cfg)), ground, heading, foot_height
        )

    step_cfg = person_mod.PersonConfig(obs_std=float(cfg.obs_std))
    new = person_offset.keypoint_step(ps, space, joints_of, obs, camera, step_cfg)
    # the linearised step trusts correlated frames as if independent: a limb the view
    # barely measures (the shoulders from the side) can run off with misfit that is not
    # its length, so the mean stays within the prior's plausible range
    b = float(cfg.bound) * float(cfg.sd)
    return new._replace(mean=jnp.clip(new.mean, -b, b))
