"""``aspace-jax report``: run every experiment config and assemble the report.

For each config of ``configs/`` (all but the data catalogue ``cmu.toml``) the experiment
runs into ``<out>/<name>/`` (``<out>/quick/<name>/`` with ``--quick``); then
``<out>/REPORT.md`` (or ``<out>/quick/REPORT.md``) collects every ``table.md`` with the
command that regenerates it.  For full runs the section of the top-level ``REPORT.md``
between the two markers below is replaced by the same content (figure paths relative to
that file); the hand-written discussion around it stays as it is.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from aspace_jax.data import atomic_write

BEGIN = "<!-- BEGIN GENERATED: aspace-jax report -->"
END = "<!-- END GENERATED -->"

#: the report's order (configs not listed follow, alphabetically)
ORDER = ("sync_4_11", "table_6_1_2", "fig_6_4", "fig_6_5", "table_6_3", "fig_6_6_7", "learnt_vs_thesis", "loso")
TITLES = {
    "sync_4_11": "Synchronisation of the training set (§4.3, fig. 4.11, §6.1)",
    "table_6_1_2": "Gait identification (§6.2, Tables 6.1 and 6.2)",
    "fig_6_4": "Choosing b (§6.3.3, fig. 6.4)",
    "fig_6_5": "Error, time and acceptance vs N (§6.3.4, fig. 6.5)",
    "table_6_3": "Tracking error, PFT vs NPFT vs generic PF (§6.3.4, Table 6.3)",
    "fig_6_6_7": "Error per frame (§6.3.4, figs. 6.6 and 6.7)",
    "learnt_vs_thesis": "Learnt vs thesis-tuned tracker parameters (differentiable tracking)",
    "loso": "Leave-one-subject-out: people the model has never seen",
}
_IMG = re.compile(r"!\[([^\]]*)\]\(([^)/]+)\)")


def config_files(cfg_dir) -> list:
    """The experiment configs of a folder, in report order."""
    files = {p.stem: p for p in Path(cfg_dir).glob("*.toml") if p.name != "cmu.toml"}
    return [files[n] for n in ORDER if n in files] + [files[n] for n in sorted(files) if n not in ORDER]


def _section(name: str, cfg_path: Path, table_md: str, img_prefix: str, quick: bool) -> str:
    body = _IMG.sub(lambda m: f"![{m.group(1)}]({img_prefix}/{m.group(2)})", table_md.strip())
    cmd = f"aspace-jax experiment configs/{cfg_path.name}" + (" --quick" if quick else "")
    return f"### {TITLES.get(name, name)}\n\nRegenerate: `{cmd}`\n\n{body}\n"


def build(cfg_dir, out_root, quick: bool = False, only=None, reuse: bool = False, report_md=None,
          data=None, progress=None, run: bool = True) -> list:
    """Run the configs and write the report(s).  only: names to (re)run (others reused
    when present); reuse: skip configs whose results.json exists; run=False: only
    assemble what is there.  -> written paths."""
    from aspace_jax.experiments import config, runner

    out_root = Path(out_root)
    base = out_root / "quick" if quick else out_root
    sections, written = [], []
    for path in config_files(cfg_dir):
        cfg = config.load(path)
        name = cfg.experiment.name
        runner.module_for(cfg.experiment.kind, f"configs/{path.name}")  # fails loudly on a kind without a module
        out = base / name
        have = (out / "results.json").is_file() and (out / "table.md").is_file()
        want = run and (name in only if only is not None else not (reuse and have))
        if want:
            runner.run_experiment(cfg, out, quick=quick, progress=progress, data=data)
            written.append(out)
        elif not have:
            sections.append((name, path, f"No results yet in `{out.as_posix()}`: run the command above."))
            continue
        sections.append((name, path, (out / "table.md").read_text()))
    label = ("Quick runs (reduced N, runs and frames; CI-sized, not the thesis's settings)." if quick
             else "Full runs with the settings of each config.")

    def assemble(prefix_of):
        parts = [label, ""] + [_section(n, p, t, prefix_of(n), quick) for n, p, t in sections]
        return "\n".join(parts)

    local = base / "REPORT.md"
    local.parent.mkdir(parents=True, exist_ok=True)
    doc = "# aspace_jax: thesis experiments\n\n" + assemble(lambda n: n) + "\n"
    atomic_write(local, lambda fh: fh.write(doc), binary=False)
    written.append(local)
    if report_md is not None:
        report_md = Path(report_md)
        rel = Path(os.path.relpath(base.resolve(), report_md.resolve().parent))
        text = report_md.read_text() if report_md.is_file() else f"# Report\n\n{BEGIN}\n{END}\n"
        if BEGIN not in text or END not in text:
            raise ValueError(f"{report_md}: missing the markers {BEGIN!r} and {END!r} around the generated section")
        head, rest = text.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        gen = assemble(lambda n: (rel / n).as_posix())
        atomic_write(report_md, lambda fh: fh.write(f"{head}{BEGIN}\n{gen}\n{END}{tail}"), binary=False)
        written.append(report_md)
    return written
