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
the module's PNG figures.
"""

from __future__ import annotations

import dataclasses
import importlib
import platform
import time
from pathlib import Path

from aspace_jax.data import atomic_write
from aspace_jax.experiments import common, config as config_mod


def module_for(kind: str, source: str = "config"):
    """The experiment module of ``experiment.kind``: ``aspace_jax.experiments.<kind>``, for
    a kind of `config.KINDS` (a new experiment needs its module, its structure there and
    its config file)."""
    mod = importlib.import_module(f"aspace_jax.experiments.{kind}") if kind in config_mod.KINDS else None
    if mod is None or not (callable(getattr(mod, "run", None)) and callable(getattr(mod, "markdown", None))):
        raise ValueError(f"{source}: key 'experiment.kind' must be one of {sorted(config_mod.KINDS)} (a module of "
                         f"aspace_jax.experiments with run and markdown), got {kind!r}")
    return mod


def _silent(total: int, label: str = ""):
    p = common.Progress(total, label)
    p.tty = False
    return p


def machine() -> dict:
    """Where the timings were taken."""
    import jax

    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "jax": jax.__version__, "backend": jax.default_backend(),
            "devices": [str(d) for d in jax.devices()], "x64": bool(jax.config.jax_enable_x64)}


def run_experiment(cfg: config_mod.ExperimentConfig, out_dir, quick: bool = False, progress=None,
                   data=None) -> dict:
    """Run a checked config (`config.load`) and write its files into ``out_dir``.

    quick: apply the config's [quick] table first.  -> results dict (as in results.json;
    the wall times go to timing.json)."""
    mod = module_for(cfg.experiment.kind)
    run_cfg = config_mod.apply_quick(cfg) if quick else cfg.check(cfg.experiment.name)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = mod.run(run_cfg, out, progress or _silent, data=data)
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
    line = f"Wall time of the whole experiment: {wall:.1f} s on {timing['machine']['backend']} " \
           f"({timing['machine']['processor']})."
    table = "\n\n".join(p for p in (md, extra, line) if p) + "\n"
    atomic_write(out / "table.md", lambda fh: fh.write(table), binary=False)
    return results
