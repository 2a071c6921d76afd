"""Action recognition from a tracker's action posterior (several-action models).

A model of several actions (`combined.combine`) lets each particle's window belong
to any action; the weight share of each action, `StepOutput.action_posterior`, is the
tracker's posterior over actions for that frame.  The label of a frame is the action of
largest posterior averaged over the runs.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from aspace_jax.datasets import catalogue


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


def true_action(seq) -> tuple[str | None, str]:
    """The action a test sequence shows and where that is known from: (name or None,
    a phrase).  The synthetic walker walks; any other sequence takes the catalogue's
    label of its trial (None when the trial is not catalogued)."""

    if seq.source == "synthetic":
        return "walk", "the synthetic walker"
    cat = catalogue.load()
    entry = cat.entries.get(seq.trial)
    if entry is None:
        return None, f"trial {seq.trial} is not in the catalogue ({cat.source})"
    return entry.action, f"the catalogue's label of trial {seq.trial}"


def truth_note(action, truth, known: str, names) -> str | None:
    """Why a recognition has no accuracy, or None when it has one.  action: the
    sequence's action (`true_action`, None: unknown); truth: that action when it is one
    of the model's ``names``, else None; known: where the action is known from."""

    if action is None:
        return f"{known}, so there is no true action to score against"
    if truth is None:
        return f"{known} is {action!r}, not one of the model's actions ({', '.join(names)})"
    return None


def segments(frames, labels, posterior, names) -> list[dict]:
    """Runs of equal labels: [{from, to (frames, inclusive), label (name), frames (count),
    mean_posterior (that label's mean posterior over the run)}].  frames (T,) the frame
    indices; labels (T,) int; posterior (T,A)."""

    labels = np.asarray(labels)
    out = []
    start = 0
    for t in range(1, len(labels) + 1):
        if t == len(labels) or labels[t] != labels[start]:
            k = int(labels[start])
            out.append(
                {
                    "from": int(frames[start]),
                    "to": int(frames[t - 1]),
                    "label": names[k],
                    "frames": t - start,
                    "mean_posterior": float(np.mean(posterior[start:t, k])),
                }
            )
            start = t
    return out
