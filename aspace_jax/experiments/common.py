"""Pieces the experiments share: the trained walking model, test sequences, one tracking
cell (a Table 6.3 entry), JSON and Markdown helpers.

Conventions.  Every tracking cell of every experiment uses the key
``jax.random.PRNGKey(experiment.seed)`` exactly as ``aspace-jax track --seed`` does, so a
cell can be re-run on its own from the command line.  Results hold no wall times (those
go to ``timing.json``), so the same config and seed give the same ``results.json``.
"""

from __future__ import annotations

import functools
import json
import math
import time
from pathlib import Path

import numpy as np


def sync_disparity(value: int):
    """Config ``max_disparity`` (0 = the synchroniser's default) -> the `sync` argument."""
    return None if int(value) == 0 else int(value)


def source_label(source) -> str:
    """'cmu:/abs/path' -> 'cmu', '/abs/.../cmu/16/16_16.amc' -> 'cmu/16/16_16.amc'
    (results name the data set, never a machine's path)."""
    source = str(source)
    if ":" in source and not source.startswith("/"):
        return source.split(":", 1)[0]
    parts = Path(source).parts
    if "cmu" in parts:
        return "/".join(parts[len(parts) - 1 - parts[::-1].index("cmu"):])
    return Path(source).name


@functools.lru_cache(maxsize=32)
def _train_cached(action, split, b, d, max_disparity, mu, data, x64):
    from aspace_jax.cli.train import train_report

    model, summary = train_report(action, data, b=b, d=d, output=None, max_disparity=max_disparity,
                                  mu=mu, as_json=True)
    return model, summary


def train_model(cfg: dict, data=None, b: int | None = None):
    """The action model Γ of the config's training split (§4.4), b dims (default model.b).

    Memoised within the process (training is a pure function of these arguments).
    -> (ActionModel, summary dict without wall times or paths)."""
    import jax

    if cfg["data"]["train_split"] != "train":
        raise ValueError(f"key 'data.train_split': only the catalogue's 'train' split trains a model, "
                         f"got {cfg['data']['train_split']!r}")
    m = cfg["model"]
    model, summary = _train_cached(cfg["data"]["action"], cfg["data"]["train_split"],
                                   int(b if b is not None else m["b"]), int(m["d"]),
                                   sync_disparity(m["max_disparity"]), float(m["mu"]),
                                   None if data is None else str(data), bool(jax.config.jax_enable_x64))
    s = {k: v for k, v in summary.items() if k not in ("seconds", "output", "plot")}
    s["source"] = source_label(s["source"])
    return model, s


def test_sequences(cfg: dict, data=None) -> list:
    """The config's test sequences (data.tests), cut to data.test_cycles cycles and the
    first data.frames frames (0 = all).  -> list of `datasets.TestSequence`."""
    from aspace_jax import datasets

    out = []
    for name in cfg["data"]["tests"]:
        cycles = cfg["data"]["test_cycles"] or None
        seq = datasets.test_sequence(name, data, cycles, action=cfg["data"]["action"])
        n = cfg["data"]["frames"]
        if n and n < len(seq.joints):
            seq = seq._replace(joints=seq.joints[:n], frames=(seq.frames[0], seq.frames[0] + n))
        out.append(seq._replace(source=source_label(seq.source)))
    return out


def sequence_info(seq) -> dict:
    """What results.json records about a test sequence."""
    return {"name": seq.name, "trial": seq.trial, "frames": [int(seq.frames[0]), int(seq.frames[1])],
            "n_frames": int(len(seq.joints)), "cycles": int(seq.cycles), "source": seq.source}


def tracker_setup(cfg: dict, variant: str, d: int, particles: int | None = None):
    """(TrackerConfig, TrackerParams) of a variant from the config's [tracker] table.
    PFT filters tracker.b_filt dimensions; NPFT and the generic PF filter none (§6.3.4)."""
    from aspace_jax.tracker import TrackerConfig, TrackerParams

    t = cfg["tracker"]
    config = TrackerConfig.defaults(
        variant, n_particles=int(particles or t["particles"]), d=int(d), max_rounds=int(t["max_rounds"]),
        resampling=t["resampling"], b_filt=int(t["b_filt"]) if variant == "pft" else 0)
    if t["params_file"]:
        from aspace_jax.cli.track import load_params

        params = load_params(t["params_file"])
    else:
        params = TrackerParams.defaults(alpha=t["alpha"], gamma=t["gamma"], k=t["k"], noise_scale=t["noise_scale"])
    return config, params


def track_cell(cfg: dict, model, seq, variant: str, view: str, joints: str, particles: int | None = None,
               runs: int | None = None):
    """One tracking experiment: ``runs`` runs of ``variant`` on ``seq`` in ONE vmapped call
    (`tracker.track_sequence`), 2D observations of joint set ``joints`` seen from ``view``.

    -> (row dict: Table 6.3 statistics in mm (mean/max/min/std of the run errors,
    estimate_std), acceptance (predictions per accepted particle, fig. 6.5b), bound_hits,
    frames; TrackResult; timing dict: seconds of the call, compiled (whether it traced),
    steady seconds (a second call when it compiled and eval.timing_pass is set))."""
    import jax

    from aspace_jax import body
    from aspace_jax.tracker import TRACE_COUNTS, track_sequence

    config, params = tracker_setup(cfg, variant, int(model.d), particles)
    runs = int(runs or cfg["eval"]["runs"])
    key = jax.random.PRNGKey(int(cfg["experiment"]["seed"]))
    ids = body.parse_joint_set(joints)

    def call():
        before = TRACE_COUNTS["run_batch"]
        t0 = time.perf_counter()
        res = track_sequence(key, model, seq.joints, view, ids, config, params, runs=runs)
        return res, time.perf_counter() - t0, TRACE_COUNTS["run_batch"] != before

    res, seconds, compiled = call()
    steady = seconds
    if compiled and cfg["eval"]["timing_pass"]:
        _, steady, _ = call()
    s = res.summary
    row = {
        "sequence": seq.name, "view": view, "joints": joints, "tracker": variant,
        "particles": int(config.n_particles), "runs": runs,
        "mean_mm": s.mean, "max_mm": s.max, "min_mm": s.min, "std_mm": s.std, "estimate_std_mm": s.estimate_std,
        "acceptance": float(np.mean(res.outputs.predictions)),
        "bound_hits": float(np.mean(res.outputs.hit_bound)),
        "frames": int(len(res.frames)),
    }
    n = max(int(len(res.frames)), 1)
    timing = {"seconds": seconds, "compiled": bool(compiled), "steady_s": steady,
              "compile_s": max(seconds - steady, 0.0) if compiled and cfg["eval"]["timing_pass"] else None,
              "ms_per_frame": 1000.0 * steady / n, "ms_per_frame_per_run": 1000.0 * steady / n / runs}
    return row, res, timing


def clean(obj):
    """Plain-JSON copy: numpy scalars/arrays -> Python, tuples -> lists, NaN/inf -> None."""
    if isinstance(obj, dict):
        return {str(k): clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return clean(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj


def write_json(obj, path) -> None:
    """Deterministic JSON (sorted keys, repr floats)."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(clean(obj), sort_keys=True, indent=1) + "\n")


def fmt(v, spec: str = ".2f") -> str:
    """A number for a Markdown table ('–' for missing)."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return str(int(v))
    return format(float(v), spec)


def md_table(rows, headers) -> str:
    """A Markdown pipe table of already formatted cells."""
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)
