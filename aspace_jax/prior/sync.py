"""Synchronisation of a training set by dense matching (thesis §4.3, eq. 4.10-4.23).

Every performance, already projected into the aSpace, is resampled by a natural cubic
spline to a common number of frames F (eq. 4.10). Two performances x_n, x_m are then
matched through a Disparity Space Image (DSI) trellis: the cost of matching frame p of
x_n with frame p+d of x_m is E(p, d) = |x_n(p) - x_m(p+d)|² (eq. 4.18), and the
time-disparity function Δ(p) minimises Σ E(p, Δ(p)) + µ Σ |Δ(p+1) - Δ(p)| (eq. 4.16,
4.19) under |Δ(p+1) - Δ(p)| <= 1 (eq. 4.17) and Δ(0) = Δ(F-1) = 0 (eq. 4.13, 4.21). The
pattern performance is the one with the least total distance to the others (eq. 4.23)
and everything is warped onto it (eq. 4.22).

Conventions shared with the NumPy reference (``tests/reference/sync_ref.py``):

* Disparities run over -D <= d <= D; E is +inf where p+d falls outside [0, F).
* Recurrence (eq. 4.20): S(0, 0) = E(0, 0), S(0, d != 0) = +inf, and
  S(p, d) = E(p, d) + min(S(p-1, d), S(p-1, d-1) + µ, S(p-1, d+1) + µ).
* Tie-break: the three candidates are compared in the order k = 0, k = -1, k = +1 with
  a strict ``<``, so on a tie k = 0 wins, then k = -1 (predecessor d-1), then k = +1.
  The backtrack (eq. 4.21) follows d(p-1) = d(p) + K(p, d(p)) from d(F-1) = 0.
* D >= F is allowed. A path that leaves d = 0 and must return to it can never reach
  |d| > (F-1)/2, so the trellis is cut to D_eff = min(D, (F-1)//2) with no change in
  path or cost.

Defaults: the thesis gives no values for µ or D. ``DEFAULT_MAX_DISPARITY = None``
leaves the disparity bounded only by the slope constraint (the cheapest choice for the
batched kernel, and what walking cycles need); ``DEFAULT_MU`` is set against the scale of
E on real walking cycles in a 16-D aSpace (see the module constant).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

#: µ of eq. 4.16, in units of squared aSpace distance per unit change of Δ. Between CMU
#: walking cycles in a 16-D aSpace the mean E per frame is about 0.3 after linear
#: resampling; µ = 0.01 (3% of that) smooths Δ and settles near-ties while keeping almost
#: all of the gain of µ = 0 (mean squared distance to the pattern 0.866 times the
#: linear baseline, against 0.864 with µ = 0); µ >= 1 freezes Δ at 0 on that data.
DEFAULT_MU = 0.01
#: D of eq. 4.18; None means unbounded (|Δ| <= (F-1)/2 through the slope constraint).
DEFAULT_MAX_DISPARITY: int | None = None
#: pairs handled by one block of :func:`pairwise_costs` (bounds memory to about
#: chunk · (2 D_eff + 1) floats for the trellis carry).
DEFAULT_CHUNK = 4096
#: the all-pairs trellis is split into this many scans over p, each as wide as the
#: reachable diamond |d| <= min(p, F-1-p) needs (about halves the work for D ~ F/2).
DEFAULT_SEGMENTS = 16


class Alignment(NamedTuple):
    """Result of :func:`dsi`: ``disparity`` Δ(p) (F,) int32 and ``cost`` D_{n,m} (eq. 4.16)."""

    disparity: jax.Array
    cost: jax.Array


class SyncResult(NamedTuple):
    """Result of :func:`synchronise`.

    pattern: index n* of the time pattern (eq. 4.23); aligned: (P, F, b) every
    performance warped onto the pattern (eq. 4.22, eq. 4.24); disparity: (P, F) int32;
    costs: (P, P) D_{n,m}, row n = reference n.
    """

    pattern: int
    aligned: jax.Array
    disparity: jax.Array
    costs: jax.Array


# --------------------------------------------------------------------------- checks


def _is_traced(x) -> bool:
    return isinstance(x, jax.core.Tracer)


def _as_float_array(name: str, x, ndim: int, what: str, host: bool = False):
    """Checked real array: a jax array, or a NumPy one with ``host`` (tracers pass through
    with the shape checks only). Checks run in NumPy so that sequences of many different
    lengths do not each compile a device op."""
    traced = _is_traced(x)
    if traced:
        arr = x
    else:
        try:
            arr = np.asarray(x)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name}: expected a numeric array of shape {what}") from exc
    if arr.ndim != ndim:
        raise ValueError(f"{name}: expected shape {what}, got an array of shape {tuple(arr.shape)}")
    if not jnp.issubdtype(arr.dtype, jnp.floating):
        if not (jnp.issubdtype(arr.dtype, jnp.integer) or arr.dtype == jnp.bool_):
            raise ValueError(f"{name}: expected a real numeric array, got dtype {arr.dtype}")
        arr = arr.astype(jnp.result_type(float))
    if any(s == 0 for s in arr.shape):
        raise ValueError(f"{name}: expected shape {what} with no empty axis, got {tuple(arr.shape)}")
    if traced:
        return arr
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite values, found NaN or inf")
    return arr if host else jnp.asarray(arr)


def _check_disparity(max_disparity) -> int | None:
    if max_disparity is None:
        return None
    if isinstance(max_disparity, bool) or not isinstance(max_disparity, (int, np.integer)):
        raise ValueError(f"max_disparity: expected a non-negative int or None, got {max_disparity!r}")
    if max_disparity < 0:
        raise ValueError(f"max_disparity: expected a non-negative int or None, got {max_disparity}")
    return int(max_disparity)


def _check_mu(mu, dtype) -> jax.Array:
    if not _is_traced(mu):
        m = np.asarray(mu)
        if m.ndim != 0 or not np.issubdtype(m.dtype, np.number):
            raise ValueError(f"mu: expected a non-negative scalar, got {mu!r}")
        if not np.isfinite(m) or m < 0:
            raise ValueError(f"mu: expected a finite non-negative scalar, got {mu!r}")
    return jnp.asarray(mu, dtype=dtype)


def _check_int(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name}: expected an int >= {minimum}, got {value!r}")
    return int(value)


def effective_disparity(max_disparity: int | None, n_frames: int) -> int:
    """D_eff = min(D, (F-1)//2): the widest |Δ| a path from Δ(0)=0 back to Δ(F-1)=0 reaches."""
    half = max(n_frames - 1, 0) // 2
    return half if max_disparity is None else min(int(max_disparity), half)


# --------------------------------------------------------------------------- resampling


@jax.jit
def natural_cubic_spline(knots, values, at, n_knots=None) -> jax.Array:
    """Natural cubic spline through (knots, values), evaluated at ``at`` (eq. 4.10).

    knots (T,) strictly increasing, values (T, b), at (n,) -> (n, b). n_knots () int: the
    spline goes through the first n_knots knots only (default T; may be traced, so
    sequences padded to one length vmap under one static shape). Outside the knots the end
    cubics are extended; one knot gives a constant, two a straight line.
    """
    knots = jnp.asarray(knots)
    values = jnp.asarray(values)
    dt = jnp.result_type(knots.dtype, values.dtype, jnp.asarray(at).dtype, float)
    knots, values, at = knots.astype(dt), values.astype(dt), jnp.asarray(at, dt)
    T = knots.shape[0]
    n = T if n_knots is None else jnp.asarray(n_knots, jnp.int32)
    k = jnp.arange(T)
    h = jnp.diff(knots)  # (T-1,)
    slope = jnp.diff(values, axis=0) / h[:, None]  # (T-1, b)
    # Second derivatives M: h_{k-1} M_{k-1} + 2 (h_{k-1} + h_k) M_k + h_k M_{k+1} =
    # 6 (slope_k - slope_{k-1}) for interior knots 1 <= k <= n-2. Every other row is an
    # identity row with zero right-hand side: it pins the natural end conditions
    # M_0 = M_{n-1} = 0 and keeps the padding out of the solve.
    interior = (k >= 1) & (k <= n - 2)
    zero = jnp.zeros((1,), dt)
    h_lo = jnp.concatenate([zero, h])  # h_{k-1}
    h_hi = jnp.concatenate([h, zero])  # h_k
    dl = jnp.where(interior, h_lo, 0.0)
    du = jnp.where(interior, h_hi, 0.0)
    d = jnp.where(interior, 2.0 * (h_lo + h_hi), 1.0)
    zrow = jnp.zeros((1,) + values.shape[1:], dt)
    rhs = 6.0 * (jnp.concatenate([slope, zrow]) - jnp.concatenate([zrow, slope]))
    rhs = jnp.where(interior[:, None], rhs, 0.0)
    M = lax.linalg.tridiagonal_solve(dl, d, du, rhs)  # (T, b)

    last = jnp.maximum(n - 1, 0)
    seg = jnp.clip(jnp.searchsorted(knots, at, side="right") - 1, 0, jnp.maximum(n - 2, 0))
    nxt = jnp.minimum(seg + 1, last)
    t0, t1 = knots[seg], knots[nxt]
    # With one knot seg = nxt: a safe width and c = 0 return that knot's value exactly.
    one = nxt == seg
    width = jnp.where(one, 1.0, t1 - t0)[:, None]
    c = jnp.where(one, 0.0, at - t0)[:, None] / width
    a = 1.0 - c
    cubic = (a * a * a - a) * M[seg] + (c * c * c - c) * M[nxt]
    return a * values[seg] + c * values[nxt] + cubic * (width * width) / 6.0


@partial(jax.jit, static_argnames=("n_frames",))
def _spline_batch(y: jax.Array, lengths: jax.Array, n_frames: int) -> jax.Array:
    """Natural cubic splines through knots 0..T_i-1 of each y[i] (P, T, b) with T_i =
    lengths[i] (P,), sampled at F uniform points from the first to the last knot ->
    (P, F, b) (eq. 4.10)."""
    T = y.shape[1]
    dt = y.dtype
    # s = f (T_i - 1) / (F - 1) split into whole and fractional knots in integers: a frame
    # that falls on a knot lands on it exactly (XLA may turn the float division into a
    # multiply by the reciprocal fused with later subtractions, which is off by an ulp).
    num = jnp.arange(n_frames, dtype=jnp.int32)[None, :] * (lengths[:, None] - 1)  # (P, F)
    den = max(n_frames - 1, 1)
    s = (num // den).astype(dt) + (num % den).astype(dt) / den
    spline = jax.vmap(natural_cubic_spline, in_axes=(None, 0, 0, 0))
    return spline(jnp.arange(T, dtype=dt), y, s, lengths)


def resample(x, n_frames: int) -> jax.Array:
    """Natural cubic spline resampling (eq. 4.10): x (T, b) -> (F, b) on F uniform points
    from the first to the last sample. T = 1 repeats the sample; T = 2 is linear."""
    x = _as_float_array("x", x, 2, "(T, b)")
    n_frames = _check_int("n_frames", n_frames, 1)
    lengths = jnp.array([x.shape[0]], jnp.int32)
    return _spline_batch(x[None], lengths, n_frames)[0]


def resample_all(seqs: Sequence, n_frames: int | None = None) -> jax.Array:
    """Resample every performance seqs[i] (T_i, b) to F frames (eq. 4.10) -> (P, F, b).

    F defaults to the longest T_i, as in the thesis. One compiled call for all.
    """
    if not isinstance(seqs, (list, tuple)) or len(seqs) == 0:
        raise ValueError("seqs: expected a non-empty list of (T_i, b) arrays")
    arrs = [_as_float_array(f"seqs[{i}]", s, 2, "(T_i, b)", host=True) for i, s in enumerate(seqs)]
    b = arrs[0].shape[1]
    for i, a in enumerate(arrs):
        if a.shape[1] != b:
            raise ValueError(f"seqs[{i}]: expected b = {b} columns like seqs[0], got {a.shape[1]}")
    T = max(a.shape[0] for a in arrs)
    n_frames = T if n_frames is None else _check_int("n_frames", n_frames, 1)
    if any(_is_traced(a) for a in arrs):
        raise ValueError("seqs: expected concrete arrays (resample_all pads on the host); use resample under jit")
    dt = np.result_type(*[a.dtype for a in arrs])
    y = np.zeros((len(arrs), T, b), dt)
    for i, a in enumerate(arrs):  # host-side padding to one shape: one compiled spline call
        y[i, : a.shape[0]] = a
    lengths = np.array([a.shape[0] for a in arrs], np.int32)
    return _spline_batch(jnp.asarray(y), jnp.asarray(lengths), n_frames)


# --------------------------------------------------------------------------- one pair


@partial(jax.jit, static_argnames=("max_disparity",))
def _dsi_kernel(x_n: jax.Array, x_m: jax.Array, mu: jax.Array, max_disparity: int | None):
    """Trellis with backpointers for one pair: (F, b), (F, b) -> disparity (F,), cost ()."""
    F = x_n.shape[0]
    D = effective_disparity(max_disparity, F)
    W = 2 * D + 1
    inf = jnp.array(jnp.inf, x_n.dtype)
    # +inf padding makes E = +inf wherever p+d leaves [0, F) without a mask.
    xm_pad = jnp.pad(x_m, ((D, D), (0, 0)), constant_values=jnp.inf)

    def cost_row(p):  # E(p, -D..D)  (W,)
        win = lax.dynamic_slice_in_dim(xm_pad, p, W, axis=0)
        return jnp.sum((x_n[p] - win) ** 2, axis=-1)

    S0 = jnp.where(jnp.arange(W) == D, cost_row(0), inf)
    pad = jnp.full((1,), jnp.inf, x_n.dtype)

    def step(S, p):
        c_minus = jnp.concatenate([pad, S[:-1]]) + mu  # from d-1: k = -1
        c_plus = jnp.concatenate([S[1:], pad]) + mu  # from d+1: k = +1
        take_m = c_minus < S
        best = jnp.where(take_m, c_minus, S)
        take_p = c_plus < best
        best = jnp.where(take_p, c_plus, best)
        k = jnp.where(take_p, 1, jnp.where(take_m, -1, 0)).astype(jnp.int8)
        return cost_row(p) + best, k

    S, K = lax.scan(step, S0, jnp.arange(1, F))  # K[p-1] = K(p, .)

    def back(d, k_row):  # d(p-1) = d(p) + K(p, d(p))  (eq. 4.21)
        prev = d + k_row[d + D].astype(jnp.int32)
        return prev, prev

    _, path = lax.scan(back, jnp.int32(0), K, reverse=True)  # path[p] = d(p), p < F-1
    disparity = jnp.concatenate([path, jnp.zeros((1,), jnp.int32)])
    return disparity, S[D]


def dsi(x_n, x_m, max_disparity: int | None = DEFAULT_MAX_DISPARITY, mu=DEFAULT_MU) -> Alignment:
    """Optimal time-disparity Δ_{n,m} through the DSI trellis (eq. 4.18-4.21).

    x_n, x_m: (F, b) resampled performances; x_n is the time reference. Returns
    ``Alignment(disparity (F,) int32, cost ())`` with cost = D_{n,m} of eq. 4.16 (the
    squared distances along the path plus µ Σ|Δ(p+1) - Δ(p)|). Ties: k = 0, then -1, then +1.
    """
    x_n = _as_float_array("x_n", x_n, 2, "(F, b)")
    x_m = _as_float_array("x_m", x_m, 2, "(F, b)")
    if x_n.shape != x_m.shape:
        raise ValueError(f"x_m: expected the shape of x_n {tuple(x_n.shape)}, got {tuple(x_m.shape)}")
    max_disparity = _check_disparity(max_disparity)
    dt = jnp.result_type(x_n.dtype, x_m.dtype)
    mu = _check_mu(mu, dt)
    disparity, cost = _dsi_kernel(x_n.astype(dt), x_m.astype(dt), mu, max_disparity)
    return Alignment(disparity, cost)


def warp(x_m, disparity) -> jax.Array:
    """Warp x_m (F, b) onto its reference (eq. 4.22): out(p) = x_m(p + Δ(p)) -> (F, b).

    p + Δ(p) is clipped to [0, F) (a trellis path never leaves it).
    """
    x_m = _as_float_array("x_m", x_m, 2, "(F, b)")
    if not _is_traced(disparity):
        disparity = jnp.asarray(disparity)
    if disparity.shape != (x_m.shape[0],):
        raise ValueError(f"disparity: expected shape ({x_m.shape[0]},), got {tuple(disparity.shape)}")
    return _warp(x_m, disparity)


@jax.jit
def _warp(x_m: jax.Array, disparity: jax.Array) -> jax.Array:
    F = x_m.shape[0]
    idx = jnp.clip(jnp.arange(F) + disparity.astype(jnp.int32), 0, F - 1)
    return x_m[idx]


# --------------------------------------------------------------------------- all pairs


def _segments(n_frames: int, d_eff: int, n_segments: int) -> list[tuple[int, int, int]]:
    """Split steps p = 1..F-1 into scans (start, stop, half-width h), h covering every
    reachable-and-relevant |d| <= min(p, F-1-p, D) of the steps p-1..stop-1."""
    reach = lambda p: min(p, n_frames - 1 - p, d_eff)
    n = max(1, min(n_segments, n_frames - 1))
    bounds = np.unique(np.linspace(1, n_frames, n + 1).round().astype(int))
    segs = []
    for a, e in zip(bounds[:-1], bounds[1:]):
        segs.append((int(a), int(e), max(reach(p) for p in range(a - 1, e))))
    return segs


#: the reference axis of the all-pairs carry is padded to a multiple of this, so the
#: fused recursion over it vectorises with no remainder loop (16 float32 lanes of AVX-512,
#: two registers of AVX2).
_LANES = 16


@partial(jax.jit, static_argnames=("d_eff", "n_segments"))
def _pairwise_block(
    xm: jax.Array, sqm: jax.Array, Xn: jax.Array, sqn: jax.Array, mu: jax.Array, d_eff: int, n_segments: int
) -> jax.Array:
    """S(F-1, 0) for one block of warped sequences against every reference (eq. 4.20).

    xm: (B, F + 2 D_eff, b) the block's x_m, time axis padded with zeros; sqm: (B, F + 2 D_eff)
    their squared norms, padded with +inf; Xn: (F, b, Pn) the references; sqn: (F, Pn)
    theirs. Returns (B, Pn), entry [m, n] = D_{n,m}.

    E(p, d) = |x_n(p)|² + |x_m(p+d)|² − 2 x_n(p)·x_m(p+d): the b-dimensional part of a
    step is then one matrix product (B·(2h+1), b) @ (b, Pn), which the CPU runs as a tuned
    GEMM, and the recursion one fused loop over the carry. The +inf norms outside [0, F)
    make E = +inf there, as the padding of the direct form did. The expansion can round a
    zero distance to about −1e-7 of the norms (float32); a clamp of every E at 0 would add
    a pass to the hottest loop, so :func:`pairwise_costs` clamps the sums instead.
    """
    F, b, P = Xn.shape
    B = xm.shape[0]
    D = d_eff
    dt = Xn.dtype
    inf = jnp.array(jnp.inf, dt)
    neg2 = -2 * Xn  # the product's factor, once (a power of two: the same bits as in each step)

    def cost_rows(p, h):  # E(p, -h..h) for all (m, n): (B, 2h+1, Pn)
        win = lax.dynamic_slice_in_dim(xm, p + D - h, 2 * h + 1, axis=1)  # (B, 2h+1, b)
        sq = lax.dynamic_slice_in_dim(sqm, p + D - h, 2 * h + 1, axis=1)  # (B, 2h+1)
        cross = jnp.einsum("mwk,kn->mwn", win, neg2[p])
        return sq[:, :, None] + sqn[p][None, None, :] + cross

    # Layout: the carry is (m, d, n) with the reference n minor, so every step is one
    # fused loop whose innermost axis is contiguous for x_n(p) and a broadcast for x_m.
    S = cost_rows(0, 0)  # S(0, 0); S(0, d != 0) = inf lies outside the carry
    h_cur = 0
    pad = jnp.full((B, 1, P), inf, dt)
    for start, stop, h in _segments(F, D, n_segments):
        if h > h_cur:
            S = jnp.pad(S, ((0, 0), (h - h_cur, h - h_cur), (0, 0)), constant_values=jnp.inf)
        elif h < h_cur:
            S = S[:, h_cur - h : h_cur + h + 1]
        h_cur = h

        def step(S, p, h=h):
            c_minus = jnp.concatenate([pad, S[:, :-1]], axis=1) + mu
            c_plus = jnp.concatenate([S[:, 1:], pad], axis=1) + mu
            return cost_rows(p, h) + jnp.minimum(jnp.minimum(S, c_minus), c_plus), None

        S, _ = lax.scan(step, S, jnp.arange(start, stop))
    return S[:, h_cur, :]


@partial(jax.jit, static_argnames=("d_eff", "block"))
def _pairwise_layout(X: jax.Array, d_eff: int, block: int):
    """Blocks of warped sequences and the references, as :func:`_pairwise_block` takes them.

    Returns xm (n_blocks, block, F + 2D, b), sqm (n_blocks, block, F + 2D), Xn (F, b, Pn)
    and sqn (F, Pn), Pn = P rounded up to a multiple of ``_LANES``. X is centred first
    (distances do not change), which keeps the cancellation of the expanded square small.
    Padded sequences are zeros with +inf norms (m) or zeros (n): their costs are dropped.
    """
    P, F, b = X.shape
    n_blocks = -(-P // block)
    Pn = -(-P // _LANES) * _LANES
    X = X - jnp.mean(X, axis=(0, 1))
    sq = jnp.sum(X * X, axis=-1)  # (P, F)
    xm = jnp.pad(X, ((0, n_blocks * block - P), (d_eff, d_eff), (0, 0)))
    sqm = jnp.pad(sq, ((0, n_blocks * block - P), (d_eff, d_eff)), constant_values=jnp.inf)
    Xn = jnp.pad(jnp.transpose(X, (1, 2, 0)), ((0, 0), (0, 0), (0, Pn - P)))
    sqn = jnp.pad(sq.T, ((0, 0), (0, Pn - P)))
    return xm.reshape(n_blocks, block, F + 2 * d_eff, b), sqm.reshape(n_blocks, block, F + 2 * d_eff), Xn, sqn


def pairwise_costs(
    X,
    max_disparity: int | None = DEFAULT_MAX_DISPARITY,
    mu=DEFAULT_MU,
    chunk: int = DEFAULT_CHUNK,
    n_segments: int = DEFAULT_SEGMENTS,
) -> jax.Array:
    """Synchronisation distance D_{n,m} (eq. 4.16) of every ordered pair: X (P, F, b) -> (P, P).

    Row n is the reference (x_n), column m the warped sequence; the diagonal is 0. Only
    costs are kept (O(D) trellis state per pair); pairs are processed in blocks of about
    ``chunk`` so memory stays bounded for P in the hundreds. The squared distances are
    formed as norms and a product on centred data (`_pairwise_block`), so the costs equal
    the direct sum of eq. 4.18 to float rounding, not to the bit (benchmarks/README.md
    gives the sizes measured); `dsi` keeps the direct form for the paths.
    """
    X = _as_float_array("X", X, 3, "(P, F, b)")
    max_disparity = _check_disparity(max_disparity)
    chunk = _check_int("chunk", chunk, 1)
    n_segments = _check_int("n_segments", n_segments, 1)
    mu = _check_mu(mu, X.dtype)
    P, F, _ = X.shape
    block = max(1, min(P, chunk // P))
    d_eff = effective_disparity(max_disparity, F)
    xm, sqm, Xn, sqn = _pairwise_layout(X, d_eff, block)
    # A Python loop over blocks reuses one compiled kernel; lax.map over the blocks (a
    # nested while loop) measured about 2x slower on CPU for the same single block.
    rows = [_pairwise_block(xm[i], sqm[i], Xn, sqn, mu, d_eff, n_segments) for i in range(xm.shape[0])]
    costs = jnp.maximum(jnp.concatenate(rows, axis=0)[:P, :P].T, 0)  # [n, m]
    return jnp.where(jnp.eye(P, dtype=bool), jnp.zeros((), X.dtype), costs)


@partial(jax.jit, static_argnames=("max_disparity",))
def _align_all(X: jax.Array, pattern: jax.Array, mu: jax.Array, max_disparity: int | None):
    ref = X[pattern]
    disparity, _ = jax.vmap(lambda xm: _dsi_kernel(ref, xm, mu, max_disparity))(X)
    return jax.vmap(_warp)(X, disparity), disparity


def synchronise(
    X,
    max_disparity: int | None = DEFAULT_MAX_DISPARITY,
    mu=DEFAULT_MU,
    chunk: int = DEFAULT_CHUNK,
) -> SyncResult:
    """Synchronise a resampled training set X (P, F, b) onto its pattern (eq. 4.22-4.24).

    The pattern n* = argmin_n Σ_m D_{n,m} (eq. 4.23; the first on a tie); every x_m is then
    warped onto x_{n*} along its optimal DSI path.
    """
    X = _as_float_array("X", X, 3, "(P, F, b)")
    max_disparity = _check_disparity(max_disparity)
    mu = _check_mu(mu, X.dtype)
    costs = pairwise_costs(X, max_disparity, mu, chunk)
    pattern = int(jnp.argmin(jnp.sum(costs, axis=1)))
    aligned, disparity = _align_all(X, jnp.int32(pattern), mu, max_disparity)
    return SyncResult(pattern, aligned, disparity, costs)
