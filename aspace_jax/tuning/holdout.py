"""A training subject held out of a parameter fit, which then judges it: the learnt
tracker parameters are kept only if they track that person better than the thesis
defaults (3D error, eq. 6.1), so a fit that overfits its training people is not
written (``aspace-jax fit-params --holdout``)."""

from __future__ import annotations

import numpy as np

from aspace_jax.datasets import catalogue
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.tuning import fit

#: the fewest particles the held-out comparison tracks with (a fit may run with fewer)
MIN_PARTICLES = 200


def holdout_subject(choice: str, action: str):
    """The training subject ``choice`` names among the catalogue's training trials of
    ``action`` (auto: the one with the fewest training trials, ties to the last id;
    none: None).  ValueError naming the subjects there are."""

    cat = catalogue.load()
    trials = cat.trials(action, "train")
    subjects = sorted({cat.entries[t].subject for t in trials})
    if str(choice).lower() == "none":
        return None
    if len(subjects) < 2:
        raise ValueError(
            f"the training split of {action!r} has {len(subjects)} subject(s); holding one out needs two (or none)"
        )
    if str(choice).lower() == "auto":
        count = {s: sum(cat.entries[t].subject == s for t in trials) for s in subjects}
        return min(reversed(subjects), key=lambda s: count[s])
    if choice not in subjects:
        raise ValueError(
            f"{choice!r} is not a training subject of {action!r}; expected one of {', '.join(subjects)}, auto or none"
        )
    return choice


def judge_on_holdout(
    model, subject: str, learnt, defaults, views, joint_sets, *, action: str, data=None, runs: int, particles: int, seed
) -> dict:
    """The 3D error (eq. 6.1, mm) of the learnt and the default parameters on the held-out
    subject's training trials of ``action``, PFT with max(particles, `MIN_PARTICLES`)
    particles and ``runs`` runs, the fit's views × joint sets, the same keys for both
    (`fit.compare_params`), frame-weighted over the trials.  -> {learnt_mm,
    defaults_mm, selected: "learnt" | "defaults", cells}."""

    cat = catalogue.load()
    seqs = [
        q
        for t in cat.trials(action, "train")
        if cat.entries[t].subject == subject
        for q in datasets.trial_sequences(t, data)
    ]
    cells = [("pft", v, j) for v in views for j in joint_sets]
    rows, w = [], []
    for q in seqs:
        rows.append(
            fit.compare_params(
                model, q, defaults, learnt, cells, runs=runs, particles=max(particles, MIN_PARTICLES), seed=seed
            )
        )
        w.append(len(q.joints))
    mean = lambda k: float(np.average([np.mean([r[c][k] for c in r]) for r in rows], weights=w))
    out = {
        "learnt_mm": mean("learnt_mm"),
        "defaults_mm": mean("thesis_mm"),
        "cells": {
            c: {k: float(np.average([r[c][k] for r in rows], weights=w)) for k in ("learnt_mm", "thesis_mm")}
            for c in rows[0]
        },
    }
    out["selected"] = "learnt" if out["learnt_mm"] < out["defaults_mm"] else "defaults"
    return out
