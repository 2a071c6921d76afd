"""Host-side (NumPy) helpers for the learning and file-reading code that runs outside
JAX: unit vectors, interpolation in time and a moving average.  Traced code uses
`action_model.normalise` and `body.normalise_limbs`."""

from __future__ import annotations

import numpy as np


def unit(v, eps: float = 0.0, fill: float = 0.0) -> np.ndarray:
    """v / ‖v‖ over the last axis; ``fill`` (0, or NaN to mark a missing direction) where
    ‖v‖ ≤ ``eps``.  v (…,k) -> (…,k)."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > eps, v / np.where(n > eps, n, 1.0), fill)


def lerp(x, i0, i1, w) -> np.ndarray:
    """Linear interpolation along the first (frame) axis, in float64: (1−w)·x[i0] + w·x[i1].
    x (T,…); i0, i1 (n,) frame indices; w (n,) weights in [0, 1] -> (n,…).  The one
    resampling in time by a fraction of a frame (a motion to another frame rate, an
    action model to another rate); the performances of an action are resampled to F
    frames by a natural cubic spline instead (`sync.resample`, eq. 4.10)."""
    x = np.asarray(x, float)
    w = np.reshape(w, (-1,) + (1,) * (x.ndim - 1))
    return (1.0 - w) * x[i0] + w * x[i1]


def odd_window(seconds: float, fps: float) -> int:
    """The odd number of frames nearest ``seconds`` at ``fps`` (at least 1): an odd
    window has a middle frame, so an average over it is centred."""
    return max(1, int(round(seconds * fps)) | 1)


def moving_average(signal, width: int) -> np.ndarray:
    """Centred moving average over an odd ``width`` of frames, the edge values held.
    (T,) -> (T,).  Width 1 returns the signal."""
    signal = np.asarray(signal, float)
    if width <= 1:
        return signal
    if width % 2 == 0:
        raise ValueError(f"width: expected an odd number of frames, got {width}")
    padded = np.pad(signal, width // 2, mode="edge")
    return np.convolve(padded, np.ones(width) / width, mode="valid")
