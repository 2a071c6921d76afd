"""Pieces the experiments share: the trained walking model, test sequences, one tracking
cell (a Table 6.3 entry), JSON and Markdown helpers, a progress display.

Conventions.  Every tracking cell of every experiment uses the key
``jax.random.PRNGKey(experiment.seed)`` exactly as ``aspace-jax track --seed`` does, so a
cell can be re-run on its own from the command line.  Results hold no wall times (those
go to ``timing.json``), so the same config and seed give the same ``results.json``.
"""

from __future__ import annotations

import functools
import json
import math
import shutil
import sys
import threading
import time
from collections.abc import Mapping
from pathlib import Path

import jax
import numpy as np
import optax

from aspace_jax.core.files import atomic_write
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.evaluation.protocol import track_test_sequence
from aspace_jax.prior.training import train_report
from aspace_jax.tracker import TrackerConfig, TrackerParams
from aspace_jax.tracker.differentiable import GradConfig
from aspace_jax.tracker.person import PersonConfig
from aspace_jax.tuning import fit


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
        return "/".join(parts[len(parts) - 1 - parts[::-1].index("cmu") :])
    return Path(source).name


#: the catalogue splits a model of an experiment trains on: the default split, and the
#: thesis's Table 4.2 training set as far as the data folder holds it
TRAIN_SPLITS = ("train", "table_4_2")


@functools.lru_cache(maxsize=32)
def _train_cached(action, split, b, d, max_disparity, mu, data, x64):

    return train_report(action, data, b=b, d=d, output=None, max_disparity=max_disparity, mu=mu, split=split)


def train_model(cfg, data=None, b: int | None = None):
    """The action model Γ of a `config.TrackingConfig`'s training split (§4.4), b dims
    (default model.b).

    Memoised within the process (training is a pure function of these arguments).
    -> (ActionModel, summary dict without wall times or paths)."""

    if cfg.data.train_split not in TRAIN_SPLITS:
        raise ValueError(
            f"key 'data.train_split': a model trains on one of the catalogue's splits "
            f"{', '.join(TRAIN_SPLITS)}, got {cfg.data.train_split!r}"
        )
    m = cfg.model
    model, summary = _train_cached(
        cfg.data.action,
        cfg.data.train_split,
        int(b if b is not None else m.b),
        int(m.d),
        sync_disparity(m.max_disparity),
        float(m.mu),
        None if data is None else str(data),
        bool(jax.config.jax_enable_x64),
    )
    s = {k: v for k, v in summary.items() if k not in ("seconds", "output", "plot")}
    s["source"] = source_label(s["source"])
    return model, s


def test_sequences(cfg, data=None) -> list:
    """The config's test sequences (data.tests), cut to data.test_cycles cycles and the
    first data.frames frames (0 = all).  -> list of `datasets.TestSequence`."""

    return [
        first_frames(
            datasets.test_sequence(name, data, cfg.data.test_cycles or None, action=cfg.data.action), cfg.data.frames
        )
        for name in cfg.data.tests
    ]


def first_frames(seq, n: int):
    """A test sequence cut to its first ``n`` frames (0 = all), its source named as in
    results (`source_label`)."""
    if n and n < len(seq.joints):
        seq = seq._replace(joints=seq.joints[:n], frames=(seq.frames[0], seq.frames[0] + n))
    return seq._replace(source=source_label(seq.source))


def sequence_info(seq) -> dict:
    """What results.json records about a test sequence."""
    return {
        "name": seq.name,
        "trial": seq.trial,
        "frames": [int(seq.frames[0]), int(seq.frames[1])],
        "n_frames": int(len(seq.joints)),
        "cycles": int(seq.cycles),
        "source": seq.source,
    }


def person_config(cfg) -> PersonConfig:
    """The `person.PersonConfig` of a config's [person] section (`config.Person`)."""

    p = cfg.person
    return PersonConfig(obs_std=float(p.obs_std), prior_scale=float(p.prior_scale), in_span=bool(p.in_span))


