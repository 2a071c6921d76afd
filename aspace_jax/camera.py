"""Pinhole cameras, the two viewpoints of the thesis's experiments, and projection.

Conventions (OpenCV-like, right-handed): camera coordinates X_c = R X + t, with x_c to
the image right, y_c down and z_c along the optical axis (depth); the image point is
u = f · x_c / z_c + c_x, v = f · y_c / z_c + c_y, in pixels.

World coordinates are the performance frame (fig. 4.2): x′ forward (the walking
direction), y′ up, z′ from the left hip to the right hip (the subject's right).

Metres at the subject's depth: a pixel distance δ between two image points
near the subject corresponds to δ · z_root / f metres in a plane parallel to the image
at the depth z_root of the pelvis.  `metres_per_pixel` gives that factor; the tracker's
likelihood multiplies pixel distances by it so that γ is in 1/m whatever f and the
camera distance are.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

# Depths below this (m) are clamped: a point on or behind the camera plane would give an
# infinite or mirrored projection; clamping keeps every projection finite.
MIN_DEPTH = 1e-3


class Camera(NamedTuple):
    """A pinhole camera (pytree of arrays).

    f: () focal length in pixels;  c: (2,) principal point in pixels;
    R: (3,3) world→camera rotation (rows are the camera axes in world coordinates);
    t: (3,) translation, so X_c = R X + t (the centre is −Rᵀ t).
    """

    f: jnp.ndarray
    c: jnp.ndarray
    R: jnp.ndarray
    t: jnp.ndarray


def to_camera(camera: Camera, points):
    """World points into camera coordinates X_c = R X + t.  points (…,3) -> (…,3)."""
    return jnp.asarray(points) @ camera.R.T + camera.t


def depth(camera: Camera, points):
    """Depth z_c of world points, clamped to ≥ MIN_DEPTH.  points (…,3) -> (…,)."""
    return jnp.maximum(to_camera(camera, points)[..., 2], MIN_DEPTH)


def project(camera: Camera, points):
    """Perspective projection to pixels.  points (…,3) -> (…,2).

    Points at depth < MIN_DEPTH (on or behind the camera) are projected as if at
    MIN_DEPTH, so the result is always finite for finite input.
    """
    xc = to_camera(camera, points)
    z = jnp.maximum(xc[..., 2:3], MIN_DEPTH)
    return camera.f * xc[..., :2] / z + camera.c


def metres_per_pixel(camera: Camera, point):
    """Metres per pixel in the fronto-parallel plane through ``point`` (3,) -> ().

    That is z_c(point) / f; the likelihood uses it with the pelvis."""
    return depth(camera, point) / camera.f


def look_at(position, target, up=(0.0, 1.0, 0.0), f: float = 1000.0, c=(500.0, 500.0)) -> Camera:
    """Camera at ``position`` (3,) with its optical axis through ``target`` (3,).

    The image's 'up' (−y_c) is the projection of ``up`` (world y′ by default) on the
    image plane, so a standing subject appears upright.
    """
    position = np.asarray(position, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    up = np.asarray(up, dtype=np.float64)
    z = target - position
    nz = np.linalg.norm(z)
    if nz == 0:
        raise ValueError("look_at: position and target coincide")
    z = z / nz
    x = np.cross(-up, z)  # x_c = y_c × z_c with y_c ≈ −up
    nx = np.linalg.norm(x)
    if nx < 1e-9:
        raise ValueError("look_at: the viewing direction is parallel to 'up'")
    x = x / nx
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    t = -R @ position
    return Camera(f=jnp.asarray(float(f)), c=jnp.asarray(np.asarray(c, dtype=np.float64)),
                  R=jnp.asarray(R), t=jnp.asarray(t))


def _path(root):
    """Centre (3,) and half-extent along x′ of a root trajectory (T,3) (or a point (3,))."""
    if root is None:
        return np.zeros(3), 0.0
    r = np.asarray(root, dtype=np.float64).reshape(-1, 3)
    lo, hi = r.min(axis=0), r.max(axis=0)
    return 0.5 * (lo + hi), 0.5 * float(hi[0] - lo[0])


def lateral(root=None, distance: float = 5.0, height: float = 0.0, side: int = 1,
            f: float = 1000.0, c=(500.0, 500.0)) -> Camera:
    """Lateral viewpoint: the camera looks along −side·z′ at the middle of the path.

    root: (T,3) pelvis trajectory in the performance frame (or None: the origin).  The
    camera stands ``distance`` m from the middle of the path on the subject's right
    (side=+1; side=−1: the left), ``height`` m above the path's mean pelvis height, and
    looks at the middle of the path, so the subject walks across the image (left to
    right for side=+1).
    """
    if side not in (1, -1):
        raise ValueError(f"side: expected +1 or -1, got {side}")
    centre, _ = _path(root)
    position = centre + np.array([0.0, height, side * distance])
    return look_at(position, centre, f=f, c=c)


def frontal(root=None, distance: float = 5.0, height: float = 0.0,
            f: float = 1000.0, c=(500.0, 500.0)) -> Camera:
    """Frontal viewpoint: the camera looks along −x′, the subject walks towards it.

    root: (T,3) pelvis trajectory (or None).  The camera stands on the walking line
    through the middle of the path, ``distance`` m beyond the path's far end (the last,
    most forward pelvis position), ``height`` m above the mean pelvis height, and looks
    back at the middle of the path.
    """
    centre, half = _path(root)
    position = centre + np.array([half + distance, height, 0.0])
    return look_at(position, centre, f=f, c=c)


def viewpoint(name: str, root=None, **kwargs) -> Camera:
    """'lateral' or 'frontal' (see those functions)."""
    if name == "lateral":
        return lateral(root, **kwargs)
    if name == "frontal":
        return frontal(root, **kwargs)
    raise ValueError(f"viewpoint: expected 'lateral' or 'frontal', got {name!r}")
