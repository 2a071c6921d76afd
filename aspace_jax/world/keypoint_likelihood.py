"""Eq. 5.10 on 2D keypoints with confidences, for particles that carry their own root
and heading: −γ · (z_pelvis / f) · Σ_j c_j ‖x_j − x̂_j‖, or that over Σ_j c_j.

`track` uses the mean over the keypoints (`REDUCTION`), where the tracker on
ground-truth roots sums: here the particles also carry the root and heading, which a
turn moves away from anything the straight-walk prior predicts, and the sum, sharper by
the number of keypoints, lets a turn seen from the front lose the heading;
``config.reduction = "sum"`` gives that form.

Detectors swap left and right legs as the legs cross in a side view (MediaPipe does).
With ``leg_swap`` = p > 0 each frame's keypoints are, with probability p, the legs'
swapped (`LEG_SWAP`): the likelihood is the mixture

    log[(1 − p) · L(x | keypoints) + p · L(x | keypoints, legs swapped)],

so a particle in the right posture is not punished for the detector's labels, and
without swaps (p = 0, the default) it is eq. 5.10 itself, bit for bit."""

from __future__ import annotations

import math

import jax.numpy as jnp

from aspace_jax.core import body
from aspace_jax.core import camera as camera_mod
from aspace_jax.tracker import likelihood as likelihood_mod
from aspace_jax.tracker.state import Observation
from aspace_jax.world.geometry import posture_joints, world_joints
from aspace_jax.world.state import WorldObservation

#: eq. 5.10 over the keypoints in `track`'s default config: their weighted mean (module docstring)
REDUCTION = "mean"

#: the keypoints' order with the legs' left and right exchanged (hips, knees, heels)
LEG_SWAP = tuple(
    body.JOINT_INDEX[body.twin(j)] if j.split("_", 1)[-1] in ("hip", "knee", "heel") else i
    for i, j in enumerate(body.JOINTS)
)


def keypoint_weights(obs: WorldObservation):
    """The keypoints' weights (15,): confidences in [0,1], 0 where missing or non-finite."""
    valid = likelihood_mod.valid_mask(Observation(obs.points2d, obs.weight > 0))
    return jnp.where(valid, jnp.clip(obs.weight, 0.0, 1.0), 0.0)


def weighted_log_lik(joints, obs: WorldObservation, camera, gamma, reduction: str = "sum", leg_swap: float = 0.0):
    """Eq. 5.10 with confidence weights on world joints: −γ · (metres per pixel at the
    pelvis depth) · Σ_j c_j ‖x_j − x^DS_j‖, or that over Σ_j c_j (``reduction="mean"``);
    with ``leg_swap`` = p in (0, 1) the mixture over the detector having swapped the
    legs (module docstring).  joints (…,15,3) -> (…,)."""
    p = float(leg_swap)
    if not 0.0 <= p < 1.0:
        raise ValueError(f"leg_swap: expected a probability in [0, 1), got {leg_swap!r}")
    proj = camera_mod.project(camera, joints)
    seen = Observation(obs.points2d, obs.weight > 0)
    w = keypoint_weights(obs)
    scale = camera_mod.depth(camera, joints[..., body.PELVIS, :]) / camera.f

    def log_lik(p2d):
        return likelihood_mod.log_weight(
            jnp.sum(w * likelihood_mod.point_distances(p2d, seen), -1), jnp.sum(w), scale, gamma, reduction
        )

    ll = log_lik(proj)
    if p == 0.0:
        return ll
    # the swap is its own inverse: keypoint k labelled σ(k) is compared with joint σ(k),
    # so the projections are permuted instead of projecting the joints again
    ll_swapped = log_lik(proj[..., jnp.asarray(LEG_SWAP), :])
    return jnp.logaddexp(math.log1p(-p) + ll, math.log(p) + ll_swapped)


def likelihood(
    space, lengths, foot_height, reduction: str = "sum", leg_swap: float = 0.0
) -> likelihood_mod.StateLikelihood:
    """The tracker part: `weighted_log_lik` of each particle's world joints (its posture
    placed by its global pose, floor contact); γ = params.gamma; leg_swap the
    probability of a frame's legs swapped by the detector (`WorldParams.leg_swap`)."""

    def fn(phi, aux, obs, ctx, params):
        joints = world_joints(posture_joints(space, phi, lengths), aux["ground"], aux["heading"], foot_height)
        return weighted_log_lik(joints, obs, ctx.camera, params.gamma, reduction, leg_swap)

    return likelihood_mod.StateLikelihood(fn)
