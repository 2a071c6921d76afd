"""Action recognition from a tracker's action posterior (several-action models).

A model of several actions (`combined.combine`) lets each particle's window belong
to any action; the weight share of each action, `StepOutput.action_posterior`, is the
tracker's posterior over actions for that frame.  The label of a frame is the action of
largest posterior averaged over the runs.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Recognition(NamedTuple):
    """posterior: (T,A) mean action posterior over runs;  labels: (T,) int, its argmax;
    names: the A action names;  accuracy: () share of frames labelled ``truth`` (None
    without a truth);  switch: () first frame from which the label stays the last
    frame's label (the frame the tracker settles on its final action)."""

    posterior: np.ndarray
    labels: np.ndarray
    names: tuple
    accuracy: float | None
    switch: int


def recognise(action_posterior, names, truth=None) -> Recognition:
    """Labels from `StepOutput.action_posterior` (R,T,A) or (T,A).

    truth: None, an action name for every frame, or a (T,) sequence of names (a
    transition).  ValueError when a true name is not one of ``names``."""
    post = np.asarray(action_posterior, float)
    if post.ndim == 3:
        post = post.mean(axis=0)
    if post.ndim != 2 or post.shape[1] != len(names):
        raise ValueError(f"action_posterior: expected (T, {len(names)}) or (R, T, {len(names)}), got {post.shape}")
    labels = np.argmax(post, axis=1)
    acc = None
    if truth is not None:
        want = [truth] * len(labels) if isinstance(truth, str) else list(truth)
        if len(want) != len(labels):
            raise ValueError(f"truth: expected {len(labels)} labels, got {len(want)}")
        bad = sorted({w for w in want if w not in names})
        if bad:
            raise ValueError(f"truth: action(s) {bad} not in the model's actions {list(names)}")
        idx = np.asarray([list(names).index(w) for w in want])
        acc = float(np.mean(labels == idx)) if len(idx) else float("nan")
    changed = np.flatnonzero(labels != labels[-1]) if len(labels) else np.zeros(0, int)
    switch = int(changed[-1] + 1) if len(changed) else 0
    return Recognition(post, labels, tuple(names), acc, switch)


def switch_delay(labels, names, after: str, at: int):
    """Frames from a true transition at frame ``at`` (into ``after``) to the first frame
    from which every label is ``after``; None when it never settles.  labels (T,) int."""
    labels = np.asarray(labels)
    k = list(names).index(after)
    for t in range(int(at), len(labels)):
        if np.all(labels[t:] == k):
            return t - int(at)
    return None
