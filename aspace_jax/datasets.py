"""Training and test material from the data folder (or the synthetic walker): the trials
of an action per the catalogue (configs/cmu.toml), loaded and cut into cycles."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from aspace_jax import synthetic
from aspace_jax.data import data_dir


class Cycles(NamedTuple):
    """Performances of one action: ``joints[i]`` (T_i,15,3) m in the performance frame of
    its trial, ``trial[i]`` the trial id, ``subject[i]`` the subject id."""

    joints: list
    trial: list
    subject: list
    source: str  # "cmu:<folder>" or "synthetic"


def load_trials(trials, root: Path):
    """Motions of the given trial ids from the data folder ``root``."""
    from aspace_jax.mocap import catalogue, load

    return [load(catalogue.trial_path(root, t)) for t in trials]


def action_cycles(action: str = "walk", data: str | Path | None = None, split: str = "train",
                  synthetic_fallback: bool = False, min_cycles: int = 1) -> Cycles:
    """All cycles of the catalogue's ``split`` trials of ``action``.

    ``data``: the data folder (else ``$ASPACE_DATA``, else ``../shared/data``).  With
    ``synthetic_fallback`` and no folder found, synthetic walkers stand in (source says so).
    """
    from aspace_jax.mocap import catalogue, cycle_performances

    root = data_dir(data, required=not synthetic_fallback)
    if root is None:
        motions = synthetic.walker(seed=0, n_subjects=4, n_cycles=4, trials_per_subject=2)
        source = "synthetic"
        subj = [m.name.split("_")[1] for m in motions]
    else:
        cat = catalogue.load()
        ids = cat.trials(action=action, split=split)
        if not ids:
            raise ValueError(f"catalogue: no trials of action {action!r} in split {split!r}")
        motions = load_trials(ids, root)
        source = f"cmu:{root}"
        subj = [m.name.split("_")[0] for m in motions]
    out = Cycles([], [], [], source)
    for m, s in zip(motions, subj):
        for joints in cycle_performances(m)[0]:
            out.joints.append(np.asarray(joints))
            out.trial.append(m.name)
            out.subject.append(s)
    if len(out.joints) < min_cycles:
        raise ValueError(f"action {action!r}: found {len(out.joints)} cycles, need at least {min_cycles}")
    return out


class TestSequence(NamedTuple):
    """A ground-truth test sequence: joints (T,15,3) m in its own performance frame (the
    frame of its first posture, as every training cycle is in its own)."""

    joints: np.ndarray
    name: str
    trial: str
    frames: tuple  # [start, stop) in the trial
    cycles: int
    fps: float
    source: str


def test_sequence(spec: str, data: str | Path | None = None, cycles: int | None = None,
                  action: str = "walk") -> TestSequence:
    """A test sequence by catalogue name ("S1", "S2"), trial id ("16_16") or file path.

    Named sequences take their cycles from the catalogue (``cycles`` may ask for fewer);
    a trial or file gives its first ``cycles`` complete cycles (default 4, or as many as
    it has).  "synthetic" gives a held-out synthetic trial of a subject of the synthetic
    training set (the demo's fallback when no data folder is found).
    """
    from aspace_jax.mocap import catalogue, cycles as find_cycles, load, to_performance_frame

    if spec.lower() == "synthetic":
        # a third trial of the first synthetic training subject (training uses its first
        # two): held out, its subject in training, as S1 is
        m = synthetic.walker(seed=0, n_subjects=1, n_cycles=4 if cycles is None else cycles, trials_per_subject=3)[2]
        seg = find_cycles(m)
        n = len(seg) if cycles is None else min(cycles, len(seg))
        a, b = seg[0][0], seg[n - 1][1]
        return TestSequence(to_performance_frame(m.joints[a:b]), "synthetic", m.name, (a, b), n, m.fps, "synthetic")
    cat = catalogue.load()
    named = {k.lower(): k for k in cat.splits.get(action, catalogue.Split((), {})).test}
    if spec.lower() in named:
        seq = cat.test_sequence(named[spec.lower()], action)
        if cycles is not None:
            if cycles < 1 or cycles > seq.n_cycles:
                raise ValueError(f"--cycles: test sequence {seq.name} has {seq.n_cycles} cycles, asked for {cycles}")
            seq = seq._replace(n_cycles=cycles)
        root = data_dir(data)
        m = load(catalogue.trial_path(root, seq.trial), fps=cat.fps)
        a, b = catalogue.test_frames(m, seq)
        return TestSequence(to_performance_frame(m.joints[a:b]), seq.name, seq.trial, (a, b), seq.n_cycles, m.fps, m.source)
    path = Path(spec)
    if not path.suffix:
        path = catalogue.trial_path(data_dir(data), spec)
    m = load(path)
    seg = find_cycles(m)
    if not seg:
        raise ValueError(f"{path}: no complete walking cycle found")
    want = 4 if cycles is None else cycles
    n = min(want, len(seg))
    if cycles is not None and n < cycles:
        raise ValueError(f"--cycles: {path} has {len(seg)} complete cycles, asked for {cycles}")
    a, b = seg[0][0], seg[n - 1][1]
    return TestSequence(to_performance_frame(m.joints[a:b]), m.name, m.name, (a, b), n, m.fps, m.source)
