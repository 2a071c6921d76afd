"""The scene of the keypoint-tracking harness (`experiments.keypoints`, steps 1 and 5):
a sequence's world joints at the capture rate, the walking frame of its pelvis path,
the keypoint camera of each view, and that camera carried into the truth's performance
frame for the ground-truth-root baseline."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from aspace_jax.core import body
from aspace_jax.core import camera as camera_mod
from aspace_jax.core.camera import Camera
from aspace_jax.datasets import catalogue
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

    cat = catalogue.load()
    named = {k.lower(): k for k in cat.splits.get(action, catalogue.Split((), {})).test}
    root = datasets.data_dir(data)
    if name.lower() in named:
        seq = datasets.test_sequence(named[name.lower()], data, action=action)
        trial, (a, b) = seq.trial, seq.frames
        joints = mocap.load_world(datasets.trial_path(root, trial)).joints[a:b]
    else:
        trial = name
        joints = mocap.load_world(datasets.trial_path(root, trial)).joints
        a, b = 0, len(joints)
    return {"name": name, "trial": trial, "frames": (int(a), int(b)), "joints": np.asarray(joints, float)}


def walking_frame(pelvis) -> dict:
    """The walking direction and the path's middle of a pelvis path (T,3), world Y up.
    -> dict: 'u' (3,) unit ground direction first → last position, 'right' (3,) u × y
    (the walker's right), 'middle' (3,) centre of the path's bounding box in the
    (u, right) frame at the mean pelvis height, 'ahead' () metres from the middle to
    the path's furthest point along u."""
    p = np.asarray(pelvis, float)
    g = p[:, [0, 2]]
    step = g[-1] - g[0]
    n = float(np.linalg.norm(step))
    if n < 1e-6:
        raise ValueError("walking_frame: the path ends where it starts; no walking direction")
    u = np.array([step[0], 0.0, step[1]]) / n
    right = np.cross(u, [0.0, 1.0, 0.0])
    rel = p - p[0]
    along, across = rel @ u, rel @ right
    mid_a, mid_c = 0.5 * (along.min() + along.max()), 0.5 * (across.min() + across.max())
    middle = p[0] + mid_a * u + mid_c * right
    middle[1] = p[:, 1].mean()
    return {"u": u, "right": right, "middle": middle, "ahead": float(along.max() - mid_a)}


def view_camera(view: str, pelvis, cam: config.KeypointsCamera):
    """The keypoint camera of a view (`experiments.keypoints`, step 1).  pelvis (T,3) world.
    -> (`camera.CameraSpec`, position (3,))."""

    w = walking_frame(pelvis)
    up = np.array([0.0, cam.above_pelvis, 0.0])
    if view == "lateral":
        position = w["middle"] + cam.distance * w["right"] + up
    elif view == "frontal":
        position = w["middle"] + (w["ahead"] + cam.distance) * w["u"] + up
    else:
        raise ValueError(f"view: expected 'lateral' or 'frontal', got {view!r}")
    c = camera_mod.look_at(position, w["middle"], f=cam.f, c=(cam.width / 2.0, cam.height / 2.0))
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
