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
    from aspace_jax.mocap import catalogue, cycles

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
        for a, b in cycles(m):
            out.joints.append(np.asarray(m.joints[a:b]))
            out.trial.append(m.name)
            out.subject.append(s)
    if len(out.joints) < min_cycles:
        raise ValueError(f"action {action!r}: found {len(out.joints)} cycles, need at least {min_cycles}")
    return out
