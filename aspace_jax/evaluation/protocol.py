"""Tracking a ground-truth test sequence from its projected 2D joints, scored against the
ground truth (thesis §6.3.4; one entry of Table 6.3).  The one function behind
``aspace-jax track``, the demo and every tracking cell of the experiments."""

from __future__ import annotations

import contextlib
import time
from typing import NamedTuple

import jax
import numpy as np

from aspace_jax.core import body
from aspace_jax.core.metrics import scored_joints
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.tracker import person as person_mod
from aspace_jax.tracker import track_sequence
from aspace_jax.tuning.calibration import track_sequence_adaptive
from aspace_jax.tuning.refine import run_refined

#: jax.monitoring events that mark work a repeated call would not redo: tracing,
#: lowering to MLIR, XLA compilation (their intervals give the compile time, `_Compiles`)
_COMPILE_EVENTS = (
    "/jax/core/compile/jaxpr_trace_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/backend_compile_duration",
)


class TrackingRun(NamedTuple):
    """Outcome of `track_test_sequence`.

    row: the Table 6.3 entry: sequence, view, joints, tracker, particles, runs; mean_mm,
    max_mm, min_mm, std_mm (of the per-run mean errors, eq. 6.1), estimate_std_mm;
    acceptance (predictions per accepted particle, fig. 6.5b), bound_hits (fraction of
    slots at the rejection bound), frames; with refinement also refine_steps and
    refined_{mean,max,min,std,estimate_std}_mm.  When the ground truth misses joints
    (NaN: no marker gives them) also joints_scored and joints_missing (names: the
    errors are over the joints scored, `metrics.joint_error_mm`); when it was
    resampled to the model's rate (`at_model_rate`) also resampled_from_fps.  A complete
    sequence at the model's rate gives the row it always gave.  No wall times, so equal
    inputs give an equal row.
    result: the TrackResult (the refined one when refined).
    timing: seconds (the call), compiled (whether it traced or compiled anything),
    compile_s (when it compiled and ``timing_pass`` is set: the tracing, lowering and
    compiling that JAX reported before the tracker's program could run, `_Compiles`;
    else None), steady_s (seconds - compile_s: the execution; seconds when compile_s is
    None), ms_per_frame (steady, the batch of runs together), ms_per_frame_per_run.  The
    tracking runs once: the split comes from JAX's compile events, never from a second,
    timing-only call (for a run shorter than the compilation of the small operations
    that summarise it, a fraction of a second, steady_s includes some of that).
    """

    row: dict
    result: object
    timing: dict


@contextlib.contextmanager
def _compile_count():
    """Counts traces, lowerings and XLA compilations inside the block and measures the
    time they took: -> a `_Compiles`, filled as the block runs."""

    rec = _Compiles()

    def listen(event, duration, **kwargs):
        if event in _COMPILE_EVENTS:
            rec.add(time.perf_counter(), float(duration), event)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        yield rec
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)


class _Compiles:
    """Compile events as time intervals, and the compile time of a call from them.

    Events may nest, so the time is the length of the union of the intervals, not the
    sum of the durations.  And JAX dispatches asynchronously: once the largest program
    (the tracker) is compiled it executes while the host goes on to trace and compile
    the small operations that summarise its outputs, so only the compile time up to the
    end of that largest compilation held the execution back; the later compiles overlap
    it and are not subtracted from the call's wall time."""

    def __init__(self):
        self.events = []  # (start, end, event)

    def add(self, end: float, duration: float, event: str = "") -> None:
        self.events.append((end - duration, end, event))

    def __len__(self) -> int:
        return len(self.events)

    @property
    def seconds(self) -> float:
        compiles = [(b - a, b) for a, b, e in self.events if e.endswith("backend_compile_duration")]
        cutoff = max(compiles)[1] if compiles else float("inf")
        total, reach = 0.0, -float("inf")
        for a, b, _ in sorted(self.events):
            b = min(b, cutoff)
            if b > reach and b > a:
                total += b - max(a, reach)
                reach = b
        return total


def for_model(config, model):
    """``config`` fitted to the model: the PFT of a model of several actions filters all
    its b directions (eq. 5.7), since its first ones are the first action's alone and
    the later actions' own directions would go unchecked.  -> TrackerConfig."""
    if config.variant == "pft" and model.n_actions > 1:
        return config.replace(b_filt=model.b)
    return config


