"""Synthetic detector output: 2D keypoints made from motion capture for the evaluation
harness (`project_sequence`), resampled to the video's frame rate, projected, noisy,
with keypoints dropped.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax.core import body
from aspace_jax.core.camera import MIN_DEPTH, Camera, project, to_camera
from aspace_jax.io.keypoints.record import Keypoints
from aspace_jax.io.mocap.frames import check_fps, resample


def project_sequence(
    key, joints_world, camera: Camera, fps_in: float, fps_out: float, noise_px: float = 0.0, drop: float = 0.0
):
    """Synthetic detector output from a motion: the evaluation harness's generator.

    key: a ``jax.random`` key (or an int seed for ``jax.random.PRNGKey``), the only
    source of randomness (its bits seed the NumPy generator that draws the noise and the
    drops); joints_world (T,15,3) metres in the camera's world frame at ``fps_in``.
    The motion is resampled to ``fps_out`` (`resample`), projected with
    ``camera``, given independent Gaussian pixel noise of std ``noise_px`` on u and v,
    and each keypoint is dropped (made missing) independently with probability
    ``drop``; a joint on or behind the camera plane (depth < `camera.MIN_DEPTH`) is
    missing too, as no camera sees it.  Present keypoints have confidence 1.

    -> (`Keypoints` with frames 0…T'−1, joints resampled (T',15,3)).
    """

    j = np.asarray(joints_world, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (body.N_JOINTS, 3) or j.shape[0] == 0:
        raise ValueError(f"project_sequence: joints_world must have shape (T,15,3) with T >= 1, got {j.shape}")
    if not np.isfinite(j).all():
        raise ValueError("project_sequence: joints_world has non-finite values")
    fps_in = check_fps("project_sequence", "fps_in", fps_in)
    fps_out = check_fps("project_sequence", "fps_out", fps_out)
    if (
        isinstance(noise_px, bool)
        or not isinstance(noise_px, (int, float, np.integer, np.floating))
        or not math.isfinite(float(noise_px))
        or noise_px < 0
    ):
        raise ValueError(f"project_sequence: noise_px must be a number >= 0 (pixels), got {noise_px!r}")
    if isinstance(drop, bool) or not isinstance(drop, (int, float, np.integer, np.floating)) or not 0 <= drop <= 1:
        raise ValueError(f"project_sequence: drop must be a fraction in [0, 1], got {drop!r}")
    if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
        key = jax.random.PRNGKey(int(key))
    out = resample(j, fps_in, fps_out)
    uv = np.asarray(project(camera, jnp.asarray(out)), dtype=np.float64)
    z = np.asarray(to_camera(camera, jnp.asarray(out)), dtype=np.float64)[..., 2]
    # a NumPy generator seeded by the key's bits: the same key gives the same draws, and
    # it avoids compiling jax.random's kernels anew for every sequence length
    rng = np.random.default_rng(np.asarray(jax.random.key_data(key), dtype=np.uint32).reshape(-1))
    noise = rng.standard_normal(uv.shape)
    dropped = rng.random(z.shape) < float(drop)
    missing = dropped | (z < MIN_DEPTH)
    points = np.where(missing[..., None], np.nan, uv + float(noise_px) * noise)
    conf = np.where(missing, 0.0, 1.0)
    kp = Keypoints(
        points=points,
        confidence=conf,
        frames=np.arange(len(out), dtype=np.int64),
        source=f"project_sequence({fps_in:g} -> {fps_out:g} fps)",
    )
    return kp, out
