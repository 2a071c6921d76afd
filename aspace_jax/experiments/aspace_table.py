"""Explained variance and reconstruction error of the walking aSpace vs b (thesis §6.3.3,
fig. 6.4a)."""

from __future__ import annotations

from typing import Sequence

import jax
import numpy as np

from aspace_jax import aspace, body


# one compilation serves every b (b is traced, see `aspace.reconstruction_error_mm`)
_errors_mm = jax.jit(aspace.reconstruction_error_mm)


def reconstruction_table(cycles: Sequence[np.ndarray], bs: Sequence[int] = tuple(range(1, 13))) -> dict:
    """For each b, the variance kept (eq. 4.7) and the mean reconstruction error (eq. 6.1).

    cycles: performances, each joints (T_i,15,3) in the performance frame.  The aSpace is
    fitted on all their postures; each performance is reconstructed with its own mean
    limb lengths and its own pelvis trajectory, and the reference is FK of its own ψ with
    those lengths (so the limb-length averaging does not count as aSpace error).
    Returns ``{"b": [...], "explained": [...] (fractions), "error_mm": [...] (mean over
    postures), "per_cycle_mm": [[...] per b] (mean per performance, for box plots),
    "postures": M, "cycles": P}``.
    """
    if len(cycles) == 0:
        raise ValueError("cycles: need at least one performance")
    joints = np.concatenate([np.asarray(c) for c in cycles])
    owner = np.concatenate([np.full(len(c), i) for i, c in enumerate(cycles)])
    psi = np.asarray(body.directions(joints))
    lengths = np.stack([np.asarray(body.limb_lengths(c)) for c in cycles])[owner]
    root = joints[:, body.PELVIS]
    full = aspace.fit(psi, b=max(bs))
    curve = np.asarray(aspace.explained_curve(full))
    out = {"b": [], "explained": [], "error_mm": [], "per_cycle_mm": [],
           "postures": int(len(psi)), "cycles": len(cycles)}
    counts = np.bincount(owner)
    for b in bs:
        err = np.asarray(_errors_mm(full, psi, lengths, root, int(b)))
        out["b"].append(int(b))
        out["explained"].append(float(curve[b - 1]))
        out["error_mm"].append(float(err.mean()))
        out["per_cycle_mm"].append([float(v) for v in np.bincount(owner, weights=err) / counts])
    return out