def tracker_setup(cfg, variant: str, d: int, particles: int | None = None):
    """(TrackerConfig, TrackerParams) of a variant from the config's [tracker] section.
    PFT filters tracker.b_filt dimensions; NPFT and the generic PF filter none (§6.3.4)."""

    t = cfg.tracker
    config = TrackerConfig.defaults(
        variant,
        n_particles=int(particles or t.particles),
        d=int(d),
        max_rounds=t.max_rounds,
        fallback=t.fallback,
        resampling=t.resampling,
        reduction=t.reduction,
        b_filt=t.b_filt if variant == "pft" else 0,
    )
    if t.params_file:
        params = TrackerParams.from_toml(t.params_file)
    else:
        params = TrackerParams.defaults(alpha=t.alpha, gamma=t.gamma, k=t.k, noise_scale=t.noise_scale)
    return config, params


def fit_learnt(cfg, model, seqs, init: TrackerParams, seed: int):
    """The tracker parameters ``learn.params`` of a config's [learn] section fitted from
    ``init`` by optax Adam on ``seqs`` (`fit.TrainSequences`): `fit.fit_tracker_params`
    with learn.objective, one common filter key (``PRNGKey(seed)``) and the PFT of
    [tracker] at learn.particles particles.  -> (TrackerParams, history)."""

    L = cfg.learn
    fit_config, _ = tracker_setup(cfg, "pft", int(model.d), particles=L.particles)
    return fit.fit_tracker_params(
        model,
        seqs,
        init,
        optax.adam(L.learning_rate),
        L.steps,
        jax.random.PRNGKey(seed),
        config=fit_config,
        grad=GradConfig(),
        objective=L.objective,
        use_3d=False,
        n_keys=1,
        learn=L.params,
    )


def track_cell(
    cfg,
    model,
    seq,
    variant: str,
    view: str,
    joints: str,
    particles: int | None = None,
    runs: int | None = None,
    adapt=None,
    person=None,
):
    """One tracking cell: `protocol.track_test_sequence` of ``variant`` on ``seq`` with the
    config's tracker settings (`tracker_setup`), key experiment.seed, eval.runs runs (or
    ``runs``) and eval.timing_pass; adapt: a `calibration.AdaptConfig` or None; person:
    a `person.PersonConfig` (the person's offset estimated online) or None.
    -> `protocol.TrackingRun` (row, TrackResult, timing)."""

    config, params = tracker_setup(cfg, variant, int(model.d), particles)
    return track_test_sequence(
        model,
        seq,
        view,
        joints,
        config,
        params,
        seed=cfg.experiment.seed,
        runs=int(runs or cfg.eval.runs),
        timing_pass=cfg.eval.timing_pass,
        adapt=adapt,
        person=person,
    )