def at_model_rate(model, seq):
    """The test sequence at the model's frame rate (`datasets.at_rate`: linear
    interpolation in time, NaN stays NaN) when the two differ: the OpenSim walk is
    100 Hz, a CMU model 120 Hz, and the motion prior's steps are the model's frames.
    A model of unknown rate (`ActionModel.fps` None) or a sequence at its rate: as is."""

    if getattr(model, "fps", None) is None:
        return seq
    return datasets.at_rate(seq, float(model.fps))


def scoring(gt, frames) -> dict:
    """{} for a ground truth complete in the tracked frames, else {joints_scored,
    joints_missing}: the names of the joints eq. 6.1 scores there (present in some
    tracked frame, `metrics.scored_joints`) and of those it cannot.
    gt (T,15,3); frames: the tracked frame indices."""

    scored = scored_joints(np.asarray(gt)[np.asarray(frames)])
    if scored.all():
        return {}
    return {
        "joints_scored": [j for j, s in zip(body.JOINTS, scored) if s],
        "joints_missing": [j for j, s in zip(body.JOINTS, scored) if not s],
    }


def _check_person(person, adaptive: bool, refine) -> None:
    """ValueError when the person estimate is asked for with adapt or refine steps."""
    if person is not None and (adaptive or (refine is not None and int(refine.steps) > 0)):
        raise ValueError(
            "person: the online offset estimate does not combine with adapt or refine steps; use one of them"
        )


def _track_person(key, model, seq, view, ids, config, params, runs, cfg):
    """`person.track_sequence` -> (TrackResult, the runs' final offsets (R,36))."""

    res, out = person_mod.track_sequence(key, model, seq.joints, view, ids, config, params, runs=runs, cfg=cfg)
    return res, np.asarray(out.final.mean)


def track_test_sequence(
    model,
    seq,
    view: str,
    joints: str,
    config,
    params,
    *,
    seed: int = 0,
    runs: int = 30,
    timing_pass: bool = True,
    refine=None,
    adapt=None,
    person=None,
) -> TrackingRun:
    """``runs`` runs of the tracker on test sequence ``seq`` in ONE vmapped call
    (`tracker.track_sequence`) from the 2D observations of joint set ``joints`` ("all",
    "3" or a comma list) seen from ``view`` ("lateral", "frontal").

    model: the ActionModel; seq: a `datasets.TestSequence` (joints (T,15,3) m; missing
    joints NaN, never observed nor scored; at another rate than the model's it is
    resampled to it first, `at_model_rate`);
    config/params: TrackerConfig and TrackerParams; key ``jax.random.PRNGKey(seed)``, so a
    cell of an experiment and ``aspace-jax track --seed`` give the same runs.  refine: a
    `refine.RefineConfig`; with steps > 0 each frame's estimate is also refined by
    gradient steps on its log-posterior (`refine.run_refined`, a post-hoc
    smoothing of the output, not a change to the filter).  adapt: a
    `calibration.AdaptConfig`; with steps > 0 the runs learn the subject's posture offset
    online (`calibration.track_sequence_adaptive`; the row gains ``adapt_steps`` and
    ``offset_norm``, the mean norm of the final offsets).  person: a `person.PersonConfig`
    (`person.track_sequence`, a model with a person prior; the row gains
    ``person_obs_std`` and ``offset_norm``).  -> `TrackingRun`.
    """

    ids = body.parse_joint_set(joints)
    key = jax.random.PRNGKey(int(seed))
    seq = at_model_rate(model, seq)
    adaptive = adapt is not None and int(adapt.steps) > 0
    _check_person(person, adaptive, refine)
    res, offsets, seconds, compiled, compile_s = _timed_call(
        key, model, seq, view, ids, config, params, runs, adapt if adaptive else None, person
    )
    row = run_row(seq, view, joints, config, runs, res)
    if person is not None or adaptive:
        row.update(
            {"person_obs_std": float(person.obs_std)} if person is not None else {"adapt_steps": int(adapt.steps)},
            offset_norm=float(np.mean(np.linalg.norm(offsets, axis=-1))),
        )
    timing = call_timing(seconds, compiled, compile_s, timing_pass, int(len(res.frames)), runs)
    if refine is not None and int(refine.steps) > 0:
        _, res = run_refined(key, model, seq.joints, view, ids, config, params, runs=runs, refine=refine)
        row.update(refined_row(int(refine.steps), res.summary))
    return TrackingRun(row, res, timing)


