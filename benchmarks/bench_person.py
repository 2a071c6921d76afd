"""What estimating the person's posture offset online costs (`aspace_jax.tracker.person`).

For each N: ms per frame of one PFT run without the estimate (`tracker.build(...).run`)
and with it (`person.track`: the same filter step plus one extended Kalman step of the
36-D offset a frame), the same model (trained with its subjects named, b = 10), key and
frames, after compilation; the ratio of the two, measured in one run.  Real CMU data
when the data folder is found (the catalogue's training cycles; S2 lateral, all joints),
else the synthetic walker.  float32.

    python benchmarks/bench_person.py [--n 500,10000] [--frames 120] [--repeats 3]
"""

from __future__ import annotations

import argparse
import sys
import time
from functools import partial
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aspace_jax import tracker  # noqa: E402
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.prior import from_motions
from aspace_jax.tracker import TrackerConfig, TrackerParams, person  # noqa: E402


@partial(jax.jit, static_argnames=("config",))
def plain(key, model, init, obs, ctxs, config, params):
    trk = tracker.build(model, config, params)
    return trk.run(trk.init(key, init), obs, ctxs)[1].joints


@partial(jax.jit, static_argnames=("config",))
def with_person(key, model, init, obs, ctxs, config, params):
    return person.track(key, model, init, obs, ctxs, config, params).outputs.joints


def problem(frames: int):
    cyc = datasets.action_cycles("walk", synthetic_fallback=True)
    model, _ = from_motions.learn_from_motions(cyc.joints, b=10, d=10, subjects=cyc.subject)
    if cyc.source.startswith("cmu"):
        gt, name = datasets.test_sequence("S2").joints, "S2"
    else:
        gt, name = datasets.test_sequence("synthetic").joints, "synthetic"
    gt = np.asarray(gt)[: 10 + frames]
    p = tracker.protocol(
        jax.random.PRNGKey(0),
        model,
        gt,
        "lateral",
        None,
        TrackerConfig.defaults("pft"),
        TrackerParams.defaults(),
        runs=1,
    )
    f32 = lambda t: jax.tree_util.tree_map(
        lambda a: a.astype(np.float32) if np.issubdtype(a.dtype, np.floating) else a, t
    )
    return f32(model), f32(p.initial_postures), f32(p.observations), f32(p.contexts), name, cyc.source


def best(fn, repeats):
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        out.append(time.perf_counter() - t)
    return min(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", default="500,10000")
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    model, init, obs, ctxs, name, source = problem(args.frames)
    T = obs.mask.shape[0]
    params = jax.tree_util.tree_map(lambda a: a.astype(np.float32), TrackerParams.defaults())
    print(f"{name} ({source}), lateral, all joints, {T} frames, b = {model.b}, one run, best of {args.repeats}")
    print("| N | PFT ms/frame | PFT + person ms/frame | ratio |")
    print("|---|---|---|---|")
    key = jax.random.PRNGKey(1)
    for n in (int(v) for v in args.n.split(",")):
        cfg = TrackerConfig.defaults("pft", n_particles=n)
        a = lambda: plain(key, model, init, obs, ctxs, cfg, params)
        b = lambda: with_person(key, model, init, obs, ctxs, cfg, params)
        jax.block_until_ready(a())
        jax.block_until_ready(b())  # compiled
        ta, tb = best(a, args.repeats), best(b, args.repeats)
        print(f"| {n} | {1000 * ta / T:.2f} | {1000 * tb / T:.2f} | {tb / ta:.2f} |", flush=True)


if __name__ == "__main__":
    main()
