"""``aspace-jax experiment CONFIG`` runs one thesis experiment from its TOML file;
``aspace-jax report`` runs them all and writes the report (thesis ch. 6)."""

from __future__ import annotations

import sys
from pathlib import Path

from aspace_jax.cli._common import add_shared_args, print_json


def register(sub) -> None:
    p = sub.add_parser("experiment", help="run one thesis experiment from its config (configs/*.toml)")
    p.add_argument("config", help="experiment config (TOML), e.g. configs/table_6_3.toml")
    p.add_argument("--quick", action="store_true", help="apply the config's [quick] table (reduced N, runs, frames)")
    add_shared_args(p, out=(None, "output folder (default results/<name>, results/quick/<name> with --quick)"))
    p.set_defaults(func=run)

    r = sub.add_parser("report", help="run every experiment config and write the report with thesis numbers beside ours")
    r.add_argument("--quick", action="store_true", help="quick configs, into <out>/quick/ (REPORT.md is not touched)")
    r.add_argument("--only", default=None, help="comma list of experiment names to (re)run")
    r.add_argument("--reuse", action="store_true", help="reuse results already in the out folder instead of re-running")
    r.add_argument("--no-run", action="store_true", help="run nothing: assemble the report from the results present")
    r.add_argument("--configs", default=None, help="folder of the configs (default: the repository's configs/)")
    r.add_argument("--report", default=None,
                   help="Markdown file whose generated section is rewritten (default REPORT.md of the repository "
                        "for full runs; none for --quick)")
    add_shared_args(r, json_out=False, out=("results", "results folder (default results)"))
    r.set_defaults(func=run_report)


def default_out(name: str, quick: bool, root="results") -> Path:
    """results/<name> (full) or results/quick/<name> (quick)."""
    return Path(root) / ("quick" if quick else "") / name


def run(args) -> int:
    from aspace_jax.experiments import config, runner
    from aspace_jax.experiments.common import Progress

    cfg = config.load(args.config)
    name = cfg.experiment.name
    out = Path(args.out) if args.out else default_out(name, args.quick)
    if not args.json:
        print(f"experiment {name} ({cfg.experiment.kind}){' [quick]' if args.quick else ''} -> {out}",
              file=sys.stderr)
    res = runner.run_experiment(cfg, out, quick=args.quick, progress=Progress, data=args.data)
    if args.json:
        print_json(res)
    else:
        print((out / "table.md").read_text())
        print(f"wrote {out}/results.json, timing.json, table.md and figures")
    return 0


def run_report(args) -> int:
    from aspace_jax.data import REPO_ROOT
    from aspace_jax.experiments import report
    from aspace_jax.experiments.common import Progress

    cfg_dir = Path(args.configs) if args.configs else REPO_ROOT / "configs"
    only = [s.strip() for s in args.only.split(",")] if args.only else None
    target = args.report
    if target is None and not args.quick:
        target = REPO_ROOT / "REPORT.md"
    written = report.build(cfg_dir, Path(args.out), quick=args.quick, only=only, reuse=args.reuse,
                           report_md=target, data=args.data, progress=Progress,
                           run=not args.no_run)
    for p in written:
        print(f"wrote {p}")
    return 0
