"""Scaling over CPU devices: Table 6.3's batch of runs, and one run's particles.

The runs (part "table") or the particles of one run (part "sweep") are split over the
devices by `aspace_jax.tracker.sharding`.

Part "table": Table 6.3's 16 cells (PFT and NPFT × lateral/frontal × all/3 joints ×
S1/S2) × 30 runs at N = 500, each cell one batched call as in the experiment; a first
pass compiles, then the seconds of --repeats passes (the minimum per cell) are summed.
Three set-ups run one after the other, each in a fresh process:

    1dev-1core   one device, pinned to one core (taskset)   the serial baseline
    1dev         one device, every core                     XLA's own threads only
    2dev         XLA_FLAGS=--xla_force_host_platform_device_count=2, runs split over both

Part "sweep": one run of the PFT on S1 for N = 1e3 … 1e6 in the same set-ups (with
the error's spread over --seeds seeds up to N = 1e5, to judge N = 1e6's error by).
With 2 devices the per-particle kernels, the N×F match table of eq. 5.4 and the
likelihood of eq. 5.10 (about two thirds of a frame), are split over the devices
(`sharding.split_rows`, inside a `jax.shard_map`). Each device gathers all the rows and
then runs resampling, the rejection redraws and the weighted mean on every particle,
so the normalisation and the cumulative weights see all N weights, with no partial
sums to combine. The split run equals the one-device run bit for bit when XLA's
kernels do not depend on the block size (the "same" column says whether it did). The
work after the gather is done on both devices, and the table is gathered every frame
(N × 153 floats), so the speed-up is bounded well below 2.
Letting GSPMD partition the unchanged filter (a sharding constraint on the particles)
is correct but slower: it turns the filter's cumulative sums (resampling, redraw
bookkeeping) into O(N²) windowed sums, 35× slower at N = 1e5. With those sums blocked
per device it was still slower than one device (106 vs 78 ms per frame at N = 1e5).

    python benchmarks/bench_scale.py [--part table,sweep] [--configs 1dev-1core,1dev,2dev]
        [--frames 0] [--runs 30] [--repeats 1] [--sweep-n 1000,10000,100000,1000000]
        [--sweep-frames 100] [--xla-flags=...] [--quick]

Speed-up is the time of a set-up over the 2-device time, measured in this invocation;
efficiency = speed-up over the serial baseline / 2 (devices).  "cores" is CPU seconds
over wall seconds, the cores a set-up kept busy: on a shared machine it stays below the
set-up's cores and the speed-ups mean little (the first line prints the load average).
Peak RSS is the worker process's maximum resident set (after its largest N for the
sweep).  Use --repeats for the minimum of several timed passes.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

CONFIGS = {  # name -> (devices, pinned to one core)
    "1dev-1core": (1, True),
    "1dev": (1, False),
    "2dev": (2, False),
}
FORCE = "--xla_force_host_platform_device_count"


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


# ----------------------------------------------------------------------------- workers


def _cpu_s() -> float:
    t = os.times()
    return t.user + t.system  # this process, every thread


def worker_table(args) -> dict:
    """16 cells × runs in this process: a first pass that compiles, then --repeats
    timed passes (wall and CPU seconds per cell, the minimum over passes) and every
    cell's mean error."""
    import jax

    from aspace_jax.experiments import common, config, table_6_3
    from aspace_jax.tracker import sharding

    sharding.set_devices(args.devices)
    cfg = config.load(REPO / "configs" / "table_6_3.toml")
    cfg = config.override(
        cfg,
        tracker={"variants": ["npft", "pft"], "particles": args.n},
        eval={"runs": args.runs, "timing_pass": False},
        data={"frames": args.frames},
    )
    model, _ = common.train_model(cfg)
    seqs = common.test_sequences(cfg)
    grid = table_6_3.cells(cfg, seqs)
    first, rows = [], []
    for joints, view, seq, variant in grid:
        row, _, tim = common.track_cell(cfg, model, seq, variant, view, joints)
        first.append(tim["seconds"])
        rows.append({k: row[k] for k in ("tracker", "joints", "view", "sequence", "mean_mm", "std_mm", "frames")})
    wall, cpu = [float("inf")] * len(grid), [float("inf")] * len(grid)
    for rep in range(args.repeats):
        for i, (joints, view, seq, variant) in enumerate(grid):
            c0 = _cpu_s()
            row, _, tim = common.track_cell(cfg, model, seq, variant, view, joints)
            cpu[i] = min(cpu[i], _cpu_s() - c0)
            wall[i] = min(wall[i], tim["seconds"])
            assert not tim["compiled"] and row["mean_mm"] == rows[i]["mean_mm"]  # cached and deterministic
        print(f"  [{args.config}] pass {rep + 1}: {sum(wall):.1f} s", file=sys.stderr, flush=True)
    return {
        "config": args.config,
        "devices": len(sharding.devices()),
        "cells": len(grid),
        "runs": args.runs,
        "particles": args.n,
        "steady_s": sum(wall),
        "cpu_s": sum(cpu),
        "cell_s": wall,
        "compile_s": sum(max(f - w, 0.0) for f, w in zip(first, wall)),
        "rows": rows,
        "peak_rss_mb": _peak_rss_mb(),
        "backend_devices": [str(d) for d in jax.devices()],
    }


