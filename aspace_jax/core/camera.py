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

Camera files (`load_toml`, `save_toml`: a ``[camera]`` table in these conventions, world
Y up), the camera assumed without one (`default_camera`) and the conversion of image
points of a camera with fx ≠ fy (`square_pixels`) come last.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from aspace_jax.core.files import atomic_write, read_toml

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
    return Camera(
        f=jnp.asarray(float(f)), c=jnp.asarray(np.asarray(c, dtype=np.float64)), R=jnp.asarray(R), t=jnp.asarray(t)
    )


def _path(root):
    """Centre (3,) and half-extent along x′ of a root trajectory (T,3) (or a point (3,))."""
    if root is None:
        return np.zeros(3), 0.0
    r = np.asarray(root, dtype=np.float64).reshape(-1, 3)
    lo, hi = r.min(axis=0), r.max(axis=0)
    return 0.5 * (lo + hi), 0.5 * float(hi[0] - lo[0])


class PathFrame(NamedTuple):
    """Where a camera is placed from: the middle of a walking path and its directions.

    middle (3,): the point the camera looks at; forward (3,): unit direction of travel
    on the ground; right (3,): the walker's right, forward × up; ahead: metres from the
    middle to the path's furthest point along forward."""

    middle: np.ndarray
    forward: np.ndarray
    right: np.ndarray
    ahead: float


def path_frame(pelvis) -> PathFrame:
    """The `PathFrame` of a world pelvis path (T,3), world Y up: forward from the first
    to the last position on the ground, the middle at the centre of the path's bounding
    box in the (forward, right) frame and at the mean pelvis height."""
    p = np.asarray(pelvis, float)
    g = p[:, [0, 2]]
    step = g[-1] - g[0]
    n = float(np.linalg.norm(step))
    if n < 1e-6:
        raise ValueError("pelvis: the path ends where it starts; no walking direction")
    u = np.array([step[0], 0.0, step[1]]) / n
    right = np.cross(u, [0.0, 1.0, 0.0])
    rel = p - p[0]
    along, across = rel @ u, rel @ right
    mid_a, mid_c = 0.5 * (along.min() + along.max()), 0.5 * (across.min() + across.max())
    middle = p[0] + mid_a * u + mid_c * right
    middle[1] = p[:, 1].mean()
    return PathFrame(middle, u, right, float(along.max() - mid_a))


def placed(view: str, path: PathFrame, distance: float, height: float, f: float, c) -> tuple[Camera, np.ndarray]:
    """A camera looking at ``path.middle`` from ``height`` m above it: 'lateral' stands
    ``distance`` m to the walker's right, 'frontal' on the walking line ``distance`` m
    beyond the path's far end.  -> (`Camera`, its position (3,))."""
    up = np.array([0.0, height, 0.0])
    if view == "lateral":
        position = path.middle + distance * path.right + up
    elif view == "frontal":
        position = path.middle + (path.ahead + distance) * path.forward + up
    else:
        raise ValueError(f"view: expected 'lateral' or 'frontal', got {view!r}")
    return look_at(position, path.middle, f=f, c=c), position


def _performance_path(root, right) -> PathFrame:
    """The `PathFrame` of a performance-frame root path (T,3) (or None: the origin):
    forward x′, the middle at the centre of its bounding box."""
    centre, half = _path(root)
    return PathFrame(centre, np.array([1.0, 0.0, 0.0]), np.asarray(right, float), half)


def lateral(
    root=None, distance: float = 5.0, height: float = 0.0, side: int = 1, f: float = 1000.0, c=(500.0, 500.0)
) -> Camera:
    """Lateral viewpoint: the camera looks along −side·z′ at the middle of the path.

    root: (T,3) pelvis trajectory in the performance frame (or None: the origin).  The
    camera stands ``distance`` m from the middle of the path on the subject's right
    (side=+1; side=−1: the left), ``height`` m above the middle of the path, and looks
    at it, so the subject walks across the image (left to right for side=+1).
    """
    if side not in (1, -1):
        raise ValueError(f"side: expected +1 or -1, got {side}")
    return placed("lateral", _performance_path(root, [0.0, 0.0, side]), distance, height, f, c)[0]


