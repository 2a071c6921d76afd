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


def keypoint_step(ps: PersonState, space, joints_of, obs: WorldObservation, camera, cfg: PersonConfig) -> PersonState:
    """The extended Kalman step (`person.kalman_step`) of a static unknown x of the
    person on one frame's keypoints: joints_of maps x (k,) to the frame's world joints
    (15,3); obs (15,2) pixels and (15,) confidences (each keypoint's weight, 0 where
    missing); camera the calibrated `Camera`; metres per pixel at the pelvis of
    joints_of(belief mean); space and cfg as `kalman_step`'s.  -> PersonState."""
    w = keypoint_weights(obs)
    s = camera_mod.metres_per_pixel(camera, joints_of(ps.mean)[body.PELVIS])
    h = lambda x: camera_mod.project(camera, joints_of(x))  # noqa: E731
    return person_mod.kalman_step(ps, space, h, obs.points2d, w > 0, s, cfg, point_weights=w)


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
    """One step of the offset belief on frame t's keypoints (`keypoint_step`).  space:
    the model's offset-free aSpace (the offset δ is added to its mean, `person.shifted_space`);
    estimate (b,) the filter's estimate at t; ground (2,) and heading () its global pose;
    lengths (12,) the body's limb lengths (m); foot_height () m; obs (15,2) pixels and
    (15,) confidences; camera: the calibrated `Camera`; cfg: the `PersonConfig`.  A frame
    without keypoints leaves the belief as it is (up to the drift).  -> PersonState."""

    def joints_of(delta):
        return world_joints(
            posture_joints(person_mod.shifted_space(space, delta), estimate, lengths), ground, heading, foot_height
        )

    return keypoint_step(ps, space, joints_of, obs, camera, cfg)
