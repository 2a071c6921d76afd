"""Pieces the experiments share: the trained walking model, test sequences, one tracking
cell (a Table 6.3 entry), JSON and Markdown helpers, a progress counter.

Conventions.  Every tracking cell of every experiment uses the key
``jax.random.PRNGKey(experiment.seed)`` exactly as ``aspace-jax track --seed`` does, so a
cell can be re-run on its own from the command line.  Results hold no wall times (those
go to ``timing.json``), so the same config and seed give the same ``results.json``.
"""

from __future__ import annotations

import functools
import json
import math
import sys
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
    from aspace_jax.training import train_report

    return train_report(action, data, b=b, d=d, output=None, max_disparity=max_disparity, mu=mu)


def train_model(cfg, data=None, b: int | None = None):
    """The action model Γ of a `config.TrackingConfig`'s training split (§4.4), b dims
    (default model.b).

    Memoised within the process (training is a pure function of these arguments).
    -> (ActionModel, summary dict without wall times or paths)."""
    import jax

    if cfg.data.train_split != "train":
        raise ValueError(f"key 'data.train_split': only the catalogue's 'train' split trains a model, "
                         f"got {cfg.data.train_split!r}")
    m = cfg.model
    model, summary = _train_cached(cfg.data.action, cfg.data.train_split, int(b if b is not None else m.b), int(m.d),
                                   sync_disparity(m.max_disparity), float(m.mu),
                                   None if data is None else str(data), bool(jax.config.jax_enable_x64))
    s = {k: v for k, v in summary.items() if k not in ("seconds", "output", "plot")}
    s["source"] = source_label(s["source"])
    return model, s


def test_sequences(cfg, data=None) -> list:
    """The config's test sequences (data.tests), cut to data.test_cycles cycles and the
    first data.frames frames (0 = all).  -> list of `datasets.TestSequence`."""
    from aspace_jax import datasets

    return [first_frames(datasets.test_sequence(name, data, cfg.data.test_cycles or None, action=cfg.data.action),
                         cfg.data.frames) for name in cfg.data.tests]


def first_frames(seq, n: int):
    """A test sequence cut to its first ``n`` frames (0 = all), its source named as in
    results (`source_label`)."""
    if n and n < len(seq.joints):
        seq = seq._replace(joints=seq.joints[:n], frames=(seq.frames[0], seq.frames[0] + n))
    return seq._replace(source=source_label(seq.source))


def sequence_info(seq) -> dict:
    """What results.json records about a test sequence."""
    return {"name": seq.name, "trial": seq.trial, "frames": [int(seq.frames[0]), int(seq.frames[1])],
            "n_frames": int(len(seq.joints)), "cycles": int(seq.cycles), "source": seq.source}


def tracker_setup(cfg, variant: str, d: int, particles: int | None = None):
    """(TrackerConfig, TrackerParams) of a variant from the config's [tracker] section.
    PFT filters tracker.b_filt dimensions; NPFT and the generic PF filter none (§6.3.4)."""
    from aspace_jax.tracker import TrackerConfig, TrackerParams

    t = cfg.tracker
    config = TrackerConfig.defaults(
        variant, n_particles=int(particles or t.particles), d=int(d), max_rounds=t.max_rounds,
        resampling=t.resampling, b_filt=t.b_filt if variant == "pft" else 0)
    if t.params_file:
        params = TrackerParams.from_toml(t.params_file)
    else:
        params = TrackerParams.defaults(alpha=t.alpha, gamma=t.gamma, k=t.k, noise_scale=t.noise_scale)
    return config, params


def track_cell(cfg, model, seq, variant: str, view: str, joints: str, particles: int | None = None,
               runs: int | None = None, adapt=None):
    """One tracking cell: `tracking.track_test_sequence` of ``variant`` on ``seq`` with the
    config's tracker settings (`tracker_setup`), key experiment.seed, eval.runs runs (or
    ``runs``) and eval.timing_pass; adapt: a `calibration.AdaptConfig` or None.
    -> `tracking.TrackingRun` (row, TrackResult, timing)."""
    from aspace_jax.tracking import track_test_sequence

    config, params = tracker_setup(cfg, variant, int(model.d), particles)
    return track_test_sequence(model, seq, view, joints, config, params, seed=cfg.experiment.seed,
                               runs=int(runs or cfg.eval.runs), timing_pass=cfg.eval.timing_pass, adapt=adapt)


def clean(obj):
    """Plain-JSON copy: numpy scalars/arrays -> Python, tuples -> lists, NaN/inf -> None."""
    if isinstance(obj, dict):
        return {str(k): clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    if isinstance(obj, np.ndarray) or (hasattr(obj, "__array__") and not isinstance(obj, (str, bytes))):
        return clean(np.asarray(obj).tolist())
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
    from aspace_jax.data import atomic_write

    text = json.dumps(clean(obj), sort_keys=True, indent=1, allow_nan=False) + "\n"
    atomic_write(path, lambda fh: fh.write(text), binary=False)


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


class Progress:
    """A one-line progress counter on stderr (quiet when stderr is not a terminal)."""

    def __init__(self, total: int, label: str = ""):
        self.total, self.label, self.n, self.t0 = total, label, 0, time.perf_counter()
        self.tty = sys.stderr.isatty()

    def update(self, k: int = 1) -> None:
        self.n += k
        if self.tty:
            el = time.perf_counter() - self.t0
            print(f"\r{self.label} {self.n}/{self.total} ({el:.1f} s)", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.tty:
            print(file=sys.stderr)
