"""Tracker speed and accuracy vs N (thesis fig. 6.5).

For N = 100 … 100000 and each variant (PFT, NPFT, generic PF): compile time, ms per
frame after compilation (one `run` over the sequence, `block_until_ready`), and the
mean 3D error of that run (eq. 6.1); plus the ratio to the NumPy reference step
(tests/reference/tracker_ref.py) at small N, measured in the same process.
Real CMU data when the data folder is found (the catalogue's first walking test
sequence, model from its training trials), else the synthetic walker.  float32.

    python benchmarks/bench_tracker.py [--frames 60] [--n 100,500,...] [--variants pft,npft,generic]
        [--repeats 3] [--batch 30 --batch-n 500 --batch-frames 0]
        [--actions walk,run] [--rates 0.6,0.8,1,1.25,1.6] [--b-other 3]

--actions: a model of several actions in one nested aSpace (`from_motions.learn_actions`,
b 5 for the first, --b-other (3) for each other) instead of the walking model; --rates: the
playback rates of the match (`TrackerConfig.rates`).

ms/frame is the minimum over --repeats runs (the machine is shared; say `uptime`).
--batch R also times the experiment runner's case: R runs vmapped (`run_batch`) at
N = --batch-n over --batch-frames frames (0: the whole sequence), seconds per cell.
"""

from __future__ import annotations

import argparse
import sys
import time
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aspace_jax import tracker  # noqa: E402
from aspace_jax.core import aspace, body, camera
from aspace_jax.core import metrics as evaluate
from aspace_jax.datasets import synthetic
from aspace_jax.prior import from_motions
from aspace_jax.tracker import TrackerConfig, TrackerParams  # noqa: E402


def _f32(tree):
    return jax.tree_util.tree_map(
        lambda a: jnp.asarray(a, jnp.float32) if jnp.issubdtype(jnp.asarray(a).dtype, jnp.floating) else jnp.asarray(a),
        tree,
    )


@partial(jax.jit, static_argnames=("config",))
def run_one(key, model, init, obs, ctxs, config, params):
    """One run of the default tracker (`tracker.build`), compiled once per config."""
    trk = tracker.build(model, config, params)
    return trk.run(trk.init(key, init), obs, ctxs)[1]


@partial(jax.jit, static_argnames=("config",))
def run_many(keys, model, init, obs, ctxs, config, params):
    return tracker.build(model, config, params).run_batch(keys, init, obs, ctxs)[1]


@partial(jax.jit, static_argnames=("config",))
def step_one(state, obs, ctx, model, config, params):
    return tracker.build(model, config, params).step(state, obs, ctx)


def inputs(model, gt, d: int):
    """What the tracker needs for a ground-truth sequence gt (T,15,3), float32: a lateral
    camera, the first d postures, the observations and contexts of frames d..T−1."""
    cam = _f32(camera.lateral(np.asarray(gt[:, body.PELVIS])))
    init = aspace.project(model.space, body.directions(gt[:d]))
    return (
        cam,
        init,
        tracker.observe(cam, gt[d:]),
        tracker.make_contexts(cam, gt[d:, body.PELVIS], body.limb_lengths(gt)),
    )