def _split_parts(model, config, params):
    """The default proposal and likelihood with their per-particle kernels (match table,
    eq. 5.10) computed block-wise over the mesh axis `sharding.PARTICLES`."""
    from aspace_jax.tracker import likelihood, proposals, sharding

    base = likelihood.eq_5_10(model.space, bool(config.unlabeled))
    loglik = likelihood.Likelihood(
        on_joints=base.on_joints,
        on_particles=lambda x, o, c, p: sharding.split_rows(lambda xl: base.on_particles(xl, o, c, p), x),
    )
    base_prop = proposals.for_variant(config.variant, model, params, int(config.b_filt))

    def prepare(state, ctx):
        # the match row of a particle depends on it and the shared history only
        return sharding.split_rows(lambda pl: base_prop.prepare(state._replace(particles=pl), ctx), state.particles)

    if config.variant == "generic":  # no per-frame table
        return base_prop, loglik
    return base_prop._replace(prepare=prepare), loglik


def worker_sweep(args) -> dict:
    """One run per N on S1's first --sweep-frames frames: compile and run seconds, error,
    a digest of the estimates (to compare set-ups) and the peak RSS so far."""
    import hashlib

    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax.sharding import Mesh
    from jax.sharding import PartitionSpec as P

    from aspace_jax import tracker
    from aspace_jax.core import metrics as evaluate
    from aspace_jax.tracker import TrackerConfig, TrackerParams, sharding
    from benchmarks.bench_tracker import _f32, inputs, load_problem

    model, gt, source = load_problem()
    model = _f32(model)
    d = int(model.d)
    gt = np.asarray(gt)
    frames = args.sweep_frames or gt.shape[0] - d
    gt = jnp.asarray(gt[: d + frames], jnp.float32)
    _, init, obs, ctxs = inputs(model, gt, d)
    params = TrackerParams(*(jnp.asarray(p, jnp.float32) for p in TrackerParams.defaults()))
    devs = jax.devices()[: args.devices]
    mesh = Mesh(np.asarray(devs, dtype=object), (sharding.PARTICLES,)) if len(devs) > 1 else None

    @partial(jax.jit, static_argnames=("config",))
    def run_one(key, model, init, obs, ctxs, params, config):
        def one(key, model, init, obs, ctxs, params):
            if mesh is None:
                trk = tracker.build(model, config, params)
            else:
                prop, loglik = _split_parts(model, config, params)
                trk = tracker.build(model, config, params, proposal=prop, log_likelihood=loglik)
            return trk.run(trk.init(key, init), obs, ctxs)[1]

        if mesh is None:
            return one(key, model, init, obs, ctxs, params)
        # every input and output whole on every device; split_rows shares the work
        return jax.shard_map(one, mesh=mesh, in_specs=P(), out_specs=P(), check_vma=False)(
            key, model, init, obs, ctxs, params
        )

    rows = []
    for N in args.sweep_n:
        cfg = TrackerConfig.defaults(args.variant, n_particles=N)
        a = (jax.random.key(0), model, init, obs, ctxs, params)
        t0 = time.perf_counter()
        compiled = run_one.lower(*a, config=cfg).compile()
        comp = time.perf_counter() - t0
        best, cpu = float("inf"), float("inf")
        for _ in range(args.repeats):
            t0, c0 = time.perf_counter(), _cpu_s()
            out = jax.block_until_ready(compiled(*a))
            best, cpu = min(best, time.perf_counter() - t0), min(cpu, _cpu_s() - c0)
        est = np.asarray(out.estimate)
        err = float(jnp.mean(evaluate.joint_error_mm(out.joints, gt[d:])))
        # the spread of the error over seeds (untimed), to judge a larger N's error by
        errs = [err] + [
            float(jnp.mean(evaluate.joint_error_mm(compiled(jax.random.key(s), *a[1:]).joints, gt[d:])))
            for s in range(1, args.seeds if N <= args.seeds_up_to else 1)
        ]
        sd = float(np.std(errs, ddof=1)) if len(errs) > 1 else None
        rows.append(
            {
                "n": N,
                "compile_s": comp,
                "run_s": best,
                "cpu_s": cpu,
                "ms_per_frame": 1000 * best / frames,
                "err_mm": err,
                "err_seeds_mean": float(np.mean(errs)),
                "err_seeds_sd": sd,
                "seeds": len(errs),
                "digest": hashlib.sha1(est.tobytes()).hexdigest()[:12],
                "pred_per_acc": float(np.mean(np.asarray(out.draws_per_accept))),
                "peak_rss_mb": _peak_rss_mb(),
            }
        )
        print(f"  [{args.config}] N={N}: {best:.2f} s, {err:.2f} mm", file=sys.stderr, flush=True)
    return {
        "config": args.config,
        "devices": len(devs),
        "source": source,
        "frames": frames,
        "variant": args.variant,
        "rows": rows,
    }


