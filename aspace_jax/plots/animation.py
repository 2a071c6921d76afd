"""An animation of a 3D motion, GIF or MP4: the 15-joint skeleton in 3D over its ground
path, beside it the 2D keypoints with the estimate reprojected on the image plane, below
it a time strip (the per-frame error against a ground truth, else the pelvis speed) with
a cursor (matplotlib, Agg backend).  The GIF is written by Pillow, which matplotlib
itself requires; the MP4 by the ffmpeg that the optional ``imageio-ffmpeg`` package
(``pip install 'aspace_jax[video]'``) ships.

The figure is built once and each frame only moves its artists (every skeleton is one
line with NaN breaks between limbs), so a frame costs one canvas draw.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402
from PIL import Image  # noqa: E402

from aspace_jax.core import body  # noqa: E402
from aspace_jax.core import camera as camera_mod  # noqa: E402
from aspace_jax.core.files import atomic_path, atomic_write  # noqa: E402
from aspace_jax.core.metrics import joint_error_mm_f64, root_relative  # noqa: E402

#: GIF frame delays are whole hundredths of a second and browsers draw delays under
#: 20 ms slower than asked: faster motions are shown at this rate, frames skipped
MAX_GIF_FPS = 25.0

#: the fastest an MP4 is shown (its frame rate is free)
MAX_MP4_FPS = 60.0

#: the formats `animate` writes
FORMATS = (".gif", ".mp4")

#: half the side of the 3D box that follows the pelvis (m)
BOX_HALF_M = 1.1


class Animation(NamedTuple):
    """What `animate` wrote: the motion frames shown (indices into the motion), the
    animation's frame rate and frame delay (ms; a GIF's to the nearest whole 10 ms),
    and the per-frame error (mm) against the truth (root-relative, eq. 6.1 on the
    joints moved to a common pelvis) or None."""

    frames: np.ndarray
    fps: float
    delay_ms: int
    error_mm: np.ndarray | None


def limb_polyline(joints) -> np.ndarray:
    """The 12 limbs of each frame as one polyline: start, end, NaN (a break) per limb.
    joints (…,15,3) -> (…,36,3) (any trailing size: 2D points work alike)."""
    J = np.asarray(joints, float)
    gap = np.full(J.shape[:-2] + (body.N_LIMBS, 1, J.shape[-1]), np.nan)
    seg = np.stack([J[..., body.LIMB_START, :], J[..., body.LIMB_END, :]], axis=-2)
    return np.concatenate([seg, gap], axis=-2).reshape(J.shape[:-2] + (3 * body.N_LIMBS, J.shape[-1]))


def shown_frames(T: int, fps: float, every: int = 1, max_fps: float = MAX_GIF_FPS) -> tuple[np.ndarray, float]:
    """The frames of a T-frame motion at ``fps`` that the GIF shows: every ``every``-th,
    and more skipped if that is still faster than ``max_fps``.  -> (indices, GIF fps)."""
    if T < 1:
        raise ValueError(f"joints: expected at least one frame, got {T}")
    if not fps > 0:
        raise ValueError(f"fps: expected a positive frame rate, got {fps}")
    if int(every) < 1:
        raise ValueError(f"every: expected a whole number >= 1, got {every}")
    step = max(int(every), int(np.ceil(fps / max_fps - 1e-9)))
    return np.arange(0, T, step), fps / step


def _ground(a):
    """World (x, y up, z) -> the plot's (x, z, y): matplotlib's 3D axes have z up."""
    return a[..., 0], a[..., 2], a[..., 1]


def _skeleton_panel(fig, cell, J, G):
    """The 3D panel: the ground path, the path so far, the skeleton (and the truth ``G``)
    in a box of side 2·`BOX_HALF_M` that follows the pelvis.  -> (axes, update(k))."""
    ax3 = fig.add_subplot(cell, projection="3d")
    pelvis = J[:, body.PELVIS]
    # the automatic viewpoint looks across the walking direction (a side view from a
    # little above): the azimuth of the path's mean direction minus 90°
    step = pelvis[-1] - pelvis[0]
    azim = np.degrees(np.arctan2(step[2], step[0])) - 90.0 if np.hypot(step[0], step[2]) > 0.2 else -60.0
    ax3.view_init(elev=15.0, azim=azim)
    # the ground path: the pelvis on the floor, the lowest point of the motion (y = 0 in
    # a world track; a performance frame has its origin at the first pelvis)
    low = float(np.nanmin(J[..., 1]))
    floor = pelvis * np.array([1.0, 0.0, 1.0]) + np.array([0.0, low, 0.0])
    (path_line,) = ax3.plot([], [], [], color="0.6", lw=1.0, label="ground path")
    (trail,) = ax3.plot([], [], [], color="tab:blue", lw=1.0, alpha=0.6)
    (est,) = ax3.plot([], [], [], color="tab:blue", lw=2.0, label="estimate")
    tru = ax3.plot([], [], [], color="tab:orange", lw=1.5, label="truth")[0] if G is not None else None
    for name, set_label in (("x (m)", ax3.set_xlabel), ("z (m)", ax3.set_ylabel), ("y up (m)", ax3.set_zlabel)):
        set_label(name, fontsize=8)
    ax3.tick_params(labelsize=6, pad=0)
    # few ticks: text is most of a frame's drawing time
    for axis in (ax3.xaxis, ax3.yaxis, ax3.zaxis):
        axis.set_major_locator(MaxNLocator(3))
    ax3.set_box_aspect((1, 1, 1))
    ax3.legend(loc="upper left", fontsize=7)
    top = max(low + 2 * BOX_HALF_M, float(np.nanmax(J[..., 1])) + 0.1)

    def update(k):
        est.set_data_3d(*_ground(limb_polyline(J[k])))
        cx, _, cz = pelvis[k]
        # matplotlib does not clip 3D lines to the axes: the path outside the box is cut
        near = np.where((np.abs(floor[:, [0, 2]] - (cx, cz)) <= BOX_HALF_M).all(-1)[:, None], floor, np.nan)
        path_line.set_data_3d(*_ground(near))
        trail.set_data_3d(*_ground(near[: k + 1]))
        if tru is not None:
            tru.set_data_3d(*_ground(limb_polyline(G[k])))
        ax3.set_xlim(cx - BOX_HALF_M, cx + BOX_HALF_M)
        ax3.set_ylim(cz - BOX_HALF_M, cz + BOX_HALF_M)
        ax3.set_zlim(low, top)

    return ax3, update


def _image_panel(fig, cell, J, K, camera, fy_over_fx):
    """The image plane: the keypoints ``K`` and the estimate projected by ``camera``
    (back to the file's pixels with ``fy_over_fx``).  -> (moving artists, update(k))."""
    ax2 = fig.add_subplot(cell)
    proj = camera_mod.file_pixels(camera_mod.project(camera, J), camera, fy_over_fx)
    seen = np.concatenate([K[np.isfinite(K).all(-1)], proj.reshape(-1, 2)])
    mid, half = 0.5 * (seen.min(0) + seen.max(0)), 0.55 * (seen.max(0) - seen.min(0)).max() + 1.0
    ax2.set_xlim(mid[0] - half, mid[0] + half)
    ax2.set_ylim(mid[1] + half, mid[1] - half)  # image rows grow downwards
    ax2.set_aspect("equal", adjustable="box")
    ax2.xaxis.set_major_locator(MaxNLocator(4))
    ax2.yaxis.set_major_locator(MaxNLocator(4))
    (rep,) = ax2.plot([], [], color="tab:blue", lw=1.5, label="estimate, reprojected")
    dots = ax2.scatter([], [], s=14, color="tab:orange", zorder=3, label="keypoints")
    ax2.legend(loc="lower right", fontsize=7)
    ax2.tick_params(labelsize=6)
    ax2.set_title("image plane (px)", fontsize=9)

    def update(k):
        rep.set_data(*limb_polyline(proj[k]).T)
        ok = np.isfinite(K[k]).all(-1)
        dots.set_offsets(K[k][ok] if ok.any() else np.empty((0, 2)))

    return [rep, dots], update


def _time_strip(fig, cell, J, fps, err):
    """The strip below: the per-frame error ``err`` (mm) or, without one, the pelvis's
    ground speed, with a cursor.  -> (cursor, update(k))."""
    axt = fig.add_subplot(cell)
    t = np.arange(J.shape[0]) / fps
    if err is not None:
        axt.plot(t, err, color="tab:red", lw=1.0)
        axt.set_ylabel("error (mm)", fontsize=8)
    else:
        speed = np.r_[0.0, np.linalg.norm(np.diff(J[:, body.PELVIS][:, [0, 2]], axis=0), axis=-1) * fps]
        axt.plot(t, speed, color="tab:blue", lw=1.0)
        axt.set_ylabel("speed (m/s)", fontsize=8)
    axt.set_xlabel("time (s)", fontsize=8)
    axt.set_xlim(0.0, max(t[-1], 1.0 / fps))
    axt.tick_params(labelsize=6)
    axt.yaxis.set_major_locator(MaxNLocator(3))
    cursor = axt.axvline(0.0, color="k", lw=1.0)
    return cursor, lambda k: cursor.set_xdata([t[k], t[k]])


def _checked(joints, truth, keypoints, camera):
    """The motion, truth and keypoints as float arrays, checked.  -> (J, G, K)."""
    J = np.asarray(joints, float)
    if J.ndim != 3 or J.shape[1:] != (body.N_JOINTS, 3):
        raise ValueError(f"joints: expected (T,15,3) metres, got shape {J.shape}")
    G = None if truth is None else np.asarray(truth, float)
    if G is not None and G.shape != J.shape:
        raise ValueError(f"truth: expected the motion's shape {J.shape}, got {G.shape}")
    K = None if keypoints is None else np.asarray(keypoints, float)
    if K is not None:
        if K.shape != (J.shape[0], body.N_JOINTS, 2):
            raise ValueError(f"keypoints: expected ({J.shape[0]},15,2) pixels, got shape {K.shape}")
        if camera is None:
            raise ValueError("camera: the keypoints need the camera that saw them, to reproject the estimate")
    return J, G, K


def animate(
    path,
    joints,
    fps: float,
    *,
    truth=None,
    keypoints=None,
    camera: camera_mod.Camera | None = None,
    fy_over_fx: float = 1.0,
    every: int = 1,
    title: str = "",
    dpi: int = 72,
) -> Animation:
    """Write an animation of a motion to ``path``: a GIF (.gif) or an H.264 MP4 (.mp4, the
    video extra).

    joints: (T,15,3) world metres, Y up, at ``fps``; truth: (T,15,3) ground truth in the
    same frame (drawn in orange, with the per-frame root-relative error in the strip
    below), NaN joints skipped; keypoints: (T,15,2) observed pixels (NaN where missing),
    drawn with the estimate reprojected by ``camera`` (required with them; the tracker's
    square pixels are brought back to the file's with ``fy_over_fx``).  Every
    ``every``-th frame is shown, and frames are skipped beyond `MAX_GIF_FPS` (a GIF) or
    `MAX_MP4_FPS`.
    -> `Animation`.  ValueError on inconsistent shapes."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"path: expected a file ending in {', '.join(FORMATS)}, got {path}")
    J, G, K = _checked(joints, truth, keypoints, camera)
    T = J.shape[0]
    idx, gif_fps = shown_frames(T, fps, every, MAX_GIF_FPS if suffix == ".gif" else MAX_MP4_FPS)
    err = None if G is None else joint_error_mm_f64(root_relative(J), root_relative(G))

    fig = plt.figure(figsize=(9.6 if K is not None else 6.4, 6.0), dpi=dpi)
    grid = fig.add_gridspec(2, 2 if K is not None else 1, height_ratios=(4, 1))
    ax3, updates = _skeleton_panel(fig, grid[0, 0], J, G)
    moving, updates = [ax3], [updates]
    if K is not None:
        artists, update = _image_panel(fig, grid[0, 1], J, K, camera, fy_over_fx)
        moving, updates = moving + artists, updates + [update]
    cursor, update = _time_strip(fig, grid[1, :], J, fps, err)
    label = fig.suptitle("", fontsize=9)
    moving, updates = moving + [cursor, label], updates + [update]

    # blitting: the figure without what moves is drawn once; each frame restores it and
    # draws the 3D panel (its box follows the pelvis) and the moving 2D artists on top
    for a in moving:
        a.set_animated(True)
    fig.canvas.draw()
    background = fig.canvas.copy_from_bbox(fig.bbox)
    images = []
    for k in idx:
        for update in updates:
            update(k)
        extra = f", error {err[k]:.0f} mm" if err is not None and np.isfinite(err[k]) else ""
        label.set_text(f"{title + ': ' if title else ''}frame {k} of {T}, {k / fps:.2f} s{extra}")
        fig.canvas.restore_region(background)
        for a in moving:
            fig.draw_artist(a)
        images.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    if suffix == ".mp4":
        _write_mp4(path, images, gif_fps)
        return Animation(frames=idx, fps=gif_fps, delay_ms=int(round(1000.0 / gif_fps)), error_mm=err)
    # GIF delays are whole hundredths of a second
    delay = 10 * max(1, int(round(100.0 / gif_fps)))
    pil = [Image.fromarray(a) for a in images]
    atomic_write(
        path, lambda fh: pil[0].save(fh, format="GIF", save_all=True, append_images=pil[1:], duration=delay, loop=0)
    )
    return Animation(frames=idx, fps=gif_fps, delay_ms=delay, error_mm=err)


def _write_mp4(path, images: list, fps: float) -> None:
    """H.264 MP4 of the RGB frames (H,W,3) at ``fps``, padded with white to even sizes
    (yuv420p needs them), written whole (`core.files.atomic_path`)."""
    try:
        import imageio_ffmpeg  # optional: the video extra
    except ModuleNotFoundError:
        raise ValueError(f"{path}: MP4 output needs the video extra: pip install 'aspace_jax[video]'") from None
    H, W = images[0].shape[:2]
    pad = ((0, H % 2), (0, W % 2), (0, 0))

    with atomic_path(path) as tmp:
        # ffmpeg writes the temporary file itself, by name (its suffix says nothing)
        out = imageio_ffmpeg.write_frames(
            str(tmp),
            (W + W % 2, H + H % 2),
            fps=fps,
            codec="libx264",
            macro_block_size=1,
            output_params=["-f", "mp4"],
            ffmpeg_log_level="error",
        )
        out.send(None)
        for a in images:
            out.send(np.ascontiguousarray(np.pad(a, pad, constant_values=255)))
        out.close()


def animate_tracked(path, result, truth, fps: float, joint_ids=None, run: int = 0, title: str = "") -> Animation:
    """`animate` of one run of a `tracker.track_sequence` result over its ground truth:
    the run's joints of the tracked frames, the truth ``truth`` (T,15,3) at those frames,
    and the observed joints ``joint_ids`` (default all) projected by the result's camera
    as the keypoints.  -> `Animation`."""
    frames = np.asarray(result.frames)
    G = np.asarray(truth, float)[frames]
    K = np.array(camera_mod.project(result.camera, G))
    if joint_ids is not None:
        hidden = np.setdiff1d(np.arange(body.N_JOINTS), np.asarray(joint_ids))
        K[:, hidden] = np.nan
    return animate(path, np.asarray(result.joints)[run], fps, truth=G, keypoints=K, camera=result.camera, title=title)
