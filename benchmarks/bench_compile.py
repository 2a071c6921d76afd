"""How large the tracker's compiled program is and how long XLA takes to compile it: the
batch of runs `tracker.track_sequence` runs (`batch.default_batch`), lowered and
compiled for the PFT at its default redraw stages, the PFT with one stage, and the NPFT.
A synthetic walking model (three subjects, b = 5), frontal camera, all joints, k = 1.5
(frequent redraws), 110 tracked frames, 3 runs, float64.

    python benchmarks/bench_compile.py [--particles 200,500]

Prints the StableHLO size (lines), the optimised program's fusions, and the wall and
CPU seconds of the compilation (XLA's compiler runs on several threads, so CPU seconds
are the steadier measure on a busy machine).  Nothing is cached: every program is
compiled from scratch.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

jax.config.update("jax_enable_x64", True)

from aspace_jax import tracker  # noqa: E402
from aspace_jax.datasets import synthetic  # noqa: E402
from aspace_jax.prior import from_motions  # noqa: E402
from aspace_jax.tracker import TrackerConfig, batch, rejection, sequence  # noqa: E402


def measure(model, gt, cfg, params) -> dict:
    """Lower and compile default_batch for cfg -> sizes and seconds."""
    p = sequence.protocol(jax.random.key(0), model, gt, "frontal", None, cfg, params, 3)
    t0 = time.perf_counter()
    low = batch.default_batch.lower(
        p.keys, model, params, p.initial_postures, p.observations, p.contexts, cfg, False, None
    )
    t1, c1 = time.perf_counter(), time.process_time()
    compiled = low.compile()
    t2, c2 = time.perf_counter(), time.process_time()
    return {
        "lines": low.as_text().count("\n"),
        "fusions": compiled.as_text().count(" fusion("),
        "lower_s": t1 - t0,
        "compile_s": t2 - t1,
        "compile_cpu_s": c2 - c1,
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", default="200,500")
    args = ap.parse_args(argv)
    motions = synthetic.walker(seed=0, n_subjects=3, n_cycles=3, trials_per_subject=2)
    model, _ = from_motions.learn_from_motions(motions[0::2], b=5, d=10)
    gt = motions[1].joints[:120]
    params = tracker.TrackerParams.defaults(k=1.5)
    print("| N | program | redraw budgets | StableHLO lines | fusions | lower s | compile s | compile CPU s |")
    print("|---|---|---|---|---|---|---|---|")
    for n in (int(x) for x in args.particles.split(",")):
        for name, cfg in (
            ("PFT", TrackerConfig.defaults("pft", n_particles=n)),
            ("PFT, one stage", TrackerConfig.defaults("pft", n_particles=n, round_stages=1)),
            ("NPFT", TrackerConfig.defaults("npft", n_particles=n)),
        ):
            m = measure(model, gt, cfg, params)
            budgets = rejection.redraw_budgets(cfg) if cfg.variant == "pft" else "-"
            print(
                f"| {n} | {name} | {budgets} | {m['lines']} | {m['fusions']} | {m['lower_s']:.2f} | "
                f"{m['compile_s']:.2f} | {m['compile_cpu_s']:.2f} |"
            )


if __name__ == "__main__":
    main()