def frontal(root=None, distance: float = 5.0, height: float = 0.0, f: float = 1000.0, c=(500.0, 500.0)) -> Camera:
    """Frontal viewpoint: the camera looks along −x′, the subject walks towards it.

    root: (T,3) pelvis trajectory (or None).  The camera stands on the walking line
    through the middle of the path, ``distance`` m beyond the path's far end (the last,
    most forward pelvis position), ``height`` m above the middle of the path, and looks
    back at it.
    """
    return placed("frontal", _performance_path(root, [0.0, 0.0, 1.0]), distance, height, f, c)[0]


def viewpoint(name: str, root=None, **kwargs) -> Camera:
    """'lateral' or 'frontal' (see those functions)."""
    if name == "lateral":
        return lateral(root, **kwargs)
    if name == "frontal":
        return frontal(root, **kwargs)
    raise ValueError(f"viewpoint: expected 'lateral' or 'frontal', got {name!r}")


# ---------------------------------------------------------------- camera files

#: Keys a ``[camera]`` table may hold (`load_toml`).
CAMERA_KEYS: tuple[str, ...] = ("f", "fx", "fy", "c", "R", "t", "width", "height")

#: Tolerance on R Rᵀ = I (largest entry of the difference) for a camera file's R.
ROTATION_TOL = 1e-6


class CameraSpec(NamedTuple):
    """A camera read from a file: the tracker's single-focal-length `Camera` and what the
    file says about the image.

    camera: `Camera` with f = fx (the horizontal focal length, pixels);
    width, height: image size in pixels, or None when the file does not give it;
    fy_over_fx: fy / fx, 1.0 for square pixels (a single ``f``).  When it is not 1,
    image points must go through `square_pixels` before they are compared with
    ``project(camera, ·)``.
    """

    camera: Camera
    width: float | None
    height: float | None
    fy_over_fx: float


def _number(source, key, value, positive=False, where="[camera] key"):
    """A value as a finite float (bool is no number); ValueError naming file and key."""

    label = f"{source}: {where} '{key}'"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{label} must be a number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{label} must be a finite number, got {value!r}")
    if positive and not v > 0:
        raise ValueError(f"{label} must be positive, got {value!r}")
    return v


def _vector(source, key, value, n):
    if not isinstance(value, list) or len(value) != n:
        raise ValueError(f"{source}: [camera] key '{key}' must be a list of {n} numbers, got {value!r}")
    return np.array([_number(source, f"{key}[{i}]", v) for i, v in enumerate(value)])


def spec_from_table(table, source) -> CameraSpec:
    """Validate a ``[camera]`` table (dict, as `spec_table` gives it) and build the
    `CameraSpec` (see `load_toml` for the keys); ValueError naming ``source`` and the key."""
    if not isinstance(table, dict):
        raise ValueError(f"{source}: 'camera' must be a table ([camera]), got {type(table).__name__}")
    unknown = [k for k in table if k not in CAMERA_KEYS]
    if unknown:
        raise ValueError(
            f"{source}: [camera] unknown key(s) {', '.join(map(repr, unknown))}; allowed keys: {', '.join(CAMERA_KEYS)}"
        )
    if "f" in table:
        if "fx" in table or "fy" in table:
            raise ValueError(f"{source}: [camera] give either 'f' or both 'fx' and 'fy', not both forms")
        fx = fy = _number(source, "f", table["f"], positive=True)
    elif "fx" in table and "fy" in table:
        fx = _number(source, "fx", table["fx"], positive=True)
        fy = _number(source, "fy", table["fy"], positive=True)
    else:
        have = [k for k in ("fx", "fy") if k in table]
        raise ValueError(
            f"{source}: [camera] missing key 'f' (or both 'fx' and 'fy'; found only {have})"
            if have
            else f"{source}: [camera] missing key 'f' (or 'fx' and 'fy')"
        )
    for k in ("c", "R", "t"):
        if k not in table:
            raise ValueError(f"{source}: [camera] missing key '{k}'")
    c = _vector(source, "c", table["c"], 2)
    t = _vector(source, "t", table["t"], 3)
    rows = table["R"]
    if not isinstance(rows, list) or len(rows) != 3:
        raise ValueError(f"{source}: [camera] key 'R' must be 3 rows of 3 numbers, got {rows!r}")
    R = np.stack([_vector(source, f"R[{i}]", r, 3) for i, r in enumerate(rows)])
    # a rotation's entries lie in [-1, 1]; checking that first also keeps R Rᵀ finite
    big = float(np.abs(R).max())
    if big > 1.0 + ROTATION_TOL:
        raise ValueError(
            f"{source}: [camera] key 'R' is not a rotation: an entry is {big:.6g}, a rotation's "
            "lie in [-1, 1]; R is world→camera, rows = camera axes"
        )
    err = float(np.abs(R @ R.T - np.eye(3)).max())
    if err > ROTATION_TOL:
        raise ValueError(
            f"{source}: [camera] key 'R' is not a rotation: R Rᵀ differs from the identity by "
            f"{err:.3g} (tolerance {ROTATION_TOL:g}); R is world→camera, rows = camera axes"
        )
    det = float(np.linalg.det(R))
    if det < 0:
        raise ValueError(
            f"{source}: [camera] key 'R' is not a rotation: det R = {det:.6g} (a reflection; "
            "expected +1, right-handed x right, y down, z forward)"
        )
    size = {k: (_number(source, k, table[k], positive=True) if k in table else None) for k in ("width", "height")}
    cam = Camera(f=jnp.asarray(fx), c=jnp.asarray(c), R=jnp.asarray(R), t=jnp.asarray(t))
    return CameraSpec(camera=cam, width=size["width"], height=size["height"], fy_over_fx=fy / fx)


