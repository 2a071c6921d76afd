"""Figures of a keypoint track (`world.track_keypoints`): the 2D fit in the image and
the 3D motion (matplotlib, Agg backend)."""

from __future__ import annotations

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from aspace_jax.core import body
from aspace_jax.core import camera as camera_mod
from aspace_jax.core.files import atomic_write


def keypoint_figure(res, kp, spec, path, frames: int = 4) -> None:
    """Top row: ``frames`` evenly spaced frames in the image, keypoints (dots, size by
    confidence) and the projected estimate (stick figure); bottom: the pelvis path seen
    from above with the heading every half second, and the estimate's stick figures in
    3D at the same frames."""

    matplotlib.use("Agg")

    T = res.joints.shape[0]
    idx = np.unique(np.linspace(0, T - 1, frames).round().astype(int))
    # back to the file's pixels when fx != fy (the tracker works in square pixels)
    proj = camera_mod.file_pixels(camera_mod.project(spec.camera, res.joints), spec.camera, spec.fy_over_fx)
    fig = plt.figure(figsize=(3.2 * len(idx), 7.5))
    for k, t in enumerate(idx):
        ax = fig.add_subplot(2, len(idx), k + 1)
        for a, b in zip(body.LIMB_START, body.LIMB_END):
            ax.plot(proj[t, [a, b], 0], proj[t, [a, b], 1], "-", color="tab:blue", lw=1.5)
        ok = kp.confidence[t] > 0
        ax.scatter(
            kp.points[t, ok, 0], kp.points[t, ok, 1], s=8 + 30 * kp.confidence[t, ok], color="tab:orange", zorder=3
        )
        ax.invert_yaxis()
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"frame {int(kp.frames[t])}", fontsize=9)
        ax.tick_params(labelsize=7)
    ax = fig.add_subplot(2, 2, 3)
    ax.plot(res.root[:, 0], res.root[:, 2], "-", color="tab:blue", lw=1.5, label="pelvis")
    step = max(1, int(round(res.fps / 2)))
    for t in range(0, T, step):
        h = res.heading[t]
        ax.arrow(
            res.root[t, 0], res.root[t, 2], 0.2 * np.cos(h), -0.2 * np.sin(h), head_width=0.04, color="tab:red", lw=0.8
        )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("path from above (arrows: heading)", fontsize=9)
    ax3 = fig.add_subplot(2, 2, 4, projection="3d")
    for t in idx:
        J = res.joints[t]
        for a, b in zip(body.LIMB_START, body.LIMB_END):
            ax3.plot(J[[a, b], 0], J[[a, b], 2], J[[a, b], 1], "-", lw=1.2)
    ax3.set_xlabel("x")
    ax3.set_ylabel("z")
    ax3.set_zlabel("y (up)")
    ax3.set_title("estimate, 3D", fontsize=9)
    fig.tight_layout()
    atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=90))
    plt.close(fig)
