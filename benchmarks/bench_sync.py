"""All-pairs DSI synchronisation cost (thesis §4.3, §6.1): P sequences of F frames in b
dimensions, disparity range D, against NumPy baselines measured in the same run.

    python benchmarks/bench_sync.py [--P 51] [--F 200] [--b 16] [--D 100] [--repeat 7]

Cells are counted as P² · F · (2D+1), the size of the full trellises; the JAX kernel
skips the part of each trellis no valid path reaches, so its "ns per cell" is per
nominal cell, and a second line gives ns per computed cell (the band's diamond,
|d| ≤ min(p, F−1−p, D)).  With the benchmark extra (``pip install -e '.[bench]'``)
dtaidistance's parallel C all-pairs DTW of the same sequences (float64, its only C type)
runs in the same process.  The plain-loop reference (tests/reference/sync_ref.py) is
timed on a few pairs and extrapolated to all P² - P pairs; a NumPy version vectorised
over pairs and disparities (loop over p only) runs the full problem once. The spline resampling that
precedes synchronisation (eq. 4.10) is timed on P performances of uneven length.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aspace_jax.prior import sync  # noqa: E402
from tests.reference import sync_ref  # noqa: E402


def numpy_allpairs(X: np.ndarray, D: int, mu: float) -> np.ndarray:
    """Costs of all ordered pairs, NumPy vectorised over (n, m, d), loop over p."""
    P, F, b = X.shape
    D = min(D, F - 1)
    W = 2 * D + 1
    Xp = np.pad(X, ((0, 0), (D, D), (0, 0)), constant_values=np.inf)

    def E(p):
        win = Xp[:, p : p + W]  # (m, W, b)
        return np.sum((X[:, None, None, p] - win[None]) ** 2, axis=-1)  # (n, m, W)

    S = np.full((P, P, W), np.inf, X.dtype)
    S[..., D] = E(0)[..., D]
    pad = np.full((P, P, 1), np.inf, X.dtype)
    for p in range(1, F):
        best = np.minimum(S, np.concatenate([pad, S[..., :-1]], -1) + mu)
        best = np.minimum(best, np.concatenate([S[..., 1:], pad], -1) + mu)
        S = E(p) + best
    C = S[..., D]
    np.fill_diagonal(C, 0.0)
    return C


def dtaidistance_s(X: np.ndarray, D: int, repeat: int):
    """Seconds (min of ``repeat``) of dtaidistance's parallel C all-pairs DTW of the same
    sequences with a Sakoe-Chiba window of D, or None when it is not installed (the
    benchmark extra; a peer, not a dependency)."""
    try:
        from dtaidistance import dtw_ndim
    except ImportError:
        return None
    series = [np.ascontiguousarray(x, dtype=np.double) for x in X]
    dtw_ndim.distance_matrix_fast(series, window=D, parallel=True)  # its threads started
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        dtw_ndim.distance_matrix_fast(series, window=D, parallel=True)
        best = min(best, time.perf_counter() - t0)
    return best


def timed(fn, repeat: int) -> tuple[float, float]:
    """(first call incl. compilation, min of ``repeat`` later calls), seconds."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return first, best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--P", type=int, default=51)
    ap.add_argument("--F", type=int, default=200)
    ap.add_argument("--b", type=int, default=16)
    ap.add_argument("--D", type=int, default=100)
    ap.add_argument("--mu", type=float, default=sync.DEFAULT_MU)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--ref-pairs", type=int, default=2, help="pairs timed with the plain-loop reference")
    args = ap.parse_args(argv)
    P, F, b, D = args.P, args.F, args.b, args.D

    rng = np.random.default_rng(0)
    # smooth random walks in a unit-scale space, like aSpace trajectories
    X64 = np.cumsum(rng.standard_normal((P, F, b)), axis=1) * 0.1
    X = jnp.asarray(X64, jnp.float32)
    W = 2 * min(D, F - 1) + 1
    cells = P * P * F * W
    n_pairs = P * P - P

    compile_t0 = time.perf_counter()
    jax.block_until_ready(sync.pairwise_costs(X, D, args.mu))
    compile_s = time.perf_counter() - compile_t0
    _, jax_s = timed(lambda: sync.pairwise_costs(X, D, args.mu), args.repeat)
    C = np.asarray(sync.pairwise_costs(X, D, args.mu))

    first_sync, sync_s = timed(lambda: sync.synchronise(X, D, args.mu).aligned, args.repeat)

    # resampling (eq. 4.10) of P performances of uneven length onto F frames, against
    # scipy's CubicSpline called once per performance
    seqs = [X64[i, : int(T)].astype(np.float32) for i, T in enumerate(rng.integers(F // 2, F + 1, P))]
    first_res, res_s = timed(lambda: sync.resample_all(seqs, F), args.repeat)
    t0 = time.perf_counter()
    res_ref = [sync_ref.natural_spline(q, F) for q in seqs]
    res_ref_s = time.perf_counter() - t0
    res_err = float(np.max(np.abs(np.asarray(sync.resample_all(seqs, F)) - np.stack(res_ref))))

    t0 = time.perf_counter()
    C_np = numpy_allpairs(X64.astype(np.float32), D, np.float32(args.mu))
    np_s = time.perf_counter() - t0

    k = max(1, args.ref_pairs)
    t0 = time.perf_counter()
    ref_costs = [sync_ref.dsi(X64[i], X64[i + 1], D, args.mu)[1] for i in range(k)]
    ref_pair_s = (time.perf_counter() - t0) / k
    ref_s = ref_pair_s * n_pairs

    ref_err = max(abs(C[i, i + 1] - c) / max(1.0, abs(c)) for i, c in enumerate(ref_costs))
    np_err = float(np.max(np.abs(C - C_np) / np.maximum(1.0, np.abs(C_np))))

    print(
        f"all-pairs DSI: P={P} F={F} b={b} D={D} (2D+1={W}) mu={args.mu}  float32  "
        f"{n_pairs} ordered pairs, {cells / 1e6:.1f}M nominal cells, {jax.device_count()} "
        f"{jax.devices()[0].platform} device"
    )
    print(f"{'implementation':<44}{'total s':>10}{'ms/pair':>10}{'ns/cell':>10}{'speed-up':>10}")
    rows = [
        ("jax pairwise_costs (jit, after compile)", jax_s),
        ("numpy vectorised over (n,m,d), loop over p", np_s),
        (f"numpy plain-loop reference (x{k} pairs, extrap.)", ref_s),
    ]
    for name, s in rows:
        print(f"{name:<44}{s:>10.4f}{1e3 * s / n_pairs:>10.4f}{1e9 * s / cells:>10.3f}{s / jax_s:>10.1f}")
    # the cells a valid path reaches: |d| <= min(p, F-1-p, D) at each step p (the band's diamond)
    Dd = min(D, F - 1)
    diamond = n_pairs * sum(2 * min(p, F - 1 - p, Dd) + 1 for p in range(F))
    ns_cell = 1e9 * jax_s / diamond
    print(f"jax pairwise_costs: {ns_cell:.3f} ns per computed cell ({diamond / 1e6:.1f}M, the diamonds)")
    dtai = dtaidistance_s(X64, D, args.repeat)
    if dtai is None:
        print("dtaidistance: not installed (pip install -e '.[bench]')")
    else:
        half = n_pairs // 2
        print(
            f"dtaidistance dtw_ndim.distance_matrix_fast (parallel C, window={D}, float64): {dtai:.4f} s for its "
            f"{half} unordered pairs (DTW is symmetric, DSI is not); jax all {n_pairs} ordered pairs "
            f"{dtai / jax_s:.1f}x faster, {2 * dtai / jax_s:.1f}x per pair"
        )
    print(f"compile pairwise_costs: {compile_s:.2f} s (first call, incl. run)")
    print(f"synchronise (all pairs + {P} aligned paths): {sync_s:.4f} s after compile; first call {first_sync:.2f} s")
    print(
        f"resample_all ({P} performances, T_i in [{F // 2}, {F}] -> F={F}): {1e3 * res_s:.3f} ms after compile; "
        f"first call {first_res:.2f} s; scipy CubicSpline per performance {1e3 * res_ref_s:.3f} ms; "
        f"max abs. difference {res_err:.2e}"
    )
    print(
        f"max rel. cost difference: vs vectorised numpy (float32) {np_err:.2e}; "
        f"vs plain-loop reference (float64) {ref_err:.2e}"
    )
    print(f"target all-pairs <= 0.11 s: {'met' if jax_s <= 0.11 else 'NOT met'} ({jax_s:.4f} s)")
    print(f"target <= 0.5 ns per computed cell: {'met' if ns_cell <= 0.5 else 'NOT met'} ({ns_cell:.3f})")
    if dtai is not None:
        print(f"target >= 5x dtaidistance, total: {'met' if dtai / jax_s >= 5 else 'NOT met'} ({dtai / jax_s:.1f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