def load_toml(path) -> CameraSpec:
    """Read a camera file.  -> `CameraSpec`.

    Layout (world frame Y up, metres; camera axes as in this module)::

        [camera]
        f = 1000.0                 # or fx = …, fy = … (pixels; non-square pixels)
        c = [640.0, 360.0]         # principal point (pixels)
        R = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]   # world→camera; rows = camera axes in world coords
        t = [0.0, 1.0, 5.0]        # X_c = R X + t (metres)
        width = 1280               # optional image size (pixels)
        height = 720

    ValueError naming the file and the key for: no ``[camera]`` table, another top-level
    key, an unknown key (the allowed ones are listed), a missing or non-numeric value, a
    non-positive f/fx/fy/width/height, c not 2 numbers, t not 3, R not a rotation
    (orthonormal within `ROTATION_TOL`, det +1).  FileNotFoundError if absent.
    """

    raw = read_toml(path, what="camera")
    if "camera" not in raw:
        raise ValueError(f"{path}: missing [camera] table (expected keys {', '.join(CAMERA_KEYS)})")
    other = [k for k in raw if k != "camera"]
    if other:
        raise ValueError(
            f"{path}: unknown top-level key(s) {', '.join(map(repr, other))}; "
            "a camera file holds only the [camera] table"
        )
    return spec_from_table(raw["camera"], str(path))


def _toml_float(v: float) -> str:
    # repr is the shortest text that reads back to the same float, and is valid TOML
    # for every finite value (1e-05, 1e+16 included)
    return repr(float(v))


def spec_table(spec: CameraSpec) -> dict:
    """The ``[camera]`` table of a spec, plain floats and lists (``f`` when fy_over_fx is
    1, else ``fx`` and ``fy``; ``width``/``height`` when known): what `save_toml` writes
    and a track's JSON records, `spec_from_table` reads it back."""
    cam = spec.camera
    fx = float(np.asarray(cam.f))
    ratio = float(spec.fy_over_fx)
    table: dict = {"f": fx} if ratio == 1.0 else {"fx": fx, "fy": fx * ratio}
    table["c"] = [float(v) for v in np.asarray(cam.c).reshape(-1)]
    table["R"] = [[float(v) for v in row] for row in np.asarray(cam.R).reshape(-1, 3)]
    table["t"] = [float(v) for v in np.asarray(cam.t).reshape(-1)]
    for k in ("width", "height"):
        if getattr(spec, k) is not None:
            table[k] = float(getattr(spec, k))
    return table


def save_toml(path, spec: CameraSpec) -> None:
    """Write ``spec`` in the `load_toml` layout (``f`` when fy_over_fx is 1, else ``fx``
    and ``fy``); it reads back to the same numbers.  Validated as `load_toml` validates
    (ValueError naming the file), then written all at once (`files.atomic_write`)."""

    table = spec_table(spec)
    spec_from_table(table, str(path))  # refuse to write a file that load_toml would refuse

    def fmt(v):
        if isinstance(v, list):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        return _toml_float(v)

    text = "[camera]\n" + "".join(f"{k} = {fmt(v)}\n" for k, v in table.items())
    atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))


