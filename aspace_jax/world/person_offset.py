"""The person's static posture offset in keypoint tracking: the extended Kalman step of
`aspace_jax.tracker.person` on world joints.

With the root given (the thesis's protocol) the offset's measurement is the frame's
estimate projected at the given root.  Here each particle carries its own ground
position and heading, so the measurement function places the estimate φ̂_t with the
particles' weighted ground position and heading, the floor contact included (the lower
heel on the floor: a knee bent more lowers the pelvis, which the image shows), and
projects it through the calibrated camera.  Each keypoint's confidence c weighs it: its
misfit's variance is obs_std² / c, so a missing point (c = 0) says nothing.  The belief's
prior, the model's shift by the offset mean and the rest are `tracker.person`'s."""

from __future__ import annotations

from aspace_jax.core import body
from aspace_jax.core import camera as camera_mod
from aspace_jax.tracker import person as person_mod
from aspace_jax.tracker.person import PersonConfig, PersonState
from aspace_jax.world.geometry import posture_joints, world_joints
from aspace_jax.world.keypoint_likelihood import keypoint_weights
from aspace_jax.world.state import WorldObservation


def update(
    ps: PersonState,
    space,
    estimate,
    ground,
    heading,
    lengths,
    foot_height,
    obs: WorldObservation,
    camera,
    cfg: PersonConfig = PersonConfig(),
) -> PersonState:
    """One step of the offset belief on frame t's keypoints.  space: the model's
    offset-free aSpace (the offset δ is added to its mean); estimate (b,) the filter's
    estimate at t; ground (2,) and heading () its global pose; lengths (12,) the body's
    limb lengths (m); foot_height () m; obs (15,2) pixels and (15,) confidences.  A
    frame without keypoints leaves the belief as it is (up to the drift).
    -> PersonState."""

    def h(delta):
        shifted = space._replace(mean=space.mean + delta)
        return camera_mod.project(
            camera, world_joints(posture_joints(shifted, estimate, lengths), ground, heading, foot_height)
        )

    pelvis = world_joints(
        posture_joints(space._replace(mean=space.mean + ps.mean), estimate, lengths), ground, heading, foot_height
    )[body.PELVIS]
    w = keypoint_weights(obs)
    s = camera_mod.metres_per_pixel(camera, pelvis)
    return person_mod.kalman_step(ps, space, h, obs.points2d, w > 0, s, cfg, point_weights=w)