def load_problem(actions=("walk",), b_other: int = 3):
    """(model, gt joints (T,15,3), source name); b_other: directions of each later
    action in the nested aSpace (`train --actions` uses 5)."""
    try:
        from aspace_jax.datasets.catalogued import data_dir

        root = data_dir(required=False)
        if root is not None:
            from aspace_jax.datasets import catalogued as datasets

            test = datasets.test_sequence("S1", root)
            if len(actions) > 1:
                cyc = {a: list(datasets.action_cycles(a, root, split="train", min_cycles=2).joints) for a in actions}
                model, _ = from_motions.learn_actions(cyc, b=[5] + [b_other] * (len(actions) - 1), d=10)
                return model, np.asarray(test.joints), f"cmu S1, model of {'+'.join(actions)}"
            train = datasets.action_cycles("walk", root, split="train")
            model, _ = from_motions.learn_from_motions(train.joints, b=5, d=10)
            return model, np.asarray(test.joints), "cmu S1"
    except Exception as e:  # fall back to synthetic data, saying why
        print(f"# real data not used ({type(e).__name__}: {e}); synthetic walker instead")
    motions = synthetic.walker(seed=0, n_subjects=3, n_cycles=4, trials_per_subject=2)
    model, _ = from_motions.learn_from_motions(motions[0::2], b=5, d=10)
    return model, np.asarray(motions[1].joints), "synthetic"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--n", default="100,500,1000,5000,10000,100000")
    ap.add_argument("--variants", default="pft,npft,generic")
    ap.add_argument("--ref-n", type=int, default=20, help="N for the NumPy reference comparison")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--batch", type=int, default=0, help="also time R vmapped runs (run_batch)")
    ap.add_argument("--batch-n", type=int, default=500)
    ap.add_argument("--batch-frames", type=int, default=0)
    ap.add_argument("--actions", default="walk", help="comma list: a model of several actions")
    ap.add_argument("--rates", default="1", help="comma list of playback rates (TrackerConfig.rates)")
    ap.add_argument(
        "--b-other",
        type=int,
        default=3,
        help="with --actions: aSpace directions of each later action (train --actions: 5)",
    )
    args = ap.parse_args(argv)
    rates = tuple(float(r) for r in args.rates.split(","))

    model, gt, source = load_problem(tuple(a.strip() for a in args.actions.split(",")), args.b_other)
    model = _f32(model)
    d = 10
    gt_all = np.asarray(gt)
    gt = jnp.asarray(gt[: d + args.frames], jnp.float32)
    T = gt.shape[0] - d
    cam, init, obs, ctxs = inputs(model, gt, d)
    params = TrackerParams.defaults()
    params = TrackerParams(*(jnp.asarray(p, jnp.float32) for p in params))
    print(
        f"# source={source} F={model.mean.shape[0]} b={model.mean.shape[1]} frames={T} rates={rates} "
        f"devices={jax.devices()} float32"
    )
    print(f"{'variant':8s} {'N':>7s} {'compile_s':>9s} {'ms/frame':>9s} {'err_mm':>7s} {'pred/acc':>8s} {'hit':>6s}")
    rows = []
    for v in args.variants.split(","):
        for N in [int(n) for n in args.n.split(",")]:
            cfg = TrackerConfig.defaults(v, n_particles=N, rates=rates if v != "generic" else (1.0,))
            t0 = time.perf_counter()
            out = run_one(jax.random.key(0), model, init, obs, ctxs, cfg, params)
            jax.block_until_ready(out)
            first = time.perf_counter() - t0
            run_s = float("inf")
            for r in range(args.repeats):
                t0 = time.perf_counter()
                out = run_one(jax.random.key(1 + r), model, init, obs, ctxs, cfg, params)
                jax.block_until_ready(out)
                run_s = min(run_s, time.perf_counter() - t0)
            err = float(jnp.mean(evaluate.joint_error_mm(out.joints, gt[d:])))
            ms = 1000 * run_s / T
            rows.append((v, N, first - run_s, ms, err))
            print(
                f"{v:8s} {N:7d} {first - run_s:9.2f} {ms:9.2f} {err:7.2f} "
                f"{float(out.draws_per_accept.mean()):8.2f} {float(out.hit_bound.mean()):6.3f}",
                flush=True,
            )

    # the same N, model and frames: the ratio is the PFT's cost per particle against the
    # plain bootstrap filter's
    ms_of = {(v, N): ms for v, N, _, ms, _ in rows}
    for N in [int(n) for n in args.n.split(",")]:
        if ("pft", N) in ms_of and ("generic", N) in ms_of:
            ratio = ms_of[("pft", N)] / ms_of[("generic", N)]
            print(f"# PFT / generic at N={N}: {ratio:.2f} (per particle, per frame)")

    if args.batch:
        bf = args.batch_frames or gt_all.shape[0] - d
        g = jnp.asarray(gt_all[: d + bf], jnp.float32)
        _, binit, bobs, bctx = inputs(model, g, d)
        print(f"# {args.batch} runs vmapped (run_batch), N={args.batch_n}, {bf} frames")
        for v in args.variants.split(","):
            cfg = TrackerConfig.defaults(v, n_particles=args.batch_n)
            keys = lambda s: jax.random.split(jax.random.key(s), args.batch)
            t0 = time.perf_counter()
            jax.block_until_ready(run_many(keys(0), model, binit, bobs, bctx, cfg, params))
            first = time.perf_counter() - t0
            best = float("inf")
            for r in range(args.repeats):
                t0 = time.perf_counter()
                out = jax.block_until_ready(run_many(keys(1 + r), model, binit, bobs, bctx, cfg, params))
                best = min(best, time.perf_counter() - t0)
            print(
                f"{v:8s} batch {args.batch}x{args.batch_n}: compile {first - best:.2f} s, {best:.2f} s/cell, "
                f"{1000 * best / bf:.2f} ms/frame, pred/acc {float(out.draws_per_accept.mean()):.2f}",
                flush=True,
            )

    # ratio to the NumPy reference step at small N (same inputs, a few frames)
    from tests.reference import tracker_ref

    jax.config.update("jax_enable_x64", False)
    N = args.ref_n
    for v in args.variants.split(","):
        cfg = TrackerConfig.defaults(v, n_particles=N)
        st = tracker.build(model, cfg, params).init(jax.random.key(2), init)
        o0, c0 = (jax.tree_util.tree_map(lambda a: a[0], t) for t in (obs, ctxs))
        s2, _ = step_one(st, o0, c0, model, cfg, params)
        jax.block_until_ready(s2)
        t0 = time.perf_counter()
        for _ in range(5):
            s2, _ = step_one(st, o0, c0, model, cfg, params)
        jax.block_until_ready(s2)
        t_jax = (time.perf_counter() - t0) / 5
        t0 = time.perf_counter()
        tracker_ref.step(st, o0, c0, model, cfg, params)
        t_ref = time.perf_counter() - t0
        print(
            f"# {v}: N={N} NumPy reference {1000 * t_ref:.1f} ms/frame, jax step {1000 * t_jax:.2f} ms/frame, "
            f"speed-up x{t_ref / t_jax:.0f}"
        )
    return rows


if __name__ == "__main__":
    main()
