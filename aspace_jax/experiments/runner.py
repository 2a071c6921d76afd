"""The config runner: ``experiment.kind`` -> module, and the files an experiment writes.

Every experiment module has ``run(cfg, out_dir, progress, data=None) -> dict`` (cfg: the
typed config of its kind, `config.KINDS`) and ``markdown(results) -> str``.
``progress(total, label)`` returns an object with ``update()`` and ``close()``
(`common.Progress`).  ``run`` may put wall
times under a ``"timing"`` key; the runner moves them to ``timing.json`` so that
``results.json`` depends only on the config and its seed.

Files in the out folder: ``results.json`` (deterministic), ``timing.json`` (wall times,
compile times, machine), ``table.md`` (the Markdown of `markdown` plus a timing line),
``config.json`` (the config as run, after ``--quick``: the sections its kind reads) and
the module's PNG figures.  The files appear all at once when the experiment ends
(`files.atomic_folder`): a run that fails, is interrupted or is refused by `check_data`
leaves no folder, empty or half-filled.
"""

from __future__ import annotations

import dataclasses
import importlib
import platform
import tempfile
import time
from pathlib import Path

import jax

from aspace_jax.core.files import atomic_folder, atomic_write
from aspace_jax.datasets import catalogue
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.experiments import common
from aspace_jax.experiments import config as config_mod
from aspace_jax.tracker import TrackerParams, sharding


def module_for(kind: str, source: str = "config"):
    """The experiment module of ``experiment.kind``: ``aspace_jax.experiments.<kind>``, for
    a kind of `config.KINDS` (a new experiment needs its module, its structure there and
    its config file)."""
    mod = importlib.import_module(f"aspace_jax.experiments.{kind}") if kind in config_mod.KINDS else None
    if mod is None or not (callable(getattr(mod, "run", None)) and callable(getattr(mod, "markdown", None))):
        raise ValueError(
            f"{source}: key 'experiment.kind' must be one of {sorted(config_mod.KINDS)} (a module of "
            f"aspace_jax.experiments with run and markdown), got {kind!r}"
        )
    return mod


def _silent(total: int, label: str = ""):
    return common.Progress(total, label, quiet=True)


def check_data(cfg: config_mod.ExperimentConfig, data=None, source: str = "config") -> None:
    """Check a config against what it will read, before any work or output: the data
    folder, the catalogue's action and split, every test sequence (each is loaded, so an
    unknown name or more cycles than it has fail here, not after the training), the
    left-out subjects and the tracker-parameter file.  ValueError naming ``source`` (the
    config file) and the key; a missing data folder is the data folder's own error."""

    def bad(key, exc):
        return ValueError(f"{source}: key '{key}': {exc}")

    datasets.data_dir(data)
    cat = catalogue.load()
    d = getattr(cfg, "data", None)
    sections = [("data", d)] if d is not None and hasattr(d, "action") else []
    if isinstance(cfg, config_mod.SyncConfig):
        sections.append(("sync", cfg.sync))
    for name, sec in sections:
        split = getattr(sec, "train_split", "train" if name == "sync" else None)
        try:
            cat.trials(sec.action)
        except ValueError as exc:
            raise bad(f"{name}.action", exc) from None
        if split is not None:
            try:
                cat.trials(sec.action, split)
            except ValueError as exc:
                raise bad(f"{name}.train_split", exc) from None
    if d is not None and hasattr(d, "subjects"):
        known = sorted({cat.entries[t].subject for t in cat.trials(d.action)})
        unknown = [s for s in d.subjects if s not in known]
        if unknown:
            raise ValueError(
                f"{source}: key 'data.subjects': no {d.action} trials of subject(s) "
                f"{', '.join(unknown)}; expected some of {', '.join(known)}"
            )
    for name in getattr(d, "tests", ()):
        try:
            datasets.test_sequence(name, data, d.test_cycles or None, action=d.action)
        except (ValueError, FileNotFoundError) as exc:
            key = "data.tests"
            if d.test_cycles:
                try:  # the name is fine, the cycle count is not
                    datasets.test_sequence(name, data, None, action=d.action)
                    key = "data.test_cycles"
                except (ValueError, FileNotFoundError):
                    pass
            raise bad(key, str(exc).removeprefix("cycles: ")) from None  # the key, not the option, here
    params_file = getattr(getattr(cfg, "tracker", None), "params_file", "")
    if params_file:
        try:
            TrackerParams.from_toml(params_file)
        except (ValueError, FileNotFoundError) as exc:
            raise bad("tracker.params_file", exc) from None


def machine() -> dict:
    """Where the timings were taken."""

    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "x64": bool(jax.config.jax_enable_x64),
    }


def run_experiment(
    cfg: config_mod.ExperimentConfig, out_dir, quick: bool = False, progress=None, data=None, source: str | None = None
) -> dict:
    """Run a checked config (`config.load`) and write its files into ``out_dir``.

    quick: apply the config's [quick] table first; source: the config file, named in
    errors (default the experiment's name).  The config is checked against the data
    (`check_data`) before anything runs; the files appear in ``out_dir`` only when the
    run ends (`files.atomic_folder`).  -> results dict (as in results.json; the wall
    times go to timing.json)."""
    source = source or cfg.experiment.name
    mod = module_for(cfg.experiment.kind, source)
    run_cfg = config_mod.apply_quick(cfg) if quick else cfg.check(source)
    check_data(run_cfg, data, source)
    if not sharding.is_main_process():  # several processes: all compute, process 0 alone writes out_dir
        with tempfile.TemporaryDirectory() as tmp:
            return _run(mod, run_cfg, Path(tmp), quick, progress or _silent, data)
    with atomic_folder(out_dir) as out:
        return _run(mod, run_cfg, out, quick, progress or _silent, data)


def _run(mod, run_cfg, out: Path, quick: bool, progress, data) -> dict:
    t0 = time.perf_counter()
    results = mod.run(run_cfg, out, progress, data=data)
    wall = time.perf_counter() - t0
    timing = results.pop("timing", {}) or {}
    timing = {"experiment": timing, "wall_s": wall, "machine": machine()}
    results = {"experiment": dataclasses.asdict(run_cfg.experiment), "quick": bool(quick), **results}
    results = common.clean(results)
    common.write_json(results, out / "results.json")
    common.write_json(timing, out / "timing.json")
    common.write_json(config_mod.to_dict(run_cfg), out / "config.json")
    md = mod.markdown(results)
    tmd = getattr(mod, "timing_markdown", None)
    extra = tmd(timing["experiment"]) if tmd else ""
    line = (
        f"Wall time of the whole experiment: {wall:.1f} s on {timing['machine']['backend']} "
        f"({timing['machine']['processor']})."
    )
    table = "\n\n".join(p for p in (md, extra, line) if p) + "\n"
    atomic_write(out / "table.md", lambda fh: fh.write(table), binary=False)
    return results
