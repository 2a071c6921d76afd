"""Explained variance and reconstruction error of the walking aSpace vs b (thesis §6.3.3,
fig. 6.4a)."""

from __future__ import annotations

from typing import Sequence

import jax.numpy as jnp
import numpy as np

from aspace_jax import aspace, body


def reconstruction_table(cycles: Sequence[np.ndarray], bs: Sequence[int] = tuple(range(1, 13))) -> dict:
    """For each b, the variance kept (eq. 4.7) and the mean reconstruction error (eq. 6.1).

    cycles: performances, each joints (T_i,15,3) in the performance frame.  The aSpace is
    fitted on all their postures; each performance is reconstructed with its own mean
    limb lengths and its own pelvis trajectory.  Returns ``{"b": [...],
    "explained": [...] (fractions), "error_mm": [...] (mean over postures),
    "per_cycle_mm": [[...] per b] (mean per performance, for box plots),
    "postures": M, "cycles": P}``.
    """
    if len(cycles) == 0:
        raise ValueError("cycles: need at least one performance")
    psis = [np.asarray(body.directions(c)) for c in cycles]
    lengths = [np.asarray(body.limb_lengths(c)) for c in cycles]
    roots = [np.asarray(c[:, body.PELVIS]) for c in cycles]
    full = aspace.fit(np.concatenate(psis), b=max(bs))
    curve = np.asarray(aspace.explained_curve(full))
    out = {"b": [], "explained": [], "error_mm": [], "per_cycle_mm": [],
           "postures": int(sum(len(p) for p in psis)), "cycles": len(cycles)}
    for b in bs:
        sp = aspace.truncate(full, b)
        per = [np.asarray(aspace.reconstruction_error_mm(sp, jnp.asarray(p), L, r)) for p, L, r in zip(psis, lengths, roots)]
        allerr = np.concatenate(per)
        out["b"].append(int(b))
        out["explained"].append(float(curve[b - 1]))
        out["error_mm"].append(float(allerr.mean()))
        out["per_cycle_mm"].append([float(e.mean()) for e in per])
    return out
