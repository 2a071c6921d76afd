"""``aspace-jax experiment CONFIG`` runs one thesis experiment from its TOML file;
``aspace-jax report`` runs them all and writes the report (thesis ch. 6)."""

from __future__ import annotations

import sys
from pathlib import Path

from aspace_jax.cli._common import add_shared_args, check_output, print_json, step_progress
from aspace_jax.cli._devices import add_device_args, apply_device_args
from aspace_jax.core.files import REPO_ROOT
from aspace_jax.experiments import config, report, runner


def register(sub) -> None:
    p = sub.add_parser("experiment", help="run one thesis experiment from its config (configs/*.toml)")
    p.add_argument("config", help="experiment config (TOML), e.g. configs/table_6_3.toml")
    p.add_argument("--quick", action="store_true", help="apply the config's [quick] table (reduced N, runs, frames)")
    add_shared_args(
        p,
        out=(
            None,
            "output folder (default results/<name>, results/quick/<name> with --quick); "
            "one that holds files is refused unless --force",
        ),
    )
    add_device_args(p)
    p.set_defaults(func=run)

    r = sub.add_parser(
        "report", help="run every experiment config and write the report with thesis numbers beside ours"
    )
    r.add_argument("--quick", action="store_true", help="quick configs, into <out>/quick/")
    r.add_argument("--only", default=None, help="comma list of experiment names to (re)run")
    r.add_argument("--reuse", action="store_true", help="reuse results already in the out folder instead of re-running")
    r.add_argument("--no-run", action="store_true", help="run nothing: assemble the report from the results present")
    r.add_argument("--configs", default=None, help="folder of the configs (default: the repository's configs/)")
    r.add_argument(
        "--report",
        default=None,
        metavar="MD",
        help="also rewrite the generated section (between its markers) of this Markdown file, e.g. "
        "REPORT.md (default: none; <out>/REPORT.md is always written)",
    )
    add_shared_args(
        r,
        json_out=False,
        out=("results", "results folder (default results): <out>/<name>/ per experiment and <out>/REPORT.md"),
    )
    # --out is the root of every experiment's folder: run_report checks each one it writes
    r.set_defaults(func=run_report, out_root=True)


def default_out(name: str, quick: bool, root="results") -> Path:
    """results/<name> (full) or results/quick/<name> (quick)."""
    return Path(root) / ("quick" if quick else "") / name


def run(args) -> int:

    writer = apply_device_args(args)  # before any JAX work: devices and processes
    cfg = config.load(args.config)
    name = cfg.experiment.name
    out = Path(args.out) if args.out else default_out(name, args.quick)
    check_output(out, folder=True, option="--out", force=args.force)
    print(
        f"experiment {name} ({cfg.experiment.kind}) from {args.config}{' [quick]' if args.quick else ''} -> {out}",
        file=sys.stderr,
        flush=True,
    )
    with step_progress(name) as bars:  # in a log: a line per step, and one every few seconds of a long step
        res = runner.run_experiment(cfg, out, quick=args.quick, progress=bars, data=args.data, source=args.config)
    if not writer:  # several processes: process 0 alone writes and prints
        return 0
    if args.json:
        print_json(res)
    else:
        print((out / "table.md").read_text())
        print(f"wrote {out}/results.json, timing.json, table.md and figures")
    return 0


def run_report(args) -> int:

    cfg_dir = Path(args.configs) if args.configs else REPO_ROOT / "configs"
    only = [s.strip() for s in args.only.split(",") if s.strip()] if args.only else None
    items = report.plan(cfg_dir, args.out, quick=args.quick, only=only, reuse=args.reuse, run=not args.no_run)
    for it in items:  # every folder a run would overwrite, before the first run
        if it.run:
            check_output(
                it.out,
                folder=True,
                option="--out",
                force=args.force,
                hint=" (or --reuse to keep the results there)" if only is None and not args.reuse else "",
            )
    check_output(report.local_report(args.out, args.quick), option="--out", force=args.force)
    if args.report:
        check_output(args.report, option="--report", force=True)  # rewritten in place: asked for by name
    runs = [it.cfg.experiment.name for it in items if it.run]
    kept = sum(not it.run and it.have for it in items)
    print(
        f"report: {len(items)} experiment configs from {cfg_dir}{' [quick]' if args.quick else ''} -> {args.out}; "
        f"running {len(runs)} ({', '.join(runs) or 'none'}), reusing the results of {kept}, "
        f"{len(items) - len(runs) - kept} without results"
        + (f"; rewriting the generated section of {args.report}" if args.report else ""),
        file=sys.stderr,
        flush=True,
    )
    say = lambda s: print(f"report: {s}", file=sys.stderr, flush=True)  # noqa: E731
    with step_progress() as bars:
        written = report.build(
            cfg_dir,
            Path(args.out),
            quick=args.quick,
            only=only,
            reuse=args.reuse,
            report_md=args.report,
            data=args.data,
            progress=bars,
            run=not args.no_run,
            say=say,
        )
    for p in written:
        print(f"wrote {p}")
    return 0