# ----------------------------------------------------------------------------- driver


def _spawn(part: str, name: str, args) -> dict:
    devices, pinned = CONFIGS[name]
    env = dict(os.environ)
    flags = [f for f in (env.get("XLA_FLAGS", "") + " " + args.xla_flags).split() if not f.startswith(FORCE)]
    if devices > 1:
        flags.append(f"{FORCE}={devices}")
    env["XLA_FLAGS"] = " ".join(flags)
    env["JAX_PLATFORMS"] = "cpu"
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--worker",
        part,
        "--config",
        name,
        "--devices",
        str(devices),
        "--n",
        str(args.n),
        "--runs",
        str(args.runs),
        "--frames",
        str(args.frames),
        "--repeats",
        str(args.repeats),
        "--sweep-n",
        ",".join(map(str, args.sweep_n)),
        "--sweep-frames",
        str(args.sweep_frames),
        "--variant",
        args.variant,
        "--seeds",
        str(args.seeds),
        "--seeds-up-to",
        str(args.seeds_up_to),
    ]
    if pinned:
        core = min(os.sched_getaffinity(0))
        cmd = ["taskset", "-c", str(core)] + cmd
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, text=True)
    if r.returncode != 0:
        raise SystemExit(f"{part} worker {name} failed with status {r.returncode}")
    out = json.loads(r.stdout.strip().splitlines()[-1])
    out["wall_s"] = time.perf_counter() - t0
    return out


def _ratio(a, b):
    return a / b if b > 0 else float("nan")


