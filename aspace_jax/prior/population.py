"""The population prior of a person's static posture offset: what the training subjects'
offsets tell about a new person's (the tracker estimates it, `tracker.person`).

A person's offset is the part of their posture that does not change while they move: the
mean of their postures over complete cycles, where the phase cancels, against the mean of
those over the training subjects.
"""

from __future__ import annotations

import numpy as np

from aspace_jax.core import body


def subject_offsets(performances, subjects) -> dict:
    """Each subject's static posture offset: the mean of their performances' mean
    postures (every complete cycle counts once, so the phase cancels) minus the mean of
    those over subjects (every subject counts once).

    performances: list of postures (T_i,36); subjects: one id per performance.
    -> {subject: (36,) float64}, in first-seen order; the offsets sum to zero."""
    if len(performances) != len(subjects) or not len(performances):
        raise ValueError(
            f"subjects: expected one subject id per performance ({len(performances)}), got {len(subjects)}"
        )
    means = {}
    for p, s in zip(performances, subjects):
        p = np.asarray(p, np.float64)
        if p.ndim != 2 or p.shape[1] != body.N_PARAMS or not len(p):
            raise ValueError(f"performances: expected postures (T, {body.N_PARAMS}), got shape {p.shape}")
        means.setdefault(s, []).append(p.mean(axis=0))
    per_subject = {s: np.mean(v, axis=0) for s, v in means.items()}
    population = np.mean(list(per_subject.values()), axis=0)
    return {s: m - population for s, m in per_subject.items()}


#: the shrinkage targets of `prior_cov`
TARGETS = ("identity", "mirror")


def prior_cov(offsets, shrinkage: float = 0.5, target: str = "identity") -> np.ndarray:
    """Prior covariance of a new person's offset from the training subjects' offsets
    (S,36): (1 − λ)·Ĉ + λ·T with Ĉ = Σ_s o_s o_sᵀ / S and λ = ``shrinkage`` in [0, 1].
    The target T keeps every direction open to the evidence (S people span at most S − 1
    of them) and has Ĉ's trace:

    - "identity": T = (tr Ĉ / 36)·I;
    - "mirror": T = a₊·P₊ + a₋·P₋, with P± = (I ± M)/2 the projectors onto the
      mirror-invariant offsets and their complement (M = `body.mirror_matrix`) and
      a± = tr(P± Ĉ) / tr P±: the spread Ĉ has in each part, spread evenly within it.
      People carry themselves mostly symmetrically (a₊ > a₋), so T correlates each limb
      with its twin, and what is observed of one side informs the other.

    One subject gives no spread: ValueError; so does an unknown target."""
    o = np.asarray(offsets, np.float64)
    if o.ndim != 2 or o.shape[1] != body.N_PARAMS:
        raise ValueError(f"offsets: expected shape (S, {body.N_PARAMS}), got {o.shape}")
    if o.shape[0] < 2:
        raise ValueError(f"offsets: the spread of people needs at least 2 subjects, got {o.shape[0]}")
    if not 0.0 <= float(shrinkage) <= 1.0:
        raise ValueError(f"shrinkage: expected a fraction in [0, 1], got {shrinkage}")
    if target not in TARGETS:
        raise ValueError(f"target: expected one of {list(TARGETS)}, got {target!r}")
    C = o.T @ o / o.shape[0]
    lam = float(shrinkage)
    if target == "identity":
        T = np.trace(C) / body.N_PARAMS * np.eye(body.N_PARAMS)
    else:
        M = body.mirror_matrix()
        parts = [(np.eye(body.N_PARAMS) + sign * M) / 2 for sign in (1.0, -1.0)]
        T = sum(np.trace(P @ C) / np.trace(P) * P for P in parts)
    return (1.0 - lam) * C + lam * T