def clean(obj):
    """Plain-JSON copy: numpy scalars/arrays -> Python, tuples -> lists, NaN/inf -> None,
    read-only mappings (a config's tables) -> dicts."""
    if isinstance(obj, Mapping):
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
    """Progress of long work on stderr: ``total`` steps (None: not known in advance)
    under a ``label``.

    On a terminal: one line redrawn in place, a bar with the count, the description of
    the last step, the time spent and an estimate of the time left.  Elsewhere (a log
    file, a pipe): plain lines, one per step but at most one every ``every`` seconds
    (the first and the last step always get theirs), so a log follows a slow loop step
    by step and a fast one every few seconds.  ``heartbeat`` (seconds): also redraw the
    bar, or print a "still running" line, while one long step runs (a background timer;
    use the object as a context manager, or call `close`, so that it stops).
    eta: show the estimate of the time left (off for steps of very unequal length).
    quiet: print nothing (a library run without a progress display).

    ``update(k=1, what=None)`` counts k finished steps, ``set(n, total, what)`` jumps to
    step n (a caller that reports "k/N" itself), ``note(what)`` says what runs now
    without counting, ``close()`` ends the display."""

    def __init__(
        self,
        total: int | None,
        label: str = "",
        *,
        every: float = 2.0,
        heartbeat: float | None = None,
        eta: bool = True,
        quiet: bool = False,
    ):

        self.total, self.label, self.n, self.what = total, label, 0, ""
        self.every, self.eta, self.quiet = float(every), bool(eta), bool(quiet)
        self.t0 = time.perf_counter()
        self._phase = (self.t0, 0)  # (time, step) the estimate of the time left counts from
        self.tty = sys.stderr.isatty()
        self._last = None  # time of the last line printed (log mode)
        self._dirty = False  # a step not printed yet (log mode), printed by close
        self._width = 0  # length of the line drawn in place (terminal mode)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._beat = None
        if heartbeat and not self.quiet:
            self._beat = threading.Thread(target=self._heartbeat, args=(float(heartbeat),), daemon=True)
            self._beat.start()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def update(self, k: int = 1, what: str | None = None) -> None:
        self.n += k
        if what is not None:
            self.what = what
        self._show(final=self.total is not None and self.n >= self.total)

    def set(self, n: int, total: int | None = None, what: str | None = None) -> None:
        if total is not None and int(total) != self.total:
            # a new phase (another total): its pace is its own
            self.total, self._phase = int(total), (time.perf_counter(), int(n))
        self.n = int(n)
        if what is not None:
            self.what = what
        self._show(final=self.total is not None and self.n >= self.total)

    def note(self, what: str) -> None:
        self.what = what
        self._show()

    def close(self) -> None:
        self._stop.set()
        if self._beat is not None and self._beat.is_alive():
            self._beat.join()
        if self.quiet:
            return
        with self._lock:
            if self.tty and self._width:
                print(file=sys.stderr, flush=True)
                self._width = 0
            elif not self.tty and self._dirty:
                print(self._line(), file=sys.stderr, flush=True)
                self._dirty = False

    # ------------------------------------------------------------------ display

    def _heartbeat(self, period: float) -> None:
        while not self._stop.wait(period):
            with self._lock:
                quiet_for = time.perf_counter() - (self._last or self.t0)
            if self.tty or quiet_for >= period:  # a log gets a line only when nothing else came
                self._show(beat=True)

    def _line(self, beat: bool = False) -> str:
        el = time.perf_counter() - self.t0
        parts = [f"{self.label}:" if self.label else ""]
        if self.total:
            if self.tty:
                fill = int(round(20 * min(max(self.n / self.total, 0.0), 1.0)))
                parts.append("[" + "#" * fill + "." * (20 - fill) + "]")
            parts.append(f"{self.n}/{self.total}")
        if self.what:
            parts.append(self.what)
        times = _duration(el)
        t_ph, n_ph = self._phase
        if self.eta and self.total and n_ph < self.n < self.total:
            pace = (time.perf_counter() - t_ph) / (self.n - n_ph)
            times += f", ~{_duration(pace * (self.total - self.n))} left"
        if beat and not self.tty:
            times = "still running, " + times
        parts.append(f"({times})")
        return " ".join(p for p in parts if p)

    def _show(self, final: bool = False, beat: bool = False) -> None:
        if self.quiet:
            return
        with self._lock:
            now = time.perf_counter()
            if self.tty:
                text = self._line(beat)[: shutil.get_terminal_size((100, 20)).columns - 1]
                print("\r" + text.ljust(self._width), end="", file=sys.stderr, flush=True)
                self._width = len(text)
            elif final or beat or self._last is None or now - self._last >= self.every:
                print(self._line(beat), file=sys.stderr, flush=True)
                self._last, self._dirty = now, False
            else:
                self._dirty = True


def _duration(seconds: float) -> str:
    """12.3 s, 4 min 05 s, 1 h 02 min."""
    if seconds < 60:
        return f"{seconds:.1f} s"
    m, s = divmod(int(round(seconds)), 60)
    if m < 60:
        return f"{m} min {s:02d} s"
    h, m = divmod(m, 60)
    return f"{h} h {m:02d} min"