def report_table(res: dict) -> list[str]:
    """Lines: per set-up seconds, speed-ups against 2dev, the checks, equal errors."""
    lines = [
        f"# Table 6.3 batch: {next(iter(res.values()))['cells']} cells x {next(iter(res.values()))['runs']} runs, "
        f"N={next(iter(res.values()))['particles']}, seconds after compilation (min over passes); cores = cpu_s / "
        f"steady_s, the cores kept busy (< the set-up's cores when the machine is shared)",
        f"{'set-up':11s} {'devices':>7s} {'steady_s':>9s} {'cpu_s':>8s} {'cores':>5s} {'compile_s':>9s} "
        f"{'peak_MB':>8s} {'x vs 2dev':>9s}",
    ]
    two = res.get("2dev")
    for name, r in res.items():
        x = _ratio(r["steady_s"], two["steady_s"]) if two else float("nan")
        lines.append(
            f"{name:11s} {r['devices']:7d} {r['steady_s']:9.2f} {r['cpu_s']:8.2f} "
            f"{_ratio(r['cpu_s'], r['steady_s']):5.2f} {r['compile_s']:9.2f} {r['peak_rss_mb']:8.0f} {x:9.2f}"
        )
    if two:
        for name, want in (("1dev-1core", 1.6), ("1dev", 1.0)):
            if name in res:
                x = _ratio(res[name]["steady_s"], two["steady_s"])
                verdict = "ok" if x >= want else "NOT MET"
                lines.append(
                    f"# speed-up 2dev over {name}: {x:.2f}x (want >= {want}): {verdict}"
                    + (f"; efficiency {x / 2:.2f}" if name == "1dev-1core" else "")
                )
    names = list(res)
    base = res[names[0]]["rows"]
    for name in names[1:]:
        other = res[name]["rows"]
        if all(a["mean_mm"] == b["mean_mm"] for a, b in zip(base, other)):
            lines.append(f"# mean errors {name} vs {names[0]}: identical")
            continue
        # the largest difference, beside the standard error of that cell's mean over its runs
        d, a = max(((abs(a["mean_mm"] - b["mean_mm"]), a) for a, b in zip(base, other)), key=lambda t: t[0])
        se = a["std_mm"] / max(res[name]["runs"], 1) ** 0.5
        lines.append(
            f"# mean errors {name} vs {names[0]}: max |diff| {d:.3f} mm in {a['tracker']} {a['joints']} "
            f"{a['view']} {a['sequence']} (standard error of its mean over the runs {se:.3f} mm)"
        )
    return lines


