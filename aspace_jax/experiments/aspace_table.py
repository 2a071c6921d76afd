"""Explained variance and reconstruction error of the walking aSpace vs b (thesis §6.3.3,
fig. 6.4a)."""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax import aspace, body


@jax.jit
def _errors_mm(space: aspace.ASpace, psi, lengths, root, b):
    """Per-posture reconstruction error (eq. 6.1, mm) keeping the first b dimensions.
    psi (M,36), lengths (M,12), root (M,3), b traced int -> (M,)."""
    # zeroing the trailing coordinates equals truncating the basis, and compiles once for all b
    keep = jnp.arange(space.b) < b
    x = jnp.where(keep, aspace.project(space, psi), 0.0)
    ref = body.forward(psi, lengths, root)
    rec = body.forward(aspace.reconstruct(space, x), lengths, root)
    return 1000.0 * jnp.mean(jnp.linalg.norm(rec - ref, axis=-1), axis=-1)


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
