"""Eq. 5.10 on 2D keypoints with confidences, for particles that carry their own root
and heading: −γ · (z_pelvis / f) · Σ_j c_j ‖x_j − x̂_j‖, or that over Σ_j c_j.

`track` uses the mean over the keypoints (`REDUCTION`), where the tracker on
ground-truth roots sums: here the particles also carry the root and heading, which a
turn moves away from anything the straight-walk prior predicts, and the sum, sharper by
the number of keypoints, lets a turn seen from the front lose the heading;
``config.reduction = "sum"`` gives that form."""

from __future__ import annotations

import jax.numpy as jnp

from aspace_jax.core import body
from aspace_jax.core import camera as camera_mod
from aspace_jax.tracker import likelihood as likelihood_mod
from aspace_jax.tracker.state import Observation
from aspace_jax.world.geometry import posture_joints, world_joints
from aspace_jax.world.state import WorldObservation

#: eq. 5.10 over the keypoints in `track`'s default config: their weighted mean (module docstring)
REDUCTION = "mean"


def keypoint_weights(obs: WorldObservation):
    """The keypoints' weights (15,): confidences in [0,1], 0 where missing or non-finite."""
    valid = likelihood_mod.valid_mask(Observation(obs.points2d, obs.weight > 0))
    return jnp.where(valid, jnp.clip(obs.weight, 0.0, 1.0), 0.0)


def weighted_log_lik(joints, obs: WorldObservation, camera, gamma, reduction: str = "sum"):
    """Eq. 5.10 with confidence weights on world joints: −γ · (metres per pixel at the
    pelvis depth) · Σ_j c_j ‖x_j − x^DS_j‖, or that over Σ_j c_j (``reduction="mean"``).
    joints (…,15,3) -> (…,)."""
    proj = camera_mod.project(camera, joints)
    dist = likelihood_mod.point_distances(proj, Observation(obs.points2d, obs.weight > 0))
    w = keypoint_weights(obs)
    scale = camera_mod.depth(camera, joints[..., body.PELVIS, :]) / camera.f
    return likelihood_mod.log_weight(jnp.sum(w * dist, -1), jnp.sum(w), scale, gamma, reduction)


def likelihood(space, lengths, foot_height, reduction: str = "sum") -> likelihood_mod.StateLikelihood:
    """The tracker part: `weighted_log_lik` of each particle's world joints (its posture
    placed by its global pose, floor contact); γ = params.gamma."""

    def fn(phi, aux, obs, ctx, params):
        joints = world_joints(posture_joints(space, phi, lengths), aux["ground"], aux["heading"], foot_height)
        return weighted_log_lik(joints, obs, ctx.camera, params.gamma, reduction)

    return likelihood_mod.StateLikelihood(fn)