def report_sweep(res: dict) -> list[str]:
    first = next(iter(res.values()))
    lines = [
        f"# sweep: one {first['variant'].upper()} run on {first['source']}, {first['frames']} frames, float32; "
        f"2dev splits the match table and likelihood over the particles",
        f"{'set-up':11s} {'N':>8s} {'compile_s':>9s} {'ms/frame':>9s} {'cores':>5s} {'err_mm':>7s} "
        f"{'pred/acc':>8s} {'peak_MB':>8s} {'x vs 2dev':>9s} {'same':>5s}",
    ]
    ref = {r["n"]: r for r in res["2dev"]["rows"]} if "2dev" in res else {}
    # "same": estimates equal bit for bit to the unpinned one-device run (XLA's CPU
    # kernels may round differently with another number of threads, so not the pinned one)
    base = {r["n"]: r for r in res.get("1dev", first)["rows"]}
    for name, out in res.items():
        for r in out["rows"]:
            t = ref.get(r["n"])
            x = _ratio(r["run_s"], t["run_s"]) if t else float("nan")
            same = "yes" if r["digest"] == base[r["n"]]["digest"] else "no"
            lines.append(
                f"{name:11s} {r['n']:8d} {r['compile_s']:9.2f} {r['ms_per_frame']:9.1f} "
                f"{_ratio(r['cpu_s'], r['run_s']):5.2f} {r['err_mm']:7.2f} {r['pred_per_acc']:8.2f} "
                f"{r['peak_rss_mb']:8.0f} {x:9.2f} {same:>5s}"
            )
    if ref and "1dev-1core" in res:
        for r in res["1dev-1core"]["rows"]:
            x = _ratio(r["run_s"], ref[r["n"]]["run_s"])
            lines.append(f"# N={r['n']}: speed-up 2dev over 1dev-1core {x:.2f}x, efficiency {x / 2:.2f}")
    for name, out in res.items():
        by = {r["n"]: r for r in out["rows"]}
        if 10**6 in by and 10**5 in by:
            a, b = by[10**6], by[10**5]
            # "no worse": within two standard deviations of N=1e5's error over seeds (at
            # these N the error has converged; what is left is seed noise)
            sd = b["err_seeds_sd"]
            if sd is None:
                verdict, spread = "one seed: no spread to judge by, use --seeds 3", ""
            else:
                verdict = "no worse" if a["err_mm"] <= b["err_seeds_mean"] + 2 * sd else "WORSE"
                spread = f" ± {sd:.3f}"
            lines.append(
                f"# {name}: N=1e6 error {a['err_mm']:.3f} mm vs N=1e5 {b['err_seeds_mean']:.3f}{spread} mm "
                f"over {b['seeds']} seed(s) ({verdict}), peak RSS {a['peak_rss_mb']:.0f} MB"
            )
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", default="table,sweep", help="comma list of table, sweep")
    ap.add_argument("--configs", default=",".join(CONFIGS), help=f"comma list of {', '.join(CONFIGS)}")
    ap.add_argument("--n", type=int, default=500, help="particles of the table cells")
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--frames", type=int, default=0, help="first frames of each test sequence (0: all)")
    ap.add_argument("--repeats", type=int, default=1, help="timed passes (the minimum is kept)")
    ap.add_argument("--sweep-n", default="1000,10000,100000,1000000")
    ap.add_argument("--sweep-frames", type=int, default=100, help="frames of the sweep's run (0: the whole S1)")
    ap.add_argument("--variant", default="pft", help="the sweep's tracker")
    ap.add_argument("--seeds", type=int, default=3, help="seeds of the sweep's error spread (untimed runs)")
    ap.add_argument("--seeds-up-to", type=int, default=100_000, help="largest N run with every seed")
    ap.add_argument(
        "--xla-flags",
        default="",
        help="more XLA_FLAGS for every set-up, e.g. --xla-flags=--xla_cpu_experimental_ynn_fusion_type= "
        "(float32 results then do not depend on the device count)",
    )
    ap.add_argument(
        "--quick", action="store_true", help="a short check: 60 frames per cell, sweep N = 1e3…1e5 over 30 frames"
    )
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--config", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--devices", type=int, default=1, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    args.sweep_n = [int(float(n)) for n in str(args.sweep_n).split(",") if n]
    if args.quick:
        args.frames = args.frames or 60
        args.sweep_n = [n for n in args.sweep_n if n <= 100_000]
        args.sweep_frames = 30

    if args.worker:
        out = (worker_table if args.worker == "table" else worker_sweep)(args)
        print(json.dumps(out))
        return out

    configs = [c for c in args.configs.split(",") if c]
    for c in configs:
        if c not in CONFIGS:
            raise SystemExit(f"--configs: unknown set-up {c!r} (expected {', '.join(CONFIGS)})")
    if "1dev-1core" in configs and shutil.which("taskset") is None:
        print("# taskset not found: the pinned set-up is left out")
        configs.remove("1dev-1core")
    print(
        f"# cores available {len(os.sched_getaffinity(0))}, load average {os.getloadavg()[0]:.2f}, "
        f"python {sys.version.split()[0]}"
    )
    results = {}
    for part in [p for p in args.part.split(",") if p]:
        res = {}
        for name in configs:
            res[name] = _spawn(part, name, args)
            print(f"# {part} {name}: done in {res[name]['wall_s']:.0f} s", flush=True)
        lines = report_table(res) if part == "table" else report_sweep(res)
        print("\n".join(lines), flush=True)
        results[part] = res
    return results


if __name__ == "__main__":
    main()
