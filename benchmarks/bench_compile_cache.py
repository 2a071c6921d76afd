"""Wall time of ``aspace-jax track --keypoints`` in a fresh process: the first call
(empty compilation cache), a second call (the programs read from the cache), and a call
with the cache switched off.  A synthetic walker: a model of three subjects at 120 fps,
a held-out walk seen by a side camera at 30 fps.

    python benchmarks/bench_compile_cache.py [--particles 500] [--seconds 4]
"""

from __future__ import annotations

import argparse
import os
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


def scene(folder: Path, seconds: float) -> list[str]:
    """Model, camera and keypoint files in folder -> the track command's arguments."""
    motions = synthetic.walker(seed=3, n_subjects=4, n_cycles=max(3, int(seconds)))
    model, _ = from_motions.learn_from_motions(motions[0::2], b=5, d=10)
    J = np.asarray(motions[1].joints, float)[: int(seconds * 120)]
    J = J - [0.0, J[:, [body.L_HEEL, body.R_HEEL], 1].min() - 0.08, 0.0]
    cam = camera.lateral(J[:, body.PELVIS])
    kp, _ = keypoints.project_sequence(jax.random.key(0), J, cam, 120.0, 30.0, noise_px=2.0)
    model_file.save(model, folder / "walk.npz")
    camera.save_toml(folder / "cam.toml", camera.CameraSpec(cam, 1280.0, 720.0, 1.0))
    keypoints.write_csv(folder / "kp.csv", kp)
    return ["track", "--model", str(folder / "walk.npz"), "--camera", str(folder / "cam.toml")]


def timed(args: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    run = "import sys; from aspace_jax.cli import main; sys.exit(main(sys.argv[1:]))"
    r = subprocess.run([sys.executable, "-c", run, *args], env=env, capture_output=True, text=True, cwd=REPO)
    if r.returncode != 0:
        raise SystemExit(r.stderr[-2000:])
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=500)
    ap.add_argument("--seconds", type=float, default=4.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cmd = scene(tmp, args.seconds)
        env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
        rows = []
        for name, cache in (("first call", "cache"), ("second call", "cache"), ("cache off", "off")):
            env[compile_cache.ENV] = str(tmp / cache) if cache != "off" else "off"
            out = tmp / f"{len(rows)}.json"
            rows.append(
                (
                    name,
                    timed(
                        [*cmd, "--keypoints", str(tmp / "kp.csv"), "--particles", str(args.particles), "-o", str(out)],
                        env,
                    ),
                )
            )
        size = sum(f.stat().st_size for f in (tmp / "cache").rglob("*") if f.is_file())
    print(f"track --keypoints, {args.seconds:g} s at 30 fps, N = {args.particles}, fresh process each")
    print("| call | wall s |")
    print("|---|---|")
    for name, s in rows:
        print(f"| {name} | {s:.1f} |")
    print(f"second call / first call: {rows[1][1] / rows[0][1]:.2f}; cache folder {size / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
