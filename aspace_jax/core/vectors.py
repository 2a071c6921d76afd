"""Unit vectors on the host (NumPy), for the learning and file-reading code that runs
outside JAX; traced code uses `action_model.normalise` and `body.normalise_limbs`."""

from __future__ import annotations

import numpy as np


def unit(v, eps: float = 0.0, fill: float = 0.0) -> np.ndarray:
    """v / ‖v‖ over the last axis; ``fill`` (0, or NaN to mark a missing direction) where
    ‖v‖ ≤ ``eps``.  v (…,k) -> (…,k)."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > eps, v / np.where(n > eps, n, 1.0), fill)
