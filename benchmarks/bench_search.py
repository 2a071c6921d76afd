"""The keypoint tracker's start search (`world.search.initial_search`) and its stage-1
scoring, two layouts of the same sums timed in one run: `world.hypotheses` (every
hypothesis's joints placed, projected and scored, (Z,P,K,15,·)) against
`world.search.depth_scores` (the joints' camera coordinates a + z·β formed once per
posture × heading, depth the minor axis).  A synthetic walker: a model of two subjects
at 120 fps resampled to 30 fps, a held-out walk seen by a side camera, 2 px noise.

    python benchmarks/bench_search.py [--repeat 7] [--headings 36] [--depths 48]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aspace_jax import world  # noqa: E402
from aspace_jax.core import body, camera  # noqa: E402
from aspace_jax.datasets import synthetic  # noqa: E402
from aspace_jax.io import keypoints  # noqa: E402
from aspace_jax.prior import frame_rate, from_motions  # noqa: E402
from aspace_jax.world import search  # noqa: E402
from aspace_jax.world.geometry import posture_joints  # noqa: E402
from benchmarks.bench_sync import timed  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--headings", type=int, default=36)
    ap.add_argument("--depths", type=int, default=48)
    args = ap.parse_args(argv)

    motions = synthetic.walker(seed=3, n_subjects=3, n_cycles=3)
    model, _ = from_motions.learn_from_motions(motions[0::2], b=5, d=10)
    m30 = frame_rate.resample_rate(model, 30.0)
    J = np.asarray(motions[1].joints, float)[:240]
    J = J - [0.0, J[:, [body.L_HEEL, body.R_HEEL], 1].min() - 0.08, 0.0]
    cam = camera.lateral(J[:, body.PELVIS])
    kp, _ = keypoints.project_sequence(jax.random.key(0), J, cam, 120.0, 30.0, noise_px=2.0)
    dt = m30.mean.dtype
    obs = world.WorldObservation(jnp.asarray(kp.points, dt), jnp.asarray(kp.confidence, dt))
    cam = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dt), cam)
    lengths, gamma, foot = jnp.asarray(m30.lengths, dt), jnp.asarray(80.0, dt), jnp.asarray(0.08, dt)

    # stage 1 on one frame: every phase × heading × depth at the model's size, best depth
    rel = posture_joints(m30.space, m30.mean, lengths)  # (P,15,3)
    o = jax.tree_util.tree_map(lambda a: a[0], obs)
    headings = jnp.asarray(np.arange(args.headings) * (2 * np.pi / args.headings), dt)
    depths = jnp.asarray(np.geomspace(1.0, 40.0, args.depths), dt)
    placed = jax.jit(lambda: jnp.max(world.hypotheses(rel, o, cam, headings, depths, 1.0, gamma, foot)[0], axis=0))
    fast = jax.jit(lambda: jnp.max(search.depth_scores(rel, o, cam, headings, depths, 1.0, gamma, foot), axis=-1))
    a, b = np.asarray(placed()), np.asarray(fast())
    _, placed_s = timed(placed, args.repeat)
    _, fast_s = timed(fast, args.repeat)
    P, K, Z = rel.shape[0], args.headings, args.depths
    print(f"stage 1, one frame: {P} phases x {K} headings x {Z} depths = {P * K * Z} hypotheses, {dt}")
    print(f"  placed and scored (hypotheses):      {1e3 * placed_s:8.3f} ms")
    print(f"  depth minor (depth_scores):          {1e3 * fast_s:8.3f} ms   {placed_s / fast_s:.1f}x faster")
    print(f"  max rel. difference of the best-depth scores: {np.max(np.abs(a - b) / np.abs(a)):.2e}")
    same = np.unravel_index(np.argmax(a), a.shape) == np.unravel_index(np.argmax(b), b.shape)
    print(f"  same best (phase, heading): {same}")

    run = lambda: world.initial_search(m30, obs, cam, lengths, gamma, world.WorldParams(), 30.0, d=int(m30.d))  # noqa: E731
    first, whole_s = timed(run, args.repeat)
    print(
        f"initial_search (three stages, {search.search_length(obs.weight.shape[0], int(m30.d), 30.0)} frames): "
        f"{1e3 * whole_s:.1f} ms after compile; first call {first:.2f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
