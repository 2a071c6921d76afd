"""The config runner: ``experiment.kind`` -> module, and the files an experiment writes.

Every experiment module has ``run(cfg, out_dir, progress, data=None) -> dict`` and
``markdown(results) -> str``.  ``progress(total, label)`` returns an object with
``update()`` and ``close()`` (`aspace_jax.cli._common.Progress`).  ``run`` may put wall
times under a ``"timing"`` key; the runner moves them to ``timing.json`` so that
``results.json`` depends only on the config and its seed.

Files in the out folder: ``results.json`` (deterministic), ``timing.json`` (wall times,
compile times, machine), ``table.md`` (the Markdown of `markdown` plus a timing line),
``config.json`` (the config as run, after ``--quick``) and the module's PNG figures.
"""

from __future__ import annotations

import importlib
import platform
import time
from pathlib import Path

from aspace_jax.experiments import common, config as config_mod

#: experiment.kind -> module under aspace_jax.experiments
REGISTRY = {
    "table_6_3": "aspace_jax.experiments.table_6_3",
    "fig_6_4": "aspace_jax.experiments.fig_6_4",
    "fig_6_5": "aspace_jax.experiments.fig_6_5",
    "fig_6_6_7": "aspace_jax.experiments.fig_6_6_7",
    "table_6_1_2": "aspace_jax.experiments.table_6_1_2",
    "sync_4_11": "aspace_jax.experiments.sync_4_11",
    "learnt_vs_thesis": "aspace_jax.experiments.learnt_vs_thesis",
}


def module_for(kind: str, source: str = "config"):
    """The experiment module of ``experiment.kind``: REGISTRY, else a module
    ``aspace_jax.experiments.<kind>`` with ``run`` and ``markdown`` (so a new experiment
    needs only its module and config)."""
    name = REGISTRY.get(kind)
    if name is None and kind.isidentifier() and kind not in ("config", "common", "runner", "report"):
        name = f"aspace_jax.experiments.{kind}"
    mod = None
    if name is not None:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
    if mod is None or not (callable(getattr(mod, "run", None)) and callable(getattr(mod, "markdown", None))):
        raise ValueError(f"{source}: key 'experiment.kind' must be one of {sorted(REGISTRY)} (or name a module of "
                         f"aspace_jax.experiments with run and markdown), got {kind!r}")
    return mod


def _silent(total: int, label: str = ""):
    from aspace_jax.cli._common import Progress

    p = Progress(total, label)
    p.tty = False
    return p


def machine() -> dict:
    """Where the timings were taken."""
    import jax

    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "jax": jax.__version__, "backend": jax.default_backend(),
            "devices": [str(d) for d in jax.devices()], "x64": bool(jax.config.jax_enable_x64)}


def run_experiment(cfg: dict, out_dir, quick: bool = False, progress=None, data=None) -> dict:
    """Run a validated config (``config.load``) and write its files into ``out_dir``.

    quick: apply the config's [quick] table first.  -> results dict (as in results.json);
    the timing dict is in ``results_timing`` of the returned tuple's companion file."""
    mod = module_for(cfg["experiment"]["kind"])
    run_cfg = config_mod.apply_quick(cfg) if quick else cfg
    config_mod.check_values(run_cfg, cfg["experiment"]["name"])
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = mod.run(run_cfg, out, progress or _silent, data=data)
    wall = time.perf_counter() - t0
    timing = results.pop("timing", {}) or {}
    timing = {"experiment": timing, "wall_s": wall, "machine": machine()}
    results = {"experiment": dict(run_cfg["experiment"]), "quick": bool(quick), **results}
    results = common.clean(results)
    common.write_json(results, out / "results.json")
    common.write_json(timing, out / "timing.json")
    common.write_json({k: v for k, v in run_cfg.items() if k != "quick"}, out / "config.json")
    md = mod.markdown(results)
    tmd = getattr(mod, "timing_markdown", None)
    extra = tmd(timing["experiment"]) if tmd else ""
    line = f"Wall time of the whole experiment: {wall:.1f} s on {timing['machine']['backend']} " \
           f"({timing['machine']['processor']})."
    (out / "table.md").write_text("\n\n".join(p for p in (md, extra, line) if p) + "\n")
    return results