def _timed_call(key, model, seq, view, ids, config, params, runs, adapt, person):
    """The one tracking call of `track_test_sequence`, its compile events counted:
    with ``person`` `person.track_sequence`, else with ``adapt`` (steps > 0)
    `calibration.track_sequence_adaptive`, else `tracker.track_sequence`.
    -> (TrackResult, the runs' final offsets (R,36) or None, seconds, whether it
    compiled anything, compile seconds `_Compiles.seconds`)."""

    offsets = None
    with _compile_count() as compiles:
        t0 = time.perf_counter()
        if person is not None:
            res, offsets = _track_person(key, model, seq, view, ids, config, params, runs, person)
        elif adapt is not None:
            res, offsets = track_sequence_adaptive(
                key, model, seq.joints, view, ids, config, params, runs=runs, adapt=adapt
            )
        else:
            res = track_sequence(key, model, seq.joints, view, ids, config, params, runs=runs)
        seconds = time.perf_counter() - t0
    return res, offsets, seconds, len(compiles) > 0, compiles.seconds


def run_row(seq, view: str, joints: str, config, runs: int, res) -> dict:
    """The Table 6.3 entry of one tracked test sequence (`TrackingRun.row`, without the
    adapt, person and refinement fields): the cell, the errors of ``res.summary``
    (eq. 6.1, mm), draws_per_accept (predictions drawn per accepted particle, fig. 6.5b;
    also under its old name ``acceptance``), bound hits (the share of slots left rejected
    when a frame's redraws were spent) and bound frames (the share of frames with any),
    frames, and the joints scored and the source
    rate when there is something to say (`scoring`, `at_model_rate`)."""

    s = res.summary
    row = {
        "sequence": seq.name,
        "view": view,
        "joints": joints,
        "tracker": str(config.variant),
        "particles": int(config.n_particles),
        "runs": int(runs),
        "mean_mm": s.mean,
        "max_mm": s.max,
        "min_mm": s.min,
        "std_mm": s.std,
        "estimate_std_mm": s.estimate_std,
        "draws_per_accept": float(np.mean(res.outputs.draws_per_accept)),
        "bound_hits": float(np.mean(res.outputs.hit_bound)),
        "bound_frames": float(np.mean(np.asarray(res.outputs.hit_bound) > 0)),
        "frames": int(len(res.frames)),
    }
    row["acceptance"] = row["draws_per_accept"]  # its name before 0.2, kept one release for old readers
    row.update(scoring(seq.joints, res.frames))
    if getattr(seq, "resampled_from_fps", None) is not None:
        row["resampled_from_fps"] = float(seq.resampled_from_fps)
    return row


def call_timing(seconds: float, compiled: bool, compile_s: float, timing_pass: bool, n_frames: int, runs: int) -> dict:
    """`TrackingRun.timing` of one tracking call of ``seconds``: when it ``compiled``
    and ``timing_pass`` is set, ``compile_s`` of them were compiling and the rest
    executing (one call: its compile events split it).  Per frame over ``n_frames`` (at
    least 1), and per run over ``runs``."""

    split = compiled and timing_pass
    steady = max(seconds - compile_s, 0.0) if split else seconds
    n = max(n_frames, 1)
    return {
        "seconds": seconds,
        "compiled": bool(compiled),
        "steady_s": steady,
        "compile_s": min(compile_s, seconds) if split else None,
        "ms_per_frame": 1000.0 * steady / n,
        "ms_per_frame_per_run": 1000.0 * steady / n / runs,
    }


def refined_row(steps: int, summary) -> dict:
    """The refinement's fields of `TrackingRun.row`: refine_steps and the refined
    estimates' errors (``summary`` of `refine.run_refined`'s result, mm)."""

    return dict(
        refine_steps=steps,
        refined_mean_mm=summary.mean,
        refined_max_mm=summary.max,
        refined_min_mm=summary.min,
        refined_std_mm=summary.std,
        refined_estimate_std_mm=summary.estimate_std,
    )


def unobserved_frames(res) -> np.ndarray:
    """Indices (into the test sequence) of the tracked frames that had no valid
    observation in some run (`StepOutput.observed` False): their estimates are the
    motion prior's prediction alone.  res: a TrackResult (`TrackingRun.result`).  -> (K,) int."""
    observed = getattr(res.outputs, "observed", None)
    if observed is None:
        return np.zeros(0, int)
    observed = np.asarray(observed).reshape(-1, len(res.frames))
    return np.asarray(res.frames)[~observed.all(axis=0)]
