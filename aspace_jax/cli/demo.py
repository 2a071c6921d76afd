"""``aspace-jax demo``: the main job on whatever data is found (real CMU data, else the
synthetic walker, and says which)."""

from __future__ import annotations

from pathlib import Path

from aspace_jax.cli._common import add_data_arg


def register(sub) -> None:
    p = sub.add_parser("demo", help="run the main pipeline on the data found (or synthetic data)")
    add_data_arg(p)
    p.add_argument("--out", default="results/demo", help="folder for the plots (default results/demo)")
    p.add_argument("--particles", type=int, default=500)
    p.add_argument("--runs", type=int, default=10)
    p.set_defaults(func=run)


def run(args) -> int:
    from aspace_jax.cli.aspace_cmd import aspace_report
    from aspace_jax.data import data_dir

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    root = data_dir(args.data, required=False)
    print(f"data: {root if root is not None else 'none found, using the synthetic walker'}")
    print("\n== 1. walking aSpace: explained variance and reconstruction error vs b (thesis fig. 6.4a) ==")
    aspace_report("walk", args.data, 12, synthetic_fallback=True, plot=str(out / "aspace_b.png"))
    return 0
