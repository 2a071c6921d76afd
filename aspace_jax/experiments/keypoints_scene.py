"""The scene of the keypoint-tracking harness (`experiments.keypoints`, steps 1 and 5):
a sequence's world joints at the capture rate, the keypoint camera of each view, and
that camera carried into the truth's performance frame for the ground-truth-root
baseline."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from aspace_jax.core import body
from aspace_jax.core import camera as camera_mod
from aspace_jax.core.camera import Camera
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.experiments import config
from aspace_jax.io import mocap
from aspace_jax.io.mocap.frames import performance_rotation

FPS_IN = 120.0  # the CMU capture rate of `mocap.load_world`


def load_truth(name: str, data=None, action: str = "walk") -> dict:
    """A sequence's world joints at the capture rate.  name: a test sequence of the
    action's catalogue split ("S1": its catalogued frames) or a trial id ("16_17": the
    whole trial).  -> dict with 'name', 'trial', 'frames' [start, stop) in the trial,
    'joints' (T,15,3) m."""

    if datasets.named_test(name, action) is not None:
        seq = datasets.test_sequence(name, data, action=action)
        trial, (a, b) = seq.trial, seq.frames
    else:
        trial, a, b = name, 0, None
    joints = mocap.load_world(datasets.trial_path(datasets.data_dir(data), trial)).joints[a:b]
    b = len(joints) if b is None else b
    return {"name": name, "trial": trial, "frames": (int(a), int(b)), "joints": np.asarray(joints, float)}


def view_camera(view: str, pelvis, cam: config.KeypointsCamera):
    """The keypoint camera of a view (`experiments.keypoints`, step 1): `camera.placed`
    from the world pelvis path (T,3) with the config's distance, height above the pelvis
    and image.  -> (`camera.CameraSpec`, position (3,))."""

    c, position = camera_mod.placed(
        view,
        camera_mod.path_frame(pelvis),
        cam.distance,
        cam.above_pelvis,
        f=cam.f,
        c=(cam.width / 2.0, cam.height / 2.0),
    )
    return camera_mod.CameraSpec(camera=c, width=float(cam.width), height=float(cam.height), fy_over_fx=1.0), position


def camera_in_performance_frame(camera, joints_world):
    """A world camera expressed in the performance frame of ``joints_world`` (T,15,3)
    (`mocap.to_performance_frame`: X′ = rot (X − p0)), so it sees the performance-frame
    joints where it saw the world ones.  -> `camera.Camera`."""

    j = np.asarray(joints_world, float)
    rot = performance_rotation(j)
    p0 = j[0, body.PELVIS]
    R, t = np.asarray(camera.R, float), np.asarray(camera.t, float)
    # X_c = R X + t with X = rotᵀ X′ + p0
    return Camera(
        f=jnp.asarray(float(camera.f)),
        c=jnp.asarray(np.asarray(camera.c, float)),
        R=jnp.asarray(R @ rot.T),
        t=jnp.asarray(R @ p0 + t),
    )
