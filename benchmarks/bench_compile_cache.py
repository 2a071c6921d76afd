"""Wall time of ``aspace-jax track --keypoints`` in a fresh process: the first call
(empty compilation cache), a second call (the programs read from the cache), two clips
of other lengths with that cache (one in the first clip's bucket of lengths for the
image fit, `world.image_fit.padded_length`, one in a bucket of its own), and a call with
the cache switched off.  A synthetic walker: a model of three subjects at 120 fps, a
held-out walk seen by a side camera at 30 fps.

    python benchmarks/bench_compile_cache.py [--particles 500] [--seconds 4]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from aspace_jax.core import body, camera, compile_cache  # noqa: E402
from aspace_jax.datasets import synthetic  # noqa: E402
from aspace_jax.io import keypoints  # noqa: E402
from aspace_jax.prior import from_motions, model_file  # noqa: E402
from aspace_jax.world import image_fit  # noqa: E402


def other_lengths(frames: int) -> tuple[int, int]:
    """Two clip lengths besides ``frames``: the shortest in its image-fit bucket, and the
    longest in the bucket below."""
    bucket = image_fit.padded_length(frames)
    same = min(t for t in range(1, frames) if image_fit.padded_length(t) == bucket)
    return same, max(t for t in range(1, frames) if image_fit.padded_length(t) < bucket)


def scene(folder: Path, seconds: float) -> tuple[list[str], dict]:
    """Model, camera and keypoint files in folder -> (the track command's arguments,
    {frames: keypoint file} for the clip and two shorter ones, `other_lengths`)."""
    motions = synthetic.walker(seed=3, n_subjects=4, n_cycles=max(3, int(seconds)))
    model, _ = from_motions.learn_from_motions(motions[0::2], b=5, d=10)
    J = np.asarray(motions[1].joints, float)[: int(seconds * 120)]
    J = J - [0.0, J[:, [body.L_HEEL, body.R_HEEL], 1].min() - 0.08, 0.0]
    cam = camera.lateral(J[:, body.PELVIS])
    kp, _ = keypoints.project_sequence(jax.random.key(0), J, cam, 120.0, 30.0, noise_px=2.0)
    model_file.save(model, folder / "walk.npz")
    camera.save_toml(folder / "cam.toml", camera.CameraSpec(cam, 1280.0, 720.0, 1.0))
    files = {}
    T = kp.points.shape[0]
    for n in (T, *other_lengths(T)):
        files[n] = folder / f"kp{n}.csv"
        keypoints.write_csv(
            files[n], kp._replace(points=kp.points[:n], confidence=kp.confidence[:n], frames=kp.frames[:n])
        )
    return ["track", "--model", str(folder / "walk.npz"), "--camera", str(folder / "cam.toml")], files


def timed(args: list[str], env: dict) -> tuple[float, int, float]:
    """One command in a fresh process, JAX's compile log on.  -> (wall s, programs
    compiled, not read from the cache, and their compile s)."""
    t0 = time.perf_counter()
    run = "import sys; from aspace_jax.cli import main; sys.exit(main(sys.argv[1:]))"
    env = {**env, "JAX_LOG_COMPILES": "1"}
    r = subprocess.run([sys.executable, "-c", run, *args], env=env, capture_output=True, text=True, cwd=REPO)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(r.stderr[-2000:])
    hits = re.findall(r"compilation cache hit for '([^']+)'", r.stderr)
    done = re.findall(r"Finished XLA compilation of (\S+) in ([0-9.e-]+) sec", r.stderr)
    new = []
    for name, sec in done:  # a program read back from the cache logs a hit, then "Finished"
        key = re.sub(r"^jit\((.*)\)$", r"jit_\1", name)
        if key in hits:
            hits.remove(key)
        else:
            new.append(float(sec))
    return wall, len(new), sum(new)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=500)
    ap.add_argument("--seconds", type=float, default=4.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cmd, files = scene(tmp, args.seconds)
        T, same, below = files
        env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
        calls = (
            (f"first call (empty cache), {T} frames", "cache", T),
            (f"second call (programs read back), {T} frames", "cache", T),
            (f"another length, the same fit bucket, {same} frames", "cache", same),
            (f"another length, a new fit bucket, {below} frames", "cache", below),
            (f"cache off, {T} frames", "off", T),
        )
        rows = []
        for name, cache, n in calls:
            env[compile_cache.ENV] = str(tmp / cache) if cache != "off" else "off"
            out = tmp / f"{len(rows)}.json"
            track = [*cmd, "--keypoints", str(files[n]), "--particles", str(args.particles), "-o", str(out)]
            rows.append((name, timed(track, env)))
        size = sum(f.stat().st_size for f in (tmp / "cache").rglob("*") if f.is_file())
    print(f"track --keypoints, {args.seconds:g} s at 30 fps, N = {args.particles}, fresh process each")
    print("| call | wall s | programs compiled (not read back) | their compile s |")
    print("|---|---|---|---|")
    for name, (wall, n, sec) in rows:
        print(f"| {name} | {wall:.1f} | {n} | {sec:.1f} |")
    print(f"second call / first call: {rows[1][1][0] / rows[0][1][0]:.2f}; cache folder {size / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
