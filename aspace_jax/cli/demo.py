"""``aspace-jax demo``: the main job on whatever data is found (real CMU data, else the
synthetic walker, and says which): the walking aSpace, a walking model, and tracking of
a held-out walk from three joints (head, left wrist, left heel) seen from the front.

Its files (model, plots) are written into a temporary folder beside ``--out`` and moved
there when the demo ends (`files.atomic_folder`), like an experiment's: a demo that fails
(bad data, an interrupt) leaves no folder, empty or half-filled."""

from __future__ import annotations

from pathlib import Path

from aspace_jax.cli import aspace_cmd, train
from aspace_jax.cli._common import add_shared_args, particle_warning, print_json, table, warn
from aspace_jax.core import body
from aspace_jax.core.files import atomic_folder
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.evaluation.sequence_report import track_report
from aspace_jax.plots import animation, html_viewer
from aspace_jax.plots import figures as plots
from aspace_jax.prior.training import aspace_report, train_report


def register(sub) -> None:
    p = sub.add_parser("demo", help="train a walking model and track a held-out walk from 3 joints (frontal view)")
    p.add_argument("--particles", type=int, default=500)
    p.add_argument("--runs", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    add_shared_args(
        p,
        out=(
            "results/demo",
            "folder for the model and plots (default results/demo); one that holds files is refused unless --force",
        ),
    )
    p.set_defaults(func=run)


def run(args) -> int:

    if args.particles < 1 or args.runs < 1:  # checked before minutes of training and plotting
        raise ValueError(f"--particles and --runs must be positive, got {args.particles} and {args.runs}")
    if (msg := particle_warning(args.particles)) is not None:
        warn(args, msg)
    out = Path(args.out)
    root = datasets.data_dir(args.data, required=False)  # a bad --data / ASPACE_DATA: before any folder
    with atomic_folder(out) as work:
        summary = _demo(args, out, work, root)
    print(f"\nplots and model written under {out}/")
    if args.json:
        print_json(summary)
    return 0


def _demo(args, out: Path, work: Path, root) -> dict:
    """The demo's three steps, its files written into ``work`` (moved to ``out`` when it
    ends; the paths printed are those in ``out``).  -> the --json summary."""

    real = root is not None
    if real:
        print(f"data: {root} (CMU motion capture)")
    else:
        print(
            "data: none found, using the synthetic walker. For the real CMU walks, point at a folder holding "
            "cmu/<subject>/<trial>.amc with --data DIR or the ASPACE_DATA environment variable "
            "(default: ../shared/data beside the repository)."
        )
    tab = aspace_step(args, out, work)
    model, summary = model_step(args, out, work, real)
    results = tracking_step(args, work, model, real)
    return {
        "data": "cmu" if real else "synthetic",
        "aspace": {"b": tab["b"], "explained": tab["explained"], "error_mm": tab["error_mm"]},
        "model": summary,
        "tracking": results,
    }


def aspace_step(args, out: Path, work: Path) -> dict:
    """Step 1: the walking aSpace's explained variance and reconstruction error against
    b (thesis fig. 6.4a), its plot in ``work``.  -> `aspace_report`'s table."""
    print("\n== 1. walking aSpace: explained variance and reconstruction error vs b (thesis fig. 6.4a) ==")
    tab = aspace_report("walk", args.data, 12, synthetic_fallback=True, plot=str(work / "aspace_b.png"))
    print(aspace_cmd.report_text(tab))
    print(f"plot: {out / 'aspace_b.png'}")
    return tab


def model_step(args, out: Path, work: Path, real: bool) -> tuple:
    """Step 2: a walking action model (thesis §4.4), b = 5, d = 10, on the CMU walks
    (``real``) or the synthetic walker; its file and plot in ``work``.  -> (ActionModel,
    `train_report`'s summary with the paths they end up at in ``out``)."""
    print("\n== 2. walking action model (thesis §4.4) ==")
    model, summary = train_report(
        "walk",
        args.data,
        b=5,
        d=10,
        output=str(work / "walk_model.npz"),
        plot=str(work / "walk_model.png"),
        synthetic=not real,
    )
    summary.update(output=str(out / "walk_model.npz"), plot=str(out / "walk_model.png"))  # where they end up
    print(train.report_text(summary))
    print(f"plot: {summary['plot']}")
    return model, summary


def tracking_step(args, work: Path, model, real: bool) -> dict:
    """Step 3: the held-out walk (S1, or the synthetic one) tracked by the PFT and the
    NPFT from head, left wrist and left heel in the frontal view, a plot of each in
    ``work``; the table beside the thesis's numbers (real data only).  -> {variant:
    `track_report`'s dict}."""
    seq = datasets.test_sequence("S1" if real else "synthetic", args.data)
    print(
        f"\n== 3. tracking the held-out sequence {seq.name} ({seq.trial}, {seq.cycles} cycles, "
        f"{len(seq.joints)} frames) from head, left wrist and left heel, frontal view =="
    )
    rows, results, full_pft = [], {}, None
    for variant in ("pft", "npft"):
        res, full = track_report(model, seq, "frontal", "3", variant, args.particles, args.runs, args.seed)
        results[variant] = res
        full_pft = full if variant == "pft" else full_pft
        keys = ("mean_mm", "max_mm", "min_mm", "std_mm", "estimate_std_mm", "draws_per_accept", "ms_per_frame")
        rows.append([variant.upper()] + [res[k] for k in keys])
        plots.tracking_figure(
            full,
            seq.joints,
            work / f"track_{variant}.png",
            title=f"{seq.name}: {variant.upper()}, frontal view, 3 joints, N={args.particles}",
        )
    # the PFT's first run as an animation over the truth and the three joints it saw
    animation.animate_tracked(
        work / "track_pft.gif", full_pft, seq.joints, seq.fps, body.JOINT_SETS["3"], title=f"{seq.name}, PFT"
    )
    # and as a page to turn around in a browser, with the truth
    html_viewer.write_html(
        work / "track_pft.html",
        full_pft.joints[0],
        seq.fps,
        truth=seq.joints[full_pft.frames],
        title=f"{seq.name}, PFT",
    )
    head = ["tracker", "mean mm", "max mm", "min mm", "std mm", "std estimate mm", "predictions/accepted"]
    print(table(rows, head + [f"ms/frame ({args.runs} runs)"]))
    if real:
        print("thesis Table 6.3 (frontal, 3 joints, S1): PFT 24.42 mm, NPFT 77.08 mm")
    else:
        print("these are synthetic-walker results: not comparable with the thesis's Table 6.3 (CMU/HumanEva data)")
    return results
