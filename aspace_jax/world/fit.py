"""How well the motion found fits the keypoints, frame by frame: the flag that says when a
keypoint track has lost the person.

A track always returns a skeleton, also where it no longer stands on the person (a walker
who turned round, a detector that jumped to someone else, a motion the model does not
know): the particles then fit the keypoints far worse than before, and the
log-likelihood says so.  With the keypoint likelihood's mean over the keypoints
(`keypoint_likelihood`), D_t = −log_lik_t / γ is the distance per keypoint, in metres at
the person's depth, that the particles' average fit implies.  A frame is flagged when
the trailing mean of D over ``window_s`` exceeds ``ratio`` times the sequence's own
good fit, the ``quantile`` of D over its frames: what a good fit is depends on the
detector's noise and the camera, so the sequence is its own reference, and a low
quantile keeps it a good fit when the track is lost for most of the sequence (a track
that never recovers after a jump made the median itself a lost fit).  Frames without
keypoints are neither scored nor flagged.  A sequence lost from its start is not
flagged by this rule; its median D is reported for that.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

#: a frame is flagged when its trailing fit distance exceeds this many times the good fit
RATIO = 3.0
#: the quantile of the sequence's fit distances that stands for its good fit
QUANTILE = 0.2
#: seconds of the trailing mean
WINDOW_S = 0.25


class Fit(NamedTuple):
    """distance: (T,) D_t in metres (NaN where there is no log-likelihood: the start
    search's frames and frames without keypoints); flagged: (T,) bool; median: () the
    median D over the scored frames; good: () their ``quantile`` of D, the reference of
    the flags (both NaN when no frame is scored)."""

    distance: np.ndarray
    flagged: np.ndarray
    median: float
    good: float


def keypoint_fit(
    log_lik, gamma, fps: float, ratio: float = RATIO, quantile: float = QUANTILE, window_s: float = WINDOW_S
) -> Fit:
    """The per-frame fit and flags of a keypoint track (module docstring).

    log_lik: (T,) the track's log mean weights (NaN where none); gamma: the likelihood's
    γ (1/m); fps: the frames' rate.  -> `Fit`.  The trailing mean over n =
    round(window_s·fps) frames is taken over the scored frames among the last n."""
    ll = np.asarray(log_lik, float)
    D = -ll / float(gamma)
    scored = np.isfinite(D)
    if not scored.any():
        return Fit(D, np.zeros(D.shape, bool), float("nan"), float("nan"))
    n = max(1, int(round(float(window_s) * float(fps))))
    # trailing sums over the scored frames of the last n (a frame without keypoints
    # neither adds to the mean nor counts in it)
    c = np.concatenate([[0.0], np.cumsum(np.where(scored, D, 0.0))])
    k = np.concatenate([[0], np.cumsum(scored)])
    t = np.arange(len(D)) + 1
    lo = np.maximum(t - n, 0)
    count = k[t] - k[lo]
    trailing = np.where(count > 0, (c[t] - c[lo]) / np.maximum(count, 1), np.nan)
    good = float(np.quantile(D[scored], float(quantile)))
    flagged = scored & (trailing > float(ratio) * good)
    return Fit(D, flagged, float(np.median(D[scored])), good)


def flagged_runs(flags) -> list[tuple[int, int]]:
    """The flagged frames as (first, last) runs of consecutive frames.  flags (T,) bool."""
    f = np.asarray(flags, bool)
    edges = np.flatnonzero(np.diff(np.concatenate([[False], f, [False]]).astype(int)))
    return [(int(a), int(b) - 1) for a, b in zip(edges[0::2], edges[1::2])]
