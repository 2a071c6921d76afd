"""Where one PFT step's time goes, against the generic PF's step (float32, S1 with the
walking model of `bench_tracker.load_problem`, or the synthetic walker).

The state is the filter's after 20 frames of S1; each part of frame 21's step is then
compiled alone and timed (median of --repeats calls after a warm-up), the parts in the
order Algorithm 5.1 runs them:

- resample: the parents (multinomial, eq. 5.2's weights);
- match table: the proposal's per-frame N×F table of eq. 5.4 (``prepare``);
- first round: one draw per slot (match, eq. 5.6, eq. 5.7's test; timed with the
  resample and the table, which are then taken off);
- redraws: the rejection stages until every slot is accepted or the bound is spent
  (timed with everything before them, which is taken off);
- weigh: eq. 5.10 on the predictions (reconstruct, FK, project);
- whole step: `tracker.build(...).step`, one program (less than the sum: one dispatch,
  and XLA fuses across the parts).

    python benchmarks/bench_step_profile.py [--n 1000,10000,100000] [--repeats 20]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_tracker import _f32, inputs, load_problem  # noqa: E402

from aspace_jax import tracker  # noqa: E402
from aspace_jax.tracker import TrackerConfig, TrackerParams, proposals, rejection, resampling  # noqa: E402
from aspace_jax.tracker import filter as filter_mod  # noqa: E402

WARM = 20  # frames run before the profiled one


def timed(fn, *args, repeats: int) -> float:
    """Median ms of fn(*args) over ``repeats`` calls, after one (compiling) call."""
    jax.block_until_ready(fn(*args))
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        out.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(out))


def parts(model, config, params, state, obs, ctx, key, repeats: int) -> dict:
    """ms of each part of one PFT step (module docstring) and of the whole step."""
    N, b = int(config.n_particles), int(model.mean.shape[-1])
    prop = proposals.pft(model, params, int(config.b_filt))
    state = filter_mod.complete(state, prop)
    resample = resampling.RESAMPLERS[config.resampling]

    @jax.jit
    def f_resample(state, key):
        return resample(key, state.log_weights, N)

    @jax.jit
    def f_table(state, ctx):
        return prop.prepare(state, ctx)

    def first(state, ctx, key):
        parents = resample(key, state.log_weights, N)
        return filter_mod.first_round(key, parents, state, ctx, proposal=prop, b=b)

    @jax.jit
    def f_first(state, ctx, key):
        return first(state, ctx, key)[1:]

    @jax.jit
    def f_redraw(state, ctx, key):
        sample, slots, ok, total = first(state, ctx, key)
        cdf = resampling.cumulative(state.log_weights)
        return rejection.redraw_until_accepted(slots, ok, total, key, sample, cdf, config)

    @jax.jit
    def f_weigh(particles, aux, obs, ctx):
        return filter_mod.weigh(
            particles,
            aux,
            obs,
            ctx,
            log_likelihood=tracker.likelihood.eq_5_10(model.space),
            space=model.space,
            params=params,
            n_particles=N,
        )

    step = jax.jit(tracker.build(model, config, params).step)
    out = {
        "resample": timed(f_resample, state, key, repeats=repeats),
        "match table": timed(f_table, state, ctx, repeats=repeats),
    }
    # each timed program runs the parts before it too: the differences are the parts
    upto_first = timed(f_first, state, ctx, key, repeats=repeats)
    out["first round"] = max(upto_first - out["match table"] - out["resample"], 0.0)
    out["redraws"] = max(timed(f_redraw, state, ctx, key, repeats=repeats) - upto_first, 0.0)
    slots = f_redraw(state, ctx, key)[0]
    out["weigh"] = timed(f_weigh, slots[0], slots[1], obs, ctx, repeats=repeats)
    out["whole step"] = timed(step, state, obs, ctx, repeats=repeats)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", default="1000,10000,100000")
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    model, gt, source = load_problem()
    model = _f32(model)
    d = 10
    gt = jnp.asarray(gt[: d + WARM + 1], jnp.float32)
    _, init, obs, ctxs = inputs(model, gt, d)
    params = TrackerParams(*(jnp.asarray(p, jnp.float32) for p in TrackerParams.defaults()))
    frame = lambda t: jax.tree_util.tree_map(lambda a: a[t], (obs, ctxs))  # noqa: E731
    head = jax.tree_util.tree_map(lambda a: a[:WARM], (obs, ctxs))
    print(f"# source={source} F={model.mean.shape[0]} b={model.mean.shape[1]} float32, frame {WARM} after {WARM}")
    print("| N | part | ms | share of the step | generic step ms | PFT / generic |")
    print("|---|---|---|---|---|---|")
    for N in (int(n) for n in args.n.split(",")):
        rows = {}
        for variant in ("pft", "generic"):
            cfg = TrackerConfig.defaults(variant, n_particles=N)
            trk = tracker.build(model, cfg, params)
            state, _ = jax.jit(trk.run)(trk.init(jax.random.key(0), init), *head)
            ob, cx = frame(WARM)
            if variant == "pft":
                rows = parts(model, cfg, params, state, ob, cx, jax.random.key(1), args.repeats)
            else:
                generic = timed(jax.jit(trk.step), state, ob, cx, repeats=args.repeats)
        whole = rows["whole step"]
        rows["sum of the parts"] = sum(v for k, v in rows.items() if k != "whole step")
        for name, ms in rows.items():
            share = f"{100 * ms / whole:.0f} %"
            tail = f"{generic:.2f} | {whole / generic:.2f}" if name == "whole step" else " | "
            print(f"| {N} | {name} | {ms:.2f} | {share} | {tail} |", flush=True)


if __name__ == "__main__":
    main()
