"""Rendering time of `plots.animation.animate`: a clip of the synthetic walker with its
truth and its keypoints (the view of ``track --keypoints --animate``), and of the motion
alone (``view MOTION``).

    python benchmarks/bench_animation.py [--seconds 10] [--fps 30]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aspace_jax.core import body  # noqa: E402
from aspace_jax.core import camera as camera_mod  # noqa: E402
from aspace_jax.plots import animation  # noqa: E402
from tests.helpers import walker_joints  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--fps", type=float, default=30.0)
    args = ap.parse_args()
    J = walker_joints(0, args.seconds, args.fps)
    G = J + np.random.default_rng(0).normal(scale=0.01, size=J.shape)
    cam = camera_mod.lateral(J[:, body.PELVIS])
    K = np.asarray(camera_mod.project(cam, J))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        a = animation.animate(Path(tmp) / "a.gif", J, args.fps, truth=G, keypoints=K, camera=cam)
        blit = time.perf_counter() - t0
        t0 = time.perf_counter()
        animation.animate(Path(tmp) / "b.gif", J, args.fps)
        alone = time.perf_counter() - t0
    print(f"{args.seconds:g} s at {args.fps:g} fps: {len(a.frames)} GIF frames at {a.fps:g} fps")
    print(f"with truth and keypoints  {blit:7.2f} s  ({1000 * blit / len(a.frames):.0f} ms/frame)")
    print(f"the motion alone          {alone:7.2f} s  ({1000 * alone / len(a.frames):.0f} ms/frame)")


if __name__ == "__main__":
    main()
