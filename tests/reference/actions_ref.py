"""Plain NumPy references of the frame rules of models of several actions
(`action_model.combine`, segments) and of playback rates.

They never call the function they check: frames, windows and positions are worked out by
loops over the actions' (start, length, cyclic) and linear interpolation by hand."""

import math

import numpy as np


def segs_of(lengths, cyclic):
    """The actions laid end to end: (start, length, cyclic) per action."""
    out, s = [], 0
    for L, c in zip(lengths, cyclic):
        out.append((s, L, bool(c)))
        s += L
    return out


def seg_of(i, segs):
    """The (start, length, cyclic) of frame i's action."""
    for s, L, c in segs:
        if s <= i < s + L:
            return s, L, c
    raise IndexError(i)


def ref_offset(i, k, segs):
    """Frame i moved by k whole frames inside its action: wrapped (cyclic) or clamped."""
    s, L, c = seg_of(i, segs)
    loc = i - s + k
    return s + (loc % L if c else min(max(loc, 0), L - 1))


def ref_interp(x, i, off, segs):
    """x at frame i moved by a real offset inside i's action, by hand: wrapped position
    for a cyclic action, clamped to [0, L−1] otherwise, then linear interpolation."""
    s, L, c = seg_of(i, segs)
    p = (i - s) + off
    if not c:
        p = min(max(p, 0.0), L - 1.0)
    lo = math.floor(p)
    w = p - lo
    if c:
        a, b_ = lo % L, (lo + 1) % L
    else:
        a, b_ = lo, min(lo + 1, L - 1)
    x = np.asarray(x)
    return (1 - w) * x[s + a] + w * x[s + b_]


def ref_nearest(i, off, segs):
    """The frame nearest the position reached (ties to the later frame)."""
    s, L, c = seg_of(i, segs)
    p = (i - s) + off
    if not c:
        p = min(max(p, 0.0), L - 1.0)
    lo = math.floor(p)
    j = lo if p - lo < 0.5 else lo + 1
    return s + (j % L if c else min(j, L - 1))


def maha(x, y, eig):
    """Mahalanobis distance with diagonal eigenvalues eig."""
    return float(np.sqrt(np.sum((np.asarray(x) - np.asarray(y)) ** 2 / eig)))
