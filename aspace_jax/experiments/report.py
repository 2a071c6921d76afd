"""``aspace-jax report``: run every experiment config and assemble the report.

For each config of ``configs/`` (all but the data catalogue ``cmu.toml``) the experiment
runs into ``<out>/<name>/`` (``<out>/quick/<name>/`` with ``--quick``); then
``<out>/REPORT.md`` (or ``<out>/quick/REPORT.md``) collects every ``table.md`` with the
command that regenerates it.  Only when asked (``report_md``, the command's ``--report
FILE``) the section of that Markdown file between the two markers below is replaced by
the same content (figure paths relative to that file); the hand-written discussion
around it stays as it is.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import NamedTuple

from aspace_jax.core.files import atomic_write
from aspace_jax.experiments import config, runner

BEGIN = "<!-- BEGIN GENERATED: aspace-jax report -->"
END = "<!-- END GENERATED -->"

#: the report's order (configs not listed follow, alphabetically)
ORDER = (
    "sync_4_11",
    "table_6_1_2",
    "fig_6_4",
    "fig_6_5",
    "table_6_3",
    "table_6_3_t42",
    "fig_6_6_7",
    "learnt_vs_thesis",
    "loso",
    "loso_nested",
    "loso_fit",
    "loso_lab",
    "keypoints",
    "keypoints_loso",
    "actions",
)
TITLES = {
    "sync_4_11": "Synchronisation of the training set (§4.3, fig. 4.11, §6.1)",
    "table_6_1_2": "Gait identification (§6.2, Tables 6.1 and 6.2)",
    "fig_6_4": "Choosing b (§6.3.3, fig. 6.4)",
    "fig_6_5": "Error, time and acceptance vs N (§6.3.4, fig. 6.5)",
    "table_6_3": "Tracking error, PFT vs NPFT vs generic PF (§6.3.4, Table 6.3)",
    "table_6_3_t42": "Table 6.3 with the thesis's own training set (the Table 4.2 trials present)",
    "fig_6_6_7": "Error per frame (§6.3.4, figs. 6.6 and 6.7)",
    "learnt_vs_thesis": "Learnt vs thesis-tuned tracker parameters (differentiable tracking)",
    "loso": "Leave-one-subject-out: people the model has never seen",
    "loso_nested": "Leave-one-subject-out with the settings chosen by nested leave-one-subject-out",
    "loso_fit": "Leave-one-subject-out with tracker parameters learnt on the training subjects",
    "loso_lab": "Leave-one-subject-out with two gait-lab people (marker joint centres) added",
    "keypoints": "Tracking from 2D keypoint files in the world, no ground truth given",
    "keypoints_loso": "Keypoint tracking and gait parameters of people never trained on",
    "keypoints_loso_model_proportions": "Keypoint tracking of people never trained on, the model's limb proportions",
    "keypoints_loso_person": "Keypoint tracking of people never trained on, with their posture offset estimated",
    "keypoints_loso_slow": "Keypoint tracking of slow walks of people never trained on",
    "keypoints_loso_no_image_fit": "Keypoint tracking of people never trained on, the track alone (no image fit)",
    "actions": 'Several actions: walk and run in one aSpace, recognition, pace, "not my action"',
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


class Planned(NamedTuple):
    """One config of a report: its file, typed config, out folder, whether it runs and
    whether its folder already holds results (results.json and table.md)."""

    path: Path
    cfg: object
    out: Path
    run: bool
    have: bool


def plan(cfg_dir, out_root, quick: bool = False, only=None, reuse: bool = False, run: bool = True) -> list:
    """What `build` will do, without doing it: every config of ``cfg_dir`` loaded and
    checked (ValueError naming the file and key), in report order.  only: names to
    (re)run (ValueError for a name without a config); reuse: configs whose folder holds
    results do not run; run=False: none runs.  -> list of `Planned`."""

    base = Path(out_root) / "quick" if quick else Path(out_root)
    paths = config_files(cfg_dir)
    if not paths:
        raise ValueError(f"{cfg_dir}: no experiment configs (*.toml) found")
    items = []
    for path in paths:
        cfg = config.load(path)
        runner.module_for(cfg.experiment.kind, str(path))  # fails loudly on a kind without a module
        out = base / cfg.experiment.name
        have = (out / "results.json").is_file() and (out / "table.md").is_file()
        want = run and (cfg.experiment.name in only if only is not None else not (reuse and have))
        items.append(Planned(path, cfg, out, want, have))
    if only is not None:
        names = [it.cfg.experiment.name for it in items]
        unknown = [n for n in only if n not in names]
        if unknown:
            raise ValueError(
                f"only: no config for experiment(s) {', '.join(unknown)}; expected some of {', '.join(names)}"
            )
    return items


def local_report(out_root, quick: bool = False) -> Path:
    """The report file `build` always writes: ``<out>/REPORT.md`` (``<out>/quick/REPORT.md``)."""
    return (Path(out_root) / "quick" if quick else Path(out_root)) / "REPORT.md"


def _check_markers(report_md: Path) -> None:
    if report_md.is_file():
        text = report_md.read_text()
        if BEGIN not in text or END not in text:
            raise ValueError(f"{report_md}: missing the markers {BEGIN!r} and {END!r} around the generated section")


def build(
    cfg_dir,
    out_root,
    quick: bool = False,
    only=None,
    reuse: bool = False,
    report_md=None,
    data=None,
    progress=None,
    run: bool = True,
    say=None,
) -> list:
    """Run the configs and write the report(s).  only: names to (re)run (others reused
    when present); reuse: skip configs whose results.json exists; run=False: only
    assemble what is there; report_md: also rewrite the generated section of this
    Markdown file (None: none).  Every config, its data and ``report_md``'s markers are
    checked before the first experiment runs.  say: optional callable(str), told which
    experiment runs or is reused.  -> written paths."""

    items = plan(cfg_dir, out_root, quick, only, reuse, run)
    if report_md is not None:
        report_md = Path(report_md)
        _check_markers(report_md)
    for it in items:
        if it.run:
            runner.check_data(config.apply_quick(it.cfg) if quick else it.cfg, data, str(it.path))
    base = Path(out_root) / "quick" if quick else Path(out_root)
    sections, written = [], []
    n_run = sum(it.run for it in items)
    k = 0
    for it in items:
        name = it.cfg.experiment.name
        if it.run:
            k += 1
            if say:
                say(f"experiment {k}/{n_run}: {name} ({it.path.name}) -> {it.out}")
            runner.run_experiment(it.cfg, it.out, quick=quick, progress=progress, data=data, source=str(it.path))
            written.append(it.out)
        elif not it.have:
            sections.append((name, it.path, f"No results yet in `{it.out.as_posix()}`: run the command above."))
            continue
        elif say:
            say(f"reusing {it.out}")
        sections.append((name, it.path, (it.out / "table.md").read_text()))
    label = (
        "Quick runs (reduced N, runs and frames; CI-sized, not the thesis's settings)."
        if quick
        else "Full runs with the settings of each config."
    )

    def assemble(prefix_of):
        parts = [label, ""] + [_section(n, p, t, prefix_of(n), quick) for n, p, t in sections]
        return "\n".join(parts)

    local = local_report(out_root, quick)
    doc = "# aspace_jax: thesis experiments\n\n" + assemble(lambda n: n) + "\n"
    atomic_write(local, lambda fh: fh.write(doc), binary=False)
    written.append(local)
    if report_md is not None:
        rel = Path(os.path.relpath(base.resolve(), report_md.resolve().parent))
        text = report_md.read_text() if report_md.is_file() else f"# Report\n\n{BEGIN}\n{END}\n"
        _check_markers(report_md)
        head, rest = text.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        gen = assemble(lambda n: (rel / n).as_posix())
        atomic_write(report_md, lambda fh: fh.write(f"{head}{BEGIN}\n{gen}\n{END}{tail}"), binary=False)
        written.append(report_md)
    return written