def default_camera(
    width: float,
    height: float,
    camera_height: float = 1.0,
    distance: float | None = None,
    *,
    tilt_deg: float = 0.0,
    focal: float | None = None,
    fov_deg: float | None = None,
) -> CameraSpec:
    """The camera assumed when no camera file is given.  -> `CameraSpec`.

    A camera looking along world +x, pitched ``tilt_deg`` degrees down from level
    (negative: up), its centre ``camera_height`` m above the ground (world y = 0) at
    (−distance, camera_height, 0) — on the vertical through the world origin when
    ``distance`` is None, else ``distance`` m behind it, so that the origin is that far
    in front.  Image right is world +z, image down world −y (Y up) for a level camera.
    Focal length ``focal`` pixels, or that of a field of view of ``fov_deg`` degrees
    across the longer image side (f = max(width, height)/2 / tan(fov/2)); by default
    max(width, height), a field of view of 2·atan(1/2) ≈ 53°, about that of a normal
    lens.  Principal point at the image centre (width/2, height/2); square pixels.
    ValueError naming the argument for a non-positive size, camera height or focal length, a tilt
    outside (−90°, 90°), a field of view outside (0°, 180°), or both focal and fov_deg."""
    w = _number("default_camera", "width", width, positive=True, where="argument")
    h = _number("default_camera", "height", height, positive=True, where="argument")
    ch = _number("default_camera", "camera_height", camera_height, positive=True, where="argument")
    d = 0.0 if distance is None else _number("default_camera", "distance", distance, where="argument")
    if d < 0:
        raise ValueError(f"default_camera: distance must be >= 0 m, got {distance!r}")
    tilt = _number("default_camera", "tilt_deg", tilt_deg, where="argument")
    if not -90.0 < tilt < 90.0:
        raise ValueError(f"default_camera: tilt_deg must be within (-90, 90) degrees, got {tilt_deg!r}")
    if focal is not None and fov_deg is not None:
        raise ValueError("default_camera: give focal or fov_deg, not both")
    f = max(w, h)
    if focal is not None:
        f = _number("default_camera", "focal", focal, positive=True, where="argument")
    elif fov_deg is not None:
        fov = _number("default_camera", "fov_deg", fov_deg, positive=True, where="argument")
        if not fov < 180.0:
            raise ValueError(f"default_camera: fov_deg must be within (0, 180) degrees, got {fov_deg!r}")
        f = 0.5 * max(w, h) / np.tan(np.radians(fov) / 2.0)
    position = np.array([-d, ch, 0.0])
    t = np.radians(tilt)
    # (level: exactly +x, the camera this function has always given)
    ahead = np.array([np.cos(t), -np.sin(t), 0.0]) if tilt else np.array([1.0, 0.0, 0.0])
    cam = look_at(position, position + ahead, f=float(f), c=(w / 2.0, h / 2.0))
    return CameraSpec(camera=cam, width=w, height=h, fy_over_fx=1.0)


def square_pixels(points, spec: CameraSpec):
    """Image points of a camera with fx ≠ fy as a camera with the single focal length
    f = fx would see them.  points (…,2) pixels -> (…,2).

    The tracker's `Camera` has one focal length; v = fy·y/z + c_y becomes
    c_y + (v − c_y)·fx/fy = fx·y/z + c_y, so ``project(spec.camera, X)`` applies to the
    result.  u is unchanged; NaN (missing) points stay NaN.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.shape[-1:] != (2,):
        raise ValueError(f"square_pixels: points must have shape (…,2), got {p.shape}")
    ratio = float(spec.fy_over_fx)
    if not (np.isfinite(ratio) and ratio > 0):
        raise ValueError(f"square_pixels: fy_over_fx must be a positive number, got {spec.fy_over_fx!r}")
    cy = float(np.asarray(spec.camera.c)[1])
    out = p.copy()
    out[..., 1] = cy + (p[..., 1] - cy) / ratio
    return out


def file_pixels(points, camera: Camera, fy_over_fx: float):
    """The inverse of `square_pixels`: points in the square pixels of ``camera`` (what
    ``project(camera, X)`` gives) as the file's camera with fy = fy_over_fx·fx sees
    them, v = c_y + (v − c_y)·fy/fx.  points (…,2) -> (…,2), a new array."""
    out = np.array(points, dtype=np.float64)
    cy = float(np.asarray(camera.c)[1])
    out[..., 1] = cy + (out[..., 1] - cy) * float(fy_over_fx)
    return out
