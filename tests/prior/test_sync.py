"""aspace_jax.prior.sync against the plain-loop NumPy twin (tests/reference/sync_ref.py) and,
for the spline, scipy's CubicSpline."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from aspace_jax.prior import sync
from tests.reference import sync_ref


def _check_same(x_n, x_m, D, mu):
    a = sync.dsi(x_n, x_m, D, mu)
    d_ref, c_ref = sync_ref.dsi(x_n, x_m, D, mu)
    np.testing.assert_array_equal(np.asarray(a.disparity), d_ref)
    assert abs(float(a.cost) - c_ref) <= 1e-12 * max(1.0, abs(c_ref))
    assert a.disparity.dtype == jnp.int32


# ------------------------------------------------------------------ dsi == reference


@pytest.mark.parametrize(
    "F,b,D,mu",
    [(23, 3, 6, 0.3), (23, 3, 40, 0.3), (23, 3, 40, 0.0), (16, 1, 3, 1.5), (16, 5, 16, 0.05), (9, 2, 0, 0.7)],
)
def test_dsi_matches_reference_random(F, b, D, mu):
    rng = np.random.default_rng(F * 100 + D)
    for _ in range(3):
        _check_same(rng.standard_normal((F, b)), rng.standard_normal((F, b)), D, mu)


@pytest.mark.parametrize("mu", [0.0, 1.0])
@pytest.mark.parametrize("F,D", [(12, 3), (12, 12), (12, 30), (13, None)])
def test_dsi_matches_reference_with_ties(F, D, mu):
    # integer-valued inputs: costs tie exactly, so the tie-break rule decides the path
    rng = np.random.default_rng(F + (D or 0) + int(10 * mu))
    for _ in range(4):
        _check_same(rng.integers(0, 2, (F, 2)).astype(float), rng.integers(0, 2, (F, 2)).astype(float), D, mu)


def test_dsi_tie_break_prefers_zero_then_minus():
    # constant sequences: every path has E = 0, so with µ = 0 all paths tie; k = 0 wins
    x = np.ones((7, 2))
    a = sync.dsi(x, x, 3, 0.0)
    np.testing.assert_array_equal(np.asarray(a.disparity), 0)
    assert float(a.cost) == 0.0


@pytest.mark.parametrize("F", [1, 2])
@pytest.mark.parametrize("D", [0, 1, 5])
def test_dsi_tiny_sequences(F, D):
    rng = np.random.default_rng(F * 10 + D)
    x_n, x_m = rng.standard_normal((F, 3)), rng.standard_normal((F, 3))
    _check_same(x_n, x_m, D, 0.5)
    a = sync.dsi(x_n, x_m, D, 0.5)
    np.testing.assert_array_equal(np.asarray(a.disparity), 0)  # both ends are pinned at 0
    np.testing.assert_allclose(float(a.cost), np.sum((x_n - x_m) ** 2), rtol=1e-12)


def test_dsi_path_is_valid_and_cost_is_eq_4_16():
    rng = np.random.default_rng(7)
    F, D, mu = 40, 9, 0.2
    x_n, x_m = rng.standard_normal((F, 4)), rng.standard_normal((F, 4))
    a = sync.dsi(x_n, x_m, D, mu)
    d = np.asarray(a.disparity)
    assert d[0] == 0 and d[-1] == 0
    assert np.all(np.abs(np.diff(d)) <= 1) and np.all(np.abs(d) <= D)
    assert np.all((np.arange(F) + d >= 0) & (np.arange(F) + d < F))
    np.testing.assert_allclose(float(a.cost), sync_ref.path_cost(x_n, x_m, d, mu), rtol=1e-12)
    # the optimum is no worse than the linear (zero-disparity) path
    assert float(a.cost) <= np.sum((x_n - x_m) ** 2) + 1e-12


def test_dsi_traces_under_jit_and_vmap():
    rng = np.random.default_rng(3)
    xs = jnp.asarray(rng.standard_normal((4, 15, 2)))
    costs = jax.jit(jax.vmap(lambda a, c: sync.dsi(a, c, 4, 0.5).cost))(xs, xs[::-1])
    for i in range(4):
        assert abs(float(costs[i]) - sync_ref.dsi(xs[i], xs[3 - i], 4, 0.5)[1]) < 1e-12


# ------------------------------------------------------------------ pairwise / pattern


@pytest.mark.parametrize("D,chunk,segments", [(None, 4096, 16), (4, 7, 3), (0, 4096, 1), (40, 13, 5)])
def test_pairwise_matches_reference(D, chunk, segments):
    rng = np.random.default_rng(11)
    X = rng.integers(0, 3, (5, 17, 2)).astype(float)  # ties everywhere
    C = sync.pairwise_costs(X, D, 0.5, chunk=chunk, n_segments=segments)
    np.testing.assert_allclose(np.asarray(C), sync_ref.pairwise(X, D, 0.5), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("F", [1, 2, 3])
def test_pairwise_tiny_sequences(F):
    X = np.random.default_rng(F).standard_normal((3, F, 2))
    np.testing.assert_allclose(np.asarray(sync.pairwise_costs(X, 5, 0.3)), sync_ref.pairwise(X, 5, 0.3), rtol=1e-12)
    assert sync.synchronise(X[:1]).pattern == 0


def test_pairwise_equals_per_pair_dsi():
    rng = np.random.default_rng(5)
    X = rng.standard_normal((4, 21, 3)).cumsum(axis=1)
    C = np.asarray(sync.pairwise_costs(X, 7, 0.1, chunk=10))
    assert C.shape == (4, 4)
    np.testing.assert_array_equal(np.diag(C), 0.0)
    for n in range(4):
        for m in range(4):
            if n != m:
                np.testing.assert_allclose(C[n, m], float(sync.dsi(X[n], X[m], 7, 0.1).cost), rtol=1e-12)
    assert not np.allclose(C, C.T)  # ordered pairs: D_{n,m} != D_{m,n} in general


def test_pairwise_float32_close_to_float64():
    rng = np.random.default_rng(8)
    X = rng.standard_normal((4, 30, 5)).cumsum(axis=1) * 0.1
    c64 = np.asarray(sync.pairwise_costs(X, 10, 0.05, n_segments=4))
    c32 = sync.pairwise_costs(X.astype(np.float32), 10, 0.05, n_segments=4)
    assert c32.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(c32), c64, rtol=1e-4, atol=1e-5)


def test_pairwise_float32_far_from_the_origin_and_duplicates():
    # the kernel expands |x - y|² into norms and a product; far from the origin that
    # cancels badly in float32 unless the data are centred first. Duplicated sequences
    # must cost exactly 0 against each other up to rounding, never less.
    rng = np.random.default_rng(12)
    X = rng.standard_normal((19, 40, 6)).cumsum(axis=1) * 0.1
    X[7] = X[3]
    c64 = sync_ref.pairwise(X, 12, 0.05)
    c32 = np.asarray(sync.pairwise_costs((X + 300.0).astype(np.float32), 12, 0.05))
    np.testing.assert_allclose(c32, c64, rtol=1e-3, atol=1e-3)
    assert np.all(c32 >= 0.0) and c32[3, 7] <= 1e-3 and c32[7, 3] <= 1e-3
    assert c64[3, 7] == 0.0


def test_synchronise_pattern_and_alignment():
    rng = np.random.default_rng(9)
    X = rng.standard_normal((6, 25, 3)).cumsum(axis=1)
    r = sync.synchronise(X, 8, 0.2)
    C = np.asarray(r.costs)
    np.testing.assert_allclose(C, np.asarray(sync.pairwise_costs(X, 8, 0.2)), rtol=1e-12)
    assert isinstance(r.pattern, int) and r.pattern == int(np.argmin(C.sum(axis=1)))
    assert r.aligned.shape == X.shape and r.disparity.shape == (6, 25)
    np.testing.assert_array_equal(np.asarray(r.disparity[r.pattern]), 0)
    for m in range(6):
        d_ref, c_ref = sync_ref.dsi(X[r.pattern], X[m], 8, 0.2)
        np.testing.assert_array_equal(np.asarray(r.disparity[m]), d_ref)
        np.testing.assert_array_equal(np.asarray(r.aligned[m]), X[m][np.arange(25) + d_ref])
        if m != r.pattern:
            np.testing.assert_allclose(C[r.pattern, m], c_ref, rtol=1e-12)


# ------------------------------------------------------------------ resampling / warping


@pytest.mark.parametrize("T,F", [(1, 5), (2, 7), (3, 1), (3, 2), (9, 64), (40, 7), (40, 64)])
def test_resample_matches_natural_spline_reference(T, F):
    y = np.random.default_rng(T * 100 + F).standard_normal((T, 3))
    out = sync.resample(y, F)
    assert out.shape == (F, 3)
    np.testing.assert_allclose(np.asarray(out), sync_ref.natural_spline(y, F), rtol=1e-12, atol=1e-12)


def test_resample_exact_at_knots_and_linear_for_two():
    y = np.random.default_rng(0).standard_normal((11, 4))
    np.testing.assert_array_equal(np.asarray(sync.resample(y, 11)), y)
    np.testing.assert_array_equal(np.asarray(sync.resample(y, 21))[::2], y)
    two = np.asarray(sync.resample(y[:2], 5))
    np.testing.assert_allclose(two, y[0] + np.linspace(0, 1, 5)[:, None] * (y[1] - y[0]), rtol=1e-13)
    np.testing.assert_array_equal(np.asarray(sync.resample(y[:1], 4)), np.repeat(y[:1], 4, axis=0))


def test_resample_all_defaults_to_longest():
    rng = np.random.default_rng(1)
    seqs = [rng.standard_normal((T, 2)) for T in (7, 12, 1, 2, 9)]
    X = sync.resample_all(seqs)
    assert X.shape == (5, 12, 2)
    for x, s in zip(np.asarray(X), seqs):
        np.testing.assert_allclose(x, sync_ref.natural_spline(s, 12), rtol=1e-12, atol=1e-12)
    assert sync.resample_all(seqs, 30).shape == (5, 30, 2)


@pytest.mark.parametrize("T", [2, 3, 4, 11])
def test_natural_cubic_spline_matches_scipy_on_uneven_knots(T):
    rng = np.random.default_rng(T)
    knots = np.cumsum(rng.uniform(0.2, 3.0, T))
    y = rng.standard_normal((T, 3))
    # inside the knots, on them, and a little outside (the end cubics extended, as scipy does)
    at = np.concatenate([np.linspace(knots[0] - 0.5, knots[-1] + 0.5, 37), knots])
    out = sync.natural_cubic_spline(knots, y, at)
    want = CubicSpline(knots, y, bc_type="natural")(at)
    np.testing.assert_allclose(np.asarray(out), want, rtol=1e-12, atol=1e-12)


def test_natural_cubic_spline_padded_under_jit_and_vmap():
    # one static shape (P, T, b) for sequences of 1..T knots: padding must not leak in
    rng = np.random.default_rng(4)
    T, b = 9, 2
    lengths = np.array([1, 2, 3, 5, 9])
    y = rng.standard_normal((len(lengths), T, b))
    at = rng.uniform(0.0, 8.0, (len(lengths), 13))
    f = jax.jit(jax.vmap(sync.natural_cubic_spline, in_axes=(None, 0, 0, 0)))
    out = np.asarray(f(jnp.arange(T, dtype=float), y, at, lengths))
    for i, n in enumerate(lengths):
        x = np.clip(at[i], 0, n - 1)  # stay inside each spline's own knots
        got = np.asarray(sync.natural_cubic_spline(np.arange(T, dtype=float), y[i], x, n))
        want = np.repeat(y[i, :1], len(x), 0) if n == 1 else CubicSpline(np.arange(n), y[i, :n], bc_type="natural")(x)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        out[-1], CubicSpline(np.arange(T), y[-1], bc_type="natural")(at[-1]), rtol=1e-12, atol=1e-12
    )


def test_resample_edge_cases():
    # a constant series stays constant to the last bit; three samples are a real cubic
    c = np.full((6, 2), 3.25)
    np.testing.assert_array_equal(np.asarray(sync.resample(c, 17)), np.full((17, 2), 3.25))
    y = np.array([[0.0], [1.0], [0.0]])
    np.testing.assert_allclose(np.asarray(sync.resample(y, 5))[:, 0], [0.0, 0.6875, 1.0, 0.6875, 0.0], rtol=1e-14)
    # traced inputs skip the finiteness check: a NaN stays in its own column
    x = np.random.default_rng(2).standard_normal((9, 2))
    x[4, 1] = np.nan
    out = np.asarray(jax.jit(lambda a: sync.resample(a, 12))(x))
    assert np.all(np.isfinite(out[:, 0])) and np.all(np.isnan(out[:, 1]))
    np.testing.assert_allclose(out[:, 0], sync_ref.natural_spline(x[:, :1], 12)[:, 0], rtol=1e-12, atol=1e-12)


def test_resample_under_jit_vmap_and_float32():
    xs = np.random.default_rng(6).standard_normal((3, 10, 2)).cumsum(axis=1)
    out = jax.jit(jax.vmap(lambda a: sync.resample(a, 25)))(xs)
    for x, o in zip(xs, np.asarray(out)):
        np.testing.assert_allclose(o, sync_ref.natural_spline(x, 25), rtol=1e-12, atol=1e-12)
    o32 = sync.resample(xs[0].astype(np.float32), 25)
    assert o32.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(o32), sync_ref.natural_spline(xs[0], 25), rtol=1e-5, atol=1e-5)


def _curve(t, period):
    w = 2 * np.pi * t / period
    return np.stack([np.sin(w), np.cos(2 * w) * 0.7, np.sin(3 * w + 0.4) * 0.4], axis=-1)


def test_warp_recovers_time_stretched_copy():
    F = 120
    p = np.arange(F, dtype=float)
    x = _curve(p, F - 1)
    # τ: monotone, τ(0) = 0, τ(F-1) = F-1, slope within [0.6, 1.4]
    tau = p + 0.4 * (F - 1) / (2 * np.pi) * np.sin(2 * np.pi * p / (F - 1))
    y = _curve(tau, F - 1)  # y(p) = x(τ(p)): a non-linearly re-timed copy
    a = sync.dsi(x, y, 30, 0.001)
    back = np.asarray(sync.warp(y, a.disparity))
    linear = np.mean(np.sum((x - y) ** 2, axis=1))
    residual = np.mean(np.sum((x - back) ** 2, axis=1))
    assert linear > 0.05
    assert residual < 0.02 * linear and residual < 2e-3
    # Δ follows τ⁻¹(p) - p within a frame
    inv = np.interp(p, tau, p)
    assert np.max(np.abs(np.asarray(a.disparity) - (inv - p))) <= 1.5


def test_warp_is_eq_4_22():
    x = np.arange(12.0).reshape(6, 2)
    d = np.array([0, 1, 1, 0, -1, 0])
    np.testing.assert_array_equal(np.asarray(sync.warp(x, d)), x[np.arange(6) + d])


# ------------------------------------------------------------------ validation


GOOD = np.zeros((5, 2))


@pytest.mark.parametrize(
    "call,match",
    [
        (lambda: sync.dsi(np.full((5, 2), np.nan), GOOD), r"x_n: expected finite values"),
        (lambda: sync.dsi(GOOD, np.array([[0.0, np.inf]] * 5)), r"x_m: expected finite values"),
        (lambda: sync.dsi(GOOD, np.zeros((5, 3))), r"x_m: expected the shape of x_n \(5, 2\)"),
        (lambda: sync.dsi(GOOD, np.zeros((4, 2))), r"x_m: expected the shape of x_n"),
        (lambda: sync.dsi(np.zeros((0, 2)), np.zeros((0, 2))), r"x_n: expected shape \(F, b\) with no empty axis"),
        (lambda: sync.dsi(np.zeros(5), GOOD), r"x_n: expected shape \(F, b\), got an array of shape \(5,\)"),
        (lambda: sync.dsi(GOOD, GOOD, -1), r"max_disparity: expected a non-negative int"),
        (lambda: sync.dsi(GOOD, GOOD, 2.5), r"max_disparity: expected a non-negative int"),
        (lambda: sync.dsi(GOOD, GOOD, 2, -0.1), r"mu: expected a finite non-negative scalar"),
        (lambda: sync.dsi(GOOD, GOOD, 2, np.nan), r"mu: expected a finite non-negative scalar"),
        (lambda: sync.pairwise_costs(GOOD), r"X: expected shape \(P, F, b\)"),
        (lambda: sync.pairwise_costs(np.zeros((3, 0, 2))), r"X: expected shape \(P, F, b\) with no empty axis"),
        (lambda: sync.pairwise_costs(np.full((2, 5, 2), np.nan)), r"X: expected finite values"),
        (lambda: sync.pairwise_costs(np.zeros((2, 5, 2)), -3), r"max_disparity"),
        (lambda: sync.pairwise_costs(np.zeros((2, 5, 2)), 3, 0.1, chunk=0), r"chunk: expected an int >= 1"),
        (lambda: sync.synchronise(np.zeros((2, 5))), r"X: expected shape \(P, F, b\)"),
        (lambda: sync.synchronise(np.full((2, 5, 2), np.inf)), r"X: expected finite values"),
        (lambda: sync.resample(GOOD, 0), r"n_frames: expected an int >= 1"),
        (lambda: sync.resample(np.zeros((0, 2)), 4), r"x: expected shape \(T, b\) with no empty axis"),
        (lambda: sync.resample(np.zeros((2, 2, 2)), 4), r"x: expected shape \(T, b\)"),
        (lambda: sync.resample(np.array([[np.nan, 0.0]]), 4), r"x: expected finite values"),
        (lambda: sync.resample_all([]), r"seqs: expected a non-empty list"),
        (lambda: sync.resample_all([GOOD, np.zeros((4, 3))]), r"seqs\[1\]: expected b = 2 columns"),
        (lambda: sync.resample_all([GOOD, np.zeros(4)]), r"seqs\[1\]: expected shape \(T_i, b\)"),
        (lambda: sync.warp(GOOD, np.zeros(4, int)), r"disparity: expected shape \(5,\)"),
    ],
)
def test_bad_inputs_raise(call, match):
    with pytest.raises(ValueError, match=match):
        call()


# ------------------------------------------------------------------ real data


def _walk_cycles_in_aspace(data_root, b=16):
    from aspace_jax.core import aspace, body
    from aspace_jax.datasets import catalogued as datasets

    cyc = datasets.action_cycles("walk", data_root, split="train")
    psi = [np.asarray(body.directions(j)) for j in cyc.joints]
    space = aspace.fit(np.concatenate(psi), b=b)
    return [np.asarray(aspace.project(space, s)) for s in psi]


@pytest.mark.realdata
@pytest.mark.slow
def test_real_walking_cycles_get_closer_to_the_pattern(data_root):
    xs = _walk_cycles_in_aspace(data_root)
    assert len(xs) >= 8
    X = sync.resample_all(xs)
    r = sync.synchronise(X)
    others = [m for m in range(len(xs)) if m != r.pattern]
    ref = X[r.pattern]
    linear = np.mean([np.mean(np.sum((np.asarray(X[m]) - ref) ** 2, -1)) for m in others])
    after = np.mean([np.mean(np.sum((np.asarray(r.aligned[m]) - ref) ** 2, -1)) for m in others])
    # measured 0.910 on the 12 training cycles of configs/cmu.toml (b = 16, default µ, D),
    # each in its own frame: the cycles are cut at the same gait event, so most of what
    # remains after linear resampling is posture, not timing
    assert after / linear < 0.95
    assert int(np.max(np.abs(np.asarray(r.disparity)))) > 0
    # the zero-disparity path is feasible, so every optimal path costs at most the
    # linear alignment's cost (eq. 4.16 with Δ = 0), and strictly less for most pairs
    P = len(xs)
    zero = np.array([[np.sum((np.asarray(X[n]) - np.asarray(X[m])) ** 2) for m in range(P)] for n in range(P)])
    costs = np.asarray(r.costs)
    assert np.all(costs <= zero * (1 + 1e-6) + 1e-9)
    off = ~np.eye(P, dtype=bool)
    assert np.mean(costs[off] < 0.99 * zero[off]) > 0.8
