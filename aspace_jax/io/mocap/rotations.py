"""Rotation matrices about the coordinate axes and their composition in a given order
(column vectors, right-handed), as the motion files write rotations: angles about x, y
and z applied one after the other."""

from __future__ import annotations

import numpy as np


def rotation(axis: str, angle):
    """Right-handed rotation about 'x', 'y' or 'z'.  angle (…,) rad -> (…,3,3)."""
    a = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    if axis == "x":
        rows = ((o, z, z), (z, c, -s), (z, s, c))
    elif axis == "y":
        rows = ((c, z, s), (z, o, z), (-s, z, c))
    elif axis == "z":
        rows = ((c, -s, z), (s, c, z), (z, z, o))
    else:  # pragma: no cover - callers validate
        raise ValueError(f"rotation axis must be x, y or z, got {axis!r}")
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def compose_extrinsic(axes, angles):
    """Rotations applied in the given order about fixed axes: R = R_n ··· R_1.

    axes: sequence of 'x'/'y'/'z'; angles (…,n) rad -> (…,3,3)."""
    angles = np.asarray(angles, dtype=np.float64)
    out = np.broadcast_to(np.eye(3), angles.shape[:-1] + (3, 3)).copy()
    for k, ax in enumerate(axes):
        out = rotation(ax, angles[..., k]) @ out
    return out
