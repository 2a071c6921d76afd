"""Models of several actions (`combined.combine`, segments) and playback rates
(`TrackerConfig.rates`), each against a plain NumPy reference written here.

The references never call the function they check: frames, windows and positions are
worked out by loops over the actions' (start, length, cyclic) and linear interpolation
by hand."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax import tracker
from aspace_jax.core import aspace, body, camera
from aspace_jax.core.aspace import ASpace
from aspace_jax.datasets import synthetic
from aspace_jax.prior import action_model as am
from aspace_jax.prior import combined, frame_index, frame_rate, matching, model_file
from aspace_jax.tracker import (
    TrackerConfig,
    TrackerParams,
    TrackerState,
    dynamics,
    posture_filter,
    proposals,
)

# ----------------------------------------------------------------------------- small models


def make_space(b, seed=0):
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(36, 36)))
    w = np.sort(rng.uniform(0.3, 2.0, size=36))[::-1]
    return ASpace(
        mean=jnp.asarray(rng.normal(size=36)),
        basis=jnp.asarray(Q[:, :b]),
        eigvals=jnp.asarray(w[:b]),
        explained=jnp.asarray(w[:b].sum() / w.sum()),
        all_eigvals=jnp.asarray(w),
    )


def make_model(F, b, d, cyclic, space, seed, fps=120.0, scale=1.0):
    """An ActionModel of one action with random (but valid) fields."""
    rng = np.random.default_rng(seed)
    mean = scale * rng.normal(size=(F, b))
    sigma = rng.uniform(0.2, 0.6, size=(F, b))
    direction = rng.normal(size=(F, b))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    A = 0.3 * rng.normal(size=(F, b, b))
    noise_cov = A @ np.swapaxes(A, -1, -2) + 0.05 * np.eye(b)
    G = 0.2 * rng.normal(size=(b, b))
    return am.ActionModel(
        mean=jnp.asarray(mean),
        sigma=jnp.asarray(sigma),
        direction=jnp.asarray(direction),
        noise_cov=jnp.asarray(noise_cov),
        noise_chol=jnp.asarray(np.linalg.cholesky(noise_cov)),
        generic_cov=jnp.asarray(G @ G.T + 0.1 * np.eye(b)),
        cyclic=jnp.asarray(bool(cyclic)),
        d=jnp.asarray(int(d)),
        space=space,
        lengths=jnp.asarray(rng.uniform(0.2, 0.5, size=12)),
        fps=jnp.asarray(float(fps)),
    )


# the actions laid end to end in the references: (start, length, cyclic) per action
def segs_of(lengths, cyclic):
    out, s = [], 0
    for L, c in zip(lengths, cyclic):
        out.append((s, L, bool(c)))
        s += L
    return out


def seg_of(i, segs):
    for s, L, c in segs:
        if s <= i < s + L:
            return s, L, c
    raise IndexError(i)


def ref_offset(i, k, segs):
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
    return float(np.sqrt(np.sum((np.asarray(x) - np.asarray(y)) ** 2 / eig)))


B, DWIN = 3, 4


@pytest.fixture(scope="module")
def pair():
    """A cyclic action (F=7) and a non-cyclic one (F=5) in one aSpace, and their model."""
    space = make_space(B)
    walk = make_model(7, B, DWIN, True, space, seed=1)
    reach = make_model(5, B, DWIN, False, space, seed=2)
    return walk, reach, combined.combine([walk, reach], ["walk", "reach"]), segs_of([7, 5], [True, False])


# ----------------------------------------------------------------------------- 1. frame rules

# Each test runs the code under test in one jitted function: op-by-op dispatch
# compiles every primitive and is several times slower here than one compilation.

KS = (-13, -7, -5, -2, 0, 3, 5, 7, 13)


def test_successor_predecessor_offset_stay_inside_each_action(pair):
    walk, reach, m, segs = pair
    assert m.F == 12 and m.n_actions == 2 and m.action_names == ("walk", "reach")
    i = np.arange(12)
    ks = np.arange(-9, 10)

    @jax.jit
    def rules(m, walk, reach):
        ii = jnp.arange(12)
        return dict(
            nxt=frame_index.successor(m, ii),
            prev=frame_index.predecessor(m, ii),
            off={k: frame_index.offset_frames(m, ii, k) for k in KS},
            grid=frame_index.offset_frames(m, ii[:, None], jnp.asarray(ks)[None, :]),
            action=frame_index.frame_action(m, ii),
            walk_action=frame_index.frame_action(walk, ii[:7]),
            seg=frame_index.frame_segments(m, ii),
            walk_next=frame_index.successor(walk, ii[:7]),
            reach_prev=frame_index.predecessor(reach, ii[:5]),
            reach_off=frame_index.offset_frames(reach, ii[:5], 2),
        )

    got = jax.tree_util.tree_map(np.asarray, rules(m, walk, reach))
    np.testing.assert_array_equal(got["nxt"], [1, 2, 3, 4, 5, 6, 0, 8, 9, 10, 11, 11])
    np.testing.assert_array_equal(got["prev"], [6, 0, 1, 2, 3, 4, 5, 7, 7, 8, 9, 10])
    np.testing.assert_array_equal(got["nxt"], [ref_offset(j, 1, segs) for j in i])
    for k in KS:
        np.testing.assert_array_equal(got["off"][k], [ref_offset(j, k, segs) for j in i], err_msg=f"k={k}")
        np.testing.assert_array_equal(got["off"][k] < 7, i < 7)  # never into the other action
    np.testing.assert_array_equal(got["grid"], [[ref_offset(j, k, segs) for k in ks] for j in i])
    np.testing.assert_array_equal(got["action"], [0] * 7 + [1] * 5)
    np.testing.assert_array_equal(got["walk_action"], 0)
    s, L, c = got["seg"]
    np.testing.assert_array_equal(s, [0] * 7 + [7] * 5)
    np.testing.assert_array_equal(L, [7] * 7 + [5] * 5)
    np.testing.assert_array_equal(c, [True] * 7 + [False] * 5)
    # a model of one action keeps the old rules
    np.testing.assert_array_equal(got["walk_next"], [1, 2, 3, 4, 5, 6, 0])
    np.testing.assert_array_equal(got["reach_prev"], [0, 0, 1, 2, 3])
    np.testing.assert_array_equal(got["reach_off"], [2, 3, 4, 4, 4])
    assert walk.n_actions == 1 and walk.action_names == ("",)


# ----------------------------------------------------------------------------- 2. windows

DS = (1, 3, 4, 6, 9)
RATES = (0.6, 1.0, 1.5)


def test_window_indices_and_terms_match_reference(pair):
    walk, reach, m, segs = pair
    rng = np.random.default_rng(5)
    eig, mean = np.asarray(m.space.eigvals), np.asarray(m.mean)
    past = rng.normal(size=(DWIN - 1, B))

    @jax.jit
    def windows(m, walk, reach, past):
        return dict(
            idx={d: matching.window_indices(m, d) for d in DS},
            walk=matching.window_indices(walk, 3),
            reach=matching.window_indices(reach, 3),
            terms=matching.window_terms(m, past),
            rated={r: matching.window_terms(m, past, r) for r in RATES},
        )

    got = jax.tree_util.tree_map(np.asarray, windows(m, walk, reach, jnp.asarray(past)))
    for d in DS:
        want = np.array([[ref_offset(i, k - (d - 1), segs) for k in range(d)] for i in range(12)])
        np.testing.assert_array_equal(got["idx"][d], want, err_msg=f"d={d}")
    # a model of one action: wrapped / clamped over its own F
    np.testing.assert_array_equal(got["walk"][:2], [[5, 6, 0], [6, 0, 1]])
    np.testing.assert_array_equal(got["reach"][:2], [[0, 0, 0], [0, 0, 1]])
    want = [
        sum(maha(mean[ref_offset(i, k - (DWIN - 1), segs)], past[k], eig) for k in range(DWIN - 1)) for i in range(12)
    ]
    np.testing.assert_allclose(got["terms"], want, rtol=1e-12, atol=1e-12)
    for rate in RATES:
        want = [
            sum(maha(ref_interp(mean, i, -(DWIN - 1 - k) * rate, segs), past[k], eig) for k in range(DWIN - 1))
            for i in range(12)
        ]
        np.testing.assert_allclose(got["rated"][rate], want, rtol=1e-12, atol=1e-12, err_msg=f"rate={rate}")


# ----------------------------------------------------------------------------- 3. positions

WHOLE = (-8, -3, -1, 0, 1, 2, 6, 11)
WRATES = (0.5, 1.25, 1.9)


def test_fractional_positions_and_window_postures_match_interpolation(pair):
    walk, reach, m, segs = pair
    rng = np.random.default_rng(7)
    mean, chol = np.asarray(m.mean), np.asarray(m.noise_chol)
    i = rng.integers(0, 12, size=200)
    off = rng.uniform(-9.0, 9.0, size=200)
    off[:12] = [0.0, 1.0, -1.0, 6.5, -6.5, 7.0, 13.25, -0.25, 4.0, 4.5, -4.75, 0.5]

    @jax.jit
    def positions(m, i, off):
        i0, i1, w = frame_index.fractional_frames(m, i, off)
        ii = jnp.arange(12)
        whole = {}
        for k in WHOLE:
            f0, f1, fw = frame_index.fractional_frames(m, ii, float(k))
            whole[k] = (f0, fw, frame_index.at_position(m.mean, f0, f1, fw), frame_index.offset_frames(m, ii, k))
        return dict(
            pos=(i0, i1, w),
            mean=frame_index.at_position(m.mean, i0, i1, w),
            chol=frame_index.at_position(m.noise_chol, i0, i1, w),
            whole=whole,
            win={(d, r): matching.window_postures(m, d, r) for d in (4,) for r in WRATES + (1.0,)},
            idx={d: matching.window_indices(m, d) for d in (4,)},
        )

    got = jax.tree_util.tree_map(np.asarray, positions(m, jnp.asarray(i), jnp.asarray(off)))
    i0, i1, w = got["pos"]
    np.testing.assert_allclose(
        got["mean"], np.stack([ref_interp(mean, a, o, segs) for a, o in zip(i, off)]), rtol=0, atol=1e-12
    )
    np.testing.assert_allclose(
        got["chol"], np.stack([ref_interp(chol, a, o, segs) for a, o in zip(i, off)]), rtol=0, atol=1e-12
    )
    assert np.all((w >= 0) & (w < 1))
    # both frames around the position lie inside the frame's own action
    np.testing.assert_array_equal(i0 >= 7, i >= 7)
    np.testing.assert_array_equal(i1 >= 7, i >= 7)
    # whole-frame offsets through the fractional path are the integer rule, exactly
    for k in WHOLE:
        f0, fw, at, integer = got["whole"][k]
        np.testing.assert_array_equal(fw, 0.0)
        np.testing.assert_array_equal(f0, integer)
        np.testing.assert_array_equal(at, mean[integer])
    for d in (4,):
        np.testing.assert_array_equal(got["win"][(d, 1.0)], mean[got["idx"][d]])
        for rate in WRATES:
            want = np.array([[ref_interp(mean, i_, -(d - 1 - k) * rate, segs) for k in range(d)] for i_ in range(12)])
            np.testing.assert_allclose(got["win"][(d, rate)], want, rtol=0, atol=1e-12, err_msg=f"d={d} rate={rate}")
            np.testing.assert_allclose(got["win"][(d, rate)][:, -1], mean, atol=1e-15)  # ends at ψ̄_i


def test_fractional_position_just_below_zero_wraps_to_the_first_frame(pair):
    walk, reach, m, segs = pair
    off = -(1.0 + 2.0**-52)  # from frame 1: position −2.2e−16, i.e. frame 0 for all purposes
    got = jax.jit(
        lambda m: frame_index.at_position(
            m.mean, *frame_index.fractional_frames(m, jnp.asarray([1]), jnp.asarray([off]))
        )
    )(m)
    np.testing.assert_allclose(np.asarray(got)[0], np.asarray(m.mean)[0], atol=1e-12)


# ----------------------------------------------------------------------------- 4. dynamics


def test_propagate_rate_matches_reference(pair):
    walk, reach, m, segs = pair
    rng = np.random.default_rng(11)
    M = 40
    mean, chol = np.asarray(m.mean), np.asarray(m.noise_chol)
    i = rng.integers(0, 12, size=M)
    i[:4] = [6, 11, 10, 0]  # the last frames: wrap (cyclic) and clamp (not cyclic)
    rate = rng.uniform(0.4, 2.5, size=M)
    phi = mean[i] + 0.1 * rng.normal(size=(M, B))
    z = rng.normal(size=(M, B))
    # rate 1 from every frame, against the thesis's step ψ̄_{i+1} − ψ̄_i (`successor`)
    phi1 = mean + 0.1 * rng.normal(size=(12, B))
    z1 = rng.normal(size=(12, B))

    @jax.jit
    def prop(m, phi, i, rate, z, phi1, z1):
        new, pos = dynamics.propagate_rate(m, phi, i, rate, z, 0.7)
        one = dynamics.propagate_rate(m, phi1, jnp.arange(12), jnp.ones(12), z1, 0.7)
        old = dynamics.propagate(m, phi1, jnp.arange(12), z1, 0.7)
        return new, frame_index.at_position(m.mean, *pos), one, old

    new, at, one, old = jax.tree_util.tree_map(np.asarray, prop(m, *map(jnp.asarray, (phi, i, rate, z, phi1, z1))))
    for n in range(M):
        target = ref_interp(mean, i[n], rate[n], segs)
        L = ref_interp(chol, i[n], rate[n], segs)
        want = phi[n] + (target - mean[i[n]]) + 0.7 * math.sqrt(rate[n]) * (L @ z[n])
        np.testing.assert_allclose(new[n], want, rtol=0, atol=1e-12, err_msg=f"n={n}")
    np.testing.assert_allclose(at, np.stack([ref_interp(mean, a, r, segs) for a, r in zip(i, rate)]), atol=1e-12)
    new1, (j0, _, jw) = one
    np.testing.assert_array_equal(new1, old[0])
    np.testing.assert_array_equal(j0, old[1])
    np.testing.assert_array_equal(jw, 0.0)


def test_an_action_moves_only_in_its_own_directions(pair):
    """Segments.dims: the walk (dims 1) moves in the first direction only and follows
    ψ̄ in the others; the reach (dims 3) moves in all.  By hand: eq. 5.6 (and its
    playback-rate form) in the free directions, ψ̄ at the position reached elsewhere."""
    walk, reach, _, segs = pair
    m = combined.combine([walk, reach], ["walk", "reach"], dims=[1, 3])
    rng = np.random.default_rng(12)
    M = 40
    mean, chol = np.asarray(m.mean), np.asarray(m.noise_chol)
    i = rng.integers(0, 12, size=M)
    i[:4] = [6, 11, 10, 0]
    rate = rng.uniform(0.4, 2.5, size=M)
    phi = mean[i] + 0.3 * rng.normal(size=(M, B))
    z = rng.normal(size=(M, B))
    new, _ = jax.jit(dynamics.propagate_rate)(m, *map(jnp.asarray, (phi, i, rate, z)), 0.7)
    one, nxt = jax.jit(dynamics.propagate)(m, *map(jnp.asarray, (phi, i, z)), 0.7)
    new, one, nxt = np.asarray(new), np.asarray(one), np.asarray(nxt)
    for n in range(M):
        free = 1 if i[n] < 7 else 3
        target = ref_interp(mean, i[n], rate[n], segs)
        L = ref_interp(chol, i[n], rate[n], segs)
        want = phi[n] + (target - mean[i[n]]) + 0.7 * math.sqrt(rate[n]) * (L @ z[n])
        want[free:] = target[free:]
        np.testing.assert_allclose(new[n], want, rtol=0, atol=1e-12, err_msg=f"n={n}")
        j = ref_offset(i[n], 1, segs)
        want = phi[n] + mean[j] - mean[i[n]] + 0.7 * (chol[j] @ z[n])
        want[free:] = mean[j, free:]
        np.testing.assert_allclose(one[n], want, rtol=0, atol=1e-12, err_msg=f"n={n}")
        assert nxt[n] == j
    # the walk's fixed directions really are fixed: without dims they move
    plain, _ = dynamics.propagate(pair[2], jnp.asarray(phi), jnp.asarray(i), jnp.asarray(z), 0.7)
    walkers = i < 7
    assert np.abs(np.asarray(plain)[walkers, 1:] - one[walkers, 1:]).min() > 1e-6


def test_the_posture_filter_skips_the_directions_an_action_does_not_move_in(pair):
    walk, reach, _, segs = pair
    # σ = 0 in the walk's fixed directions: checked, every walk prediction would be rejected
    sig = np.asarray(walk.sigma).copy()
    sig[:, 1:] = 0.0
    m = combined.combine([walk._replace(sigma=jnp.asarray(sig)), reach], ["walk", "reach"], dims=[1, 3])
    rng = np.random.default_rng(14)
    M = 300
    mean, sigma = np.asarray(m.mean), np.asarray(m.sigma)
    i = rng.integers(0, 12, size=M)
    rate = rng.uniform(0.5, 2.0, size=M)
    k = 1.5

    @jax.jit
    def both(m, phi_rate, phi_one, i, rate):
        pos = frame_index.fractional_frames(m, i, rate)
        nxt = frame_index.successor(m, i)
        return posture_filter.accept_at(m, phi_rate, pos, k, 3), posture_filter.accept(m, phi_one, nxt, k, 3)

    mu = np.stack([ref_interp(mean, a, r, segs) for a, r in zip(i, rate)])
    sd = np.stack([ref_interp(sigma, a, r, segs) for a, r in zip(i, rate)])
    nx = np.array([ref_offset(a, 1, segs) for a in i])
    phi_rate = mu + 1.2 * np.maximum(sd, 0.3) * rng.normal(size=(M, B))
    phi_one = mean[nx] + 1.2 * np.maximum(sigma[nx], 0.3) * rng.normal(size=(M, B))
    got_rate, got_one = map(np.asarray, both(m, *map(jnp.asarray, (phi_rate, phi_one, i, rate))))
    for got, phi, mu_, sd_ in ((got_rate, phi_rate, mu, sd), (got_one, phi_one, mean[nx], sigma[nx])):
        inside = np.abs(phi - mu_) < k * sd_
        want = np.where(i < 7, inside[:, 0], inside.all(axis=-1))
        np.testing.assert_array_equal(got, want)
        assert 0 < want[i < 7].sum() < (i < 7).sum() and 0 < want[i >= 7].sum()


# ----------------------------------------------------------------------------- 5. posture filter


def test_accept_at_matches_reference(pair):
    walk, reach, m, segs = pair
    rng = np.random.default_rng(13)
    M = 300
    mean, sigma = np.asarray(m.mean), np.asarray(m.sigma)
    i = rng.integers(0, 12, size=M)
    rate = rng.uniform(0.5, 2.0, size=M)
    mu = np.stack([ref_interp(mean, a, r, segs) for a, r in zip(i, rate)])
    sd = np.stack([ref_interp(sigma, a, r, segs) for a, r in zip(i, rate)])
    phi = mu + 1.2 * sd * rng.normal(size=(M, B))
    phi[0] = np.nan
    k = 1.5

    @jax.jit
    def accept(m, phi, i, rate):
        pos = frame_index.fractional_frames(m, i, rate)
        return {bf: posture_filter.accept_at(m, phi, pos, k, bf) for bf in (0, 1, 2, 3)}

    got = jax.tree_util.tree_map(np.asarray, accept(m, jnp.asarray(phi), jnp.asarray(i), jnp.asarray(rate)))
    for b_filt in (1, 2, 3):
        with np.errstate(invalid="ignore"):
            want = np.all(np.abs(phi[:, :b_filt] - mu[:, :b_filt]) < k * sd[:, :b_filt], axis=-1)
        np.testing.assert_array_equal(got[b_filt], want, err_msg=f"b_filt={b_filt}")
        assert 0 < want.sum() < M and not got[b_filt][0]  # both outcomes, and NaN rejected
    assert got[0].all()


# ----------------------------------------------------------------------------- 6. combine / files


def _fields_equal(a, b_, names=("mean", "sigma", "direction", "noise_cov", "noise_chol", "cyclic", "d", "fps")):
    for f in names:
        np.testing.assert_array_equal(np.asarray(getattr(a, f)), np.asarray(getattr(b_, f)), err_msg=f)
    for f in ASpace._fields:
        np.testing.assert_array_equal(np.asarray(getattr(a.space, f)), np.asarray(getattr(b_.space, f)), err_msg=f)


def test_combine_split_select(pair):
    walk, reach, m, segs = pair
    np.testing.assert_array_equal(m.mean, np.concatenate([walk.mean, reach.mean]))
    np.testing.assert_array_equal(m.noise_chol, np.concatenate([walk.noise_chol, reach.noise_chol]))
    np.testing.assert_allclose(
        m.generic_cov, (np.asarray(walk.generic_cov) + np.asarray(reach.generic_cov)) / 2, atol=1e-15
    )
    np.testing.assert_allclose(m.lengths, (np.asarray(walk.lengths) + np.asarray(reach.lengths)) / 2, atol=1e-15)
    seg = m.segments
    np.testing.assert_array_equal(seg.action, [0] * 7 + [1] * 5)
    np.testing.assert_array_equal(seg.start, [0, 7])
    np.testing.assert_array_equal(seg.length, [7, 5])
    np.testing.assert_array_equal(seg.cyclic, [True, False])
    assert tuple(seg.names) == ("walk", "reach")
    parts = combined.split(m)
    assert len(parts) == 2
    for orig, part in zip((walk, reach), parts):
        _fields_equal(orig, part)
        assert part.segments is None
        np.testing.assert_array_equal(part.generic_cov, m.generic_cov)
    _fields_equal(combined.select(m, "reach"), reach)
    _fields_equal(combined.select(m, "walk"), walk)
    again = combined.combine(parts, m.action_names)
    _fields_equal(
        again,
        m,
        names=("mean", "sigma", "direction", "noise_cov", "noise_chol", "generic_cov", "cyclic", "d", "fps", "lengths"),
    )
    for a, b_ in zip(again.segments[:4], m.segments[:4]):
        np.testing.assert_array_equal(a, b_)
    assert combined.split(walk) == [walk]
    # a model of several actions passes through jit (the names are static)
    np.testing.assert_array_equal(
        jax.jit(lambda mm: frame_index.successor(mm, jnp.arange(12)))(m), frame_index.successor(m, np.arange(12))
    )

    with pytest.raises(ValueError, match="aSpace"):
        combined.combine([walk, make_model(5, B, DWIN, False, make_space(B, seed=9), seed=3)], ["a", "b"])
    with pytest.raises(ValueError, match="distinct"):
        combined.combine([walk, reach], ["a", "a"])
    with pytest.raises(ValueError, match="one name per model"):
        combined.combine([walk, reach], ["a"])
    with pytest.raises(ValueError, match="several actions"):
        combined.combine([m, reach], ["a", "b"])
    with pytest.raises(ValueError, match="d="):
        combined.combine([walk, reach._replace(d=jnp.asarray(DWIN + 1))], ["a", "b"])
    with pytest.raises(ValueError, match="walk"):
        combined.select(m, "run")
    assert m.segments.dims is None and frame_index.free_dims(m, jnp.arange(12)) is None
    dm = combined.combine([walk, reach], ["walk", "reach"], dims=[2, 3])
    np.testing.assert_array_equal(
        frame_index.free_dims(dm, jnp.array([0, 6, 7, 11])), [[1, 1, 0], [1, 1, 0], [1, 1, 1], [1, 1, 1]]
    )
    for bad in ([2], [0, 3], [2, 4]):
        with pytest.raises(ValueError, match="dims"):
            combined.combine([walk, reach], ["walk", "reach"], dims=bad)


def test_resample_rate_of_a_combined_model_is_per_action(pair):
    walk, reach, m, segs = pair
    r = frame_rate.resample_rate(m, 60.0)
    assert r.action_names == ("walk", "reach")
    for name, orig in (("walk", walk), ("reach", reach)):
        want = frame_rate.resample_rate(orig, 60.0)
        got = combined.select(r, name)
        for f in ("mean", "sigma", "direction", "noise_cov", "noise_chol", "cyclic", "d", "fps"):
            np.testing.assert_allclose(np.asarray(getattr(got, f)), np.asarray(getattr(want, f)), atol=1e-12, err_msg=f)
    np.testing.assert_array_equal(
        r.segments.length, [frame_rate.resample_rate(walk, 60.0).F, frame_rate.resample_rate(reach, 60.0).F]
    )
    np.testing.assert_array_equal(r.segments.cyclic, [True, False])
    # one step at 60 fps spans r = 2 old steps: the generic PF's covariance × r³ (the
    # combined model's, shared), the limb lengths unchanged
    np.testing.assert_allclose(r.generic_cov, 8.0 * np.asarray(m.generic_cov), rtol=1e-12)
    np.testing.assert_array_equal(r.lengths, m.lengths)
    assert float(r.fps) == 60.0 and int(r.d) == 3


def test_save_load_round_trip_and_bad_segments(pair, tmp_path):
    walk, reach, m, segs = pair
    path = tmp_path / "two.npz"
    model_file.save(m, path)
    back = model_file.load(path)
    _fields_equal(
        back,
        m,
        names=("mean", "sigma", "direction", "noise_cov", "noise_chol", "generic_cov", "cyclic", "d", "fps", "lengths"),
    )
    assert back.action_names == ("walk", "reach") and back.n_actions == 2
    for a, b_ in zip(back.segments[:4], m.segments[:4]):
        np.testing.assert_array_equal(a, b_)
    np.testing.assert_array_equal(frame_index.successor(back, np.arange(12)), frame_index.successor(m, np.arange(12)))
    # one action: no segment fields written, none read back
    model_file.save(walk, tmp_path / "one.npz")
    assert model_file.load(tmp_path / "one.npz").segments is None
    with np.load(tmp_path / "one.npz") as z:
        assert "seg_length" not in z.files

    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}

    def write(name, **changes):
        bad = dict(arrays)
        for k, v in changes.items():
            if v is None:
                del bad[k]
            else:
                bad[k] = v
        p = tmp_path / name
        np.savez(p, **bad)
        return p

    with pytest.raises(ValueError, match="seg_length"):
        model_file.load(write("short.npz", seg_length=np.array([7, 4], np.int32)))
    with pytest.raises(ValueError, match="seg_length"):
        model_file.load(write("long.npz", seg_length=np.array([7, 6], np.int32)))
    with pytest.raises(ValueError, match="seg_length"):
        model_file.load(write("shape.npz", seg_length=np.array([12], np.int32)))
    with pytest.raises(ValueError, match="action_names"):
        model_file.load(write("names.npz", action_names=np.array(["a", "a"])))
    with pytest.raises(ValueError, match="seg_cyclic"):
        model_file.load(write("missing.npz", seg_cyclic=None))
    assert back.segments.dims is None and "seg_dims" not in arrays

    # the directions each action moves in are kept; a file without them moves in all
    model_file.save(combined.combine([walk, reach], ["walk", "reach"], dims=[2, 3]), tmp_path / "dims.npz")
    np.testing.assert_array_equal(model_file.load(tmp_path / "dims.npz").segments.dims, [2, 3])
    np.testing.assert_array_equal(
        frame_rate.resample_rate(model_file.load(tmp_path / "dims.npz"), 60.0).segments.dims, [2, 3]
    )
    for name, v in (
        ("dims0.npz", np.array([0, 3], np.int32)),
        ("dims4.npz", np.array([2, 4], np.int32)),
        ("dims_shape.npz", np.array([2], np.int32)),
        ("dims_float.npz", np.array([2.0, 3.0])),
    ):
        with pytest.raises(ValueError, match="seg_dims"):
            model_file.load(write(name, seg_dims=v))


# ----------------------------------------------------------------------------- 7. nested aSpace


def test_fit_nested_keeps_the_first_groups_own_coordinates():
    rng = np.random.default_rng(17)
    g0 = rng.normal(size=(300, 36)) * np.linspace(2.0, 0.1, 36)
    g1 = rng.normal(size=(200, 36)) * np.linspace(0.1, 1.5, 36) + 0.5 * rng.normal(size=36)
    g2 = rng.normal(size=(150, 36)) * rng.uniform(0.1, 1.0, size=36) - 0.3
    b = (4, 3, 2)
    sp = aspace.fit_nested([g0, g1, g2], b)
    own = aspace.fit(g0, b=4)
    assert sp.b == 9
    Bm = np.asarray(sp.basis)
    np.testing.assert_allclose(Bm.T @ Bm, np.eye(9), atol=1e-10)
    np.testing.assert_allclose(Bm[:, :4].T @ Bm[:, 4:], 0.0, atol=1e-10)
    np.testing.assert_allclose(Bm[:, 4:7].T @ Bm[:, 7:], 0.0, atol=1e-10)
    np.testing.assert_allclose(sp.mean, own.mean, atol=1e-12)
    np.testing.assert_allclose(np.asarray(aspace.project(sp, g0))[:, :4], aspace.project(own, g0), atol=1e-10)
    np.testing.assert_allclose(sp.eigvals[:4], own.eigvals, rtol=1e-10)
    # each later group: the top eigen-directions of its uncentred residual second moment
    mu = g0.mean(axis=0)
    for g, lo, hi in ((g1, 4, 7), (g2, 7, 9)):
        U = Bm[:, :lo]
        r = (g - mu) - (g - mu) @ U @ U.T
        Mm = r.T @ r / len(g)
        w = np.sort(np.linalg.eigvalsh(Mm))[::-1][: hi - lo]
        np.testing.assert_allclose(sp.eigvals[lo:hi], w, rtol=1e-8)
        V = Bm[:, lo:hi]
        np.testing.assert_allclose(V.T @ Mm @ V, np.diag(w), atol=1e-8)
    with pytest.raises(ValueError, match="one count per group"):
        aspace.fit_nested([g0, g1], (4,))


# ----------------------------------------------------------------------------- 8. rate draw


def _np_v_phi(past, phi):
    X = np.concatenate([past, phi[None]], axis=0)
    steps = np.diff(X, axis=0)
    n = np.linalg.norm(steps, axis=-1, keepdims=True)
    steps = np.where(n > 0, steps / np.where(n > 0, n, 1), 0.0)
    v = steps.sum(axis=0)
    return v / np.linalg.norm(v)


@pytest.fixture(scope="module")
def rate_draw():
    """A tiny model of two actions (F = 5 + 4, b=2, d=3), a history played at rate 0.8
    near window 2, a particle near ψ̄_2, and the NumPy enumeration of log s_{r,i}
    (eq. 5.4 with the window played at r) and of the shared parts shared_r(i)."""
    d, b = 3, 2
    space = make_space(b, seed=4)
    m = combined.combine(
        [make_model(5, b, d, True, space, seed=21, scale=1.5), make_model(4, b, d, False, space, seed=22, scale=1.5)],
        ["a", "b"],
    )
    segs = segs_of([5, 4], [True, False])
    rates, alpha = (0.8, 1.0, 1.25), 1.5
    mean, eig, dirs = np.asarray(m.mean), np.asarray(space.eigvals), np.asarray(m.direction)
    rng = np.random.default_rng(23)
    past = np.stack([ref_interp(mean, 2, -(d - 1 - k) * 0.8, segs) for k in range(d - 1)])
    past = past + 0.1 * rng.normal(size=(d - 1, b))
    phi0 = mean[2] + 0.1 * rng.normal(size=b)
    v = _np_v_phi(past, phi0)
    shared = np.array(
        [
            [
                sum(maha(ref_interp(mean, i, -(d - 1 - k) * r, segs), past[k], eig) for k in range(d - 1))
                for i in range(m.F)
            ]
            for r in rates
        ]
    )
    own = np.array([-maha(mean[i], phi0, eig) + alpha * np.log((float(v @ dirs[i]) + 1) / 2) for i in range(m.F)])
    log_s = own[None, :] - shared  # (R,F)
    params = TrackerParams.defaults(alpha=alpha, noise_scale=0.0)
    prop = proposals.learnt(m, params, 0, rates=rates)
    state = TrackerState(
        particles=jnp.asarray(phi0[None]),
        log_weights=jnp.zeros(1),
        history=jnp.asarray(past),
        estimate=jnp.asarray(phi0),
        key=jax.random.key(0),
    )
    rho = 0  # the parent's rate (index) in the sticky draw

    @jax.jit
    def draws(key, state):
        """M_DRAW predictions from the one parent: with no rate kept (aux None), and with
        the parent's rate ρ kept; the initial aux."""
        state = state._replace(cache=prop.cache(state))
        parents = jnp.zeros((M_DRAW,), jnp.int32)
        free = prop.sample(key, state, parents, None, prop.prepare(state, None))
        kept = state._replace(aux={"window": jnp.asarray([2], jnp.int32), "rate": jnp.asarray([rho], jnp.int32)})
        sticky = prop.sample(key, kept, parents, None, prop.prepare(kept, None))
        return state.cache, free, sticky, prop.initial_aux(state)

    old, proposals.ACTION_SWITCH = proposals.ACTION_SWITCH, 0.0  # the match alone (read when traced)
    try:
        cache, free, sticky, aux0 = draws(jax.random.key(1), state)
    finally:
        proposals.ACTION_SWITCH = old
    return dict(
        m=m,
        segs=segs,
        rates=rates,
        phi0=phi0,
        shared=shared,
        log_s=log_s,
        prop=prop,
        state=state,
        params=params,
        cache=cache,
        free=free,
        sticky=sticky,
        aux0=aux0,
        rho=rho,
    )


M_DRAW = 20000


def _draws(rd, drawn):
    """The (rate, window) each prediction came from, counted: with noise_scale 0 a
    prediction is φ + ψ̄(i+r) − ψ̄_i, one point per (r, i)."""
    m, segs, rates, phi0 = rd["m"], rd["segs"], rd["rates"], rd["phi0"]
    mean, F = np.asarray(m.mean), m.F
    phi, ok, aux = drawn
    assert bool(jnp.all(ok)) and set(aux) == {"window", "rate"}
    ri, phi = np.asarray(aux["rate"]), np.asarray(phi)
    pred = np.array([[phi0 + ref_interp(mean, i, r, segs) - mean[i] for i in range(F)] for r in rates])  # (R,F,b)
    for r_ in range(len(rates)):
        assert (np.linalg.norm(pred[r_][:, None] - pred[r_][None], axis=-1) + np.eye(F)).min() > 1e-6
    dist = np.linalg.norm(phi[:, None, :] - pred[ri], axis=-1)  # (M,F)
    i = np.argmin(dist, axis=1)
    assert dist[np.arange(M_DRAW), i].max() < 1e-9
    # the window kept for the next frame: the frame nearest the position reached
    nearest = np.array([[ref_nearest(i_, r, segs) for i_ in range(F)] for r in rates])
    np.testing.assert_array_equal(np.asarray(aux["window"]), nearest[ri, i])
    counts = np.zeros((len(rates), F))
    np.add.at(counts, (ri, i), 1)
    return counts


def _assert_frequencies(counts, p):
    M = counts.sum()
    freq = counts / M
    se = np.sqrt(p * (1 - p) / M)
    assert np.abs(freq - p).max() < 0.02, (np.round(freq, 3), np.round(p, 3))
    assert np.all(np.abs(freq - p) <= 5 * se + 1e-3), (np.round(freq, 3), np.round(p, 3))
    chi2 = np.sum((counts - M * p) ** 2 / (M * p))
    assert chi2 < 3 * p.size, chi2  # mean p.size − 1 under the null


def test_rate_and_window_are_drawn_jointly_from_eq_5_4(rate_draw):
    """No rate kept yet (state.aux None): (r, i) ∝ s_{r,i} over every rate and window."""
    rd = rate_draw
    log_s = rd["log_s"]
    p = np.exp(log_s - log_s.max())
    p /= p.sum()
    # the draw is informative: the rate matters, and not the same way for every window
    pr_given_i = p / p.sum(axis=0, keepdims=True)
    assert np.ptp(pr_given_i, axis=0).max() > 0.3 and p.max() < 0.3 and p.sum(axis=1).max() > 0.45
    cache = rd["cache"]
    np.testing.assert_allclose(cache["per_rate"], rd["shared"], rtol=1e-12)
    np.testing.assert_allclose(cache["shared"], -np.log(np.exp(-rd["shared"]).sum(0)), rtol=1e-12)
    _assert_frequencies(_draws(rd, rd["free"]), p)


def test_rate_draw_with_the_parents_rate_is_sticky(rate_draw):
    """With a parent's rate ρ kept (aux["rate"]): i from the rate-marginal Σ_r s_{r,i},
    then r | i, ρ ∝ exp(−shared_r(i)) · ((1−ε)[r = ρ] + ε/R), ε = RATE_SWITCH."""
    rd = rate_draw
    aux0 = rd["aux0"]
    assert set(aux0) == {"window", "rate"}
    np.testing.assert_array_equal(aux0["rate"], [1])  # the index of rate 1.0
    np.testing.assert_array_equal(aux0["window"], [-1])
    R, eps, rho = len(rd["rates"]), proposals.RATE_SWITCH, rd["rho"]
    log_s, shared = rd["log_s"], rd["shared"]
    p_i = np.exp(log_s - log_s.max()).sum(axis=0)
    p_i /= p_i.sum()
    prior = (1 - eps) * (np.arange(R) == rho) + eps / R
    w = np.exp(-shared) * prior[:, None]
    q = p_i[None, :] * w / w.sum(axis=0, keepdims=True)
    assert np.ptp(q.sum(axis=1)) > 0.3  # the prior shows
    _assert_frequencies(_draws(rd, rd["sticky"]), q)


def test_action_switch_moves_to_the_other_actions_best_window(rate_draw, monkeypatch):
    """A switch move (every prediction, ACTION_SWITCH = 1) goes to the other action's
    window of largest s for the parent and starts from that action's mean posture:
    φ′ = ψ̄_{i+1} with no noise."""
    rd = rate_draw
    m, st, log_s = rd["m"], rd["state"], rd["log_s"]
    monkeypatch.setattr(proposals, "ACTION_SWITCH", 1.0)
    prop = proposals.learnt(m, rd["params"], 0)  # one rate: row 1 of log_s (rate 1.0)

    @jax.jit
    def draw(key, st):
        st = st._replace(cache=prop.cache(st), aux={"window": jnp.asarray([2], jnp.int32)})  # parent in action a
        return prop.sample(key, st, jnp.zeros((64,), jnp.int32), None, prop.prepare(st, None))

    phi, ok, aux = draw(jax.random.key(3), st)
    # the parent sits near ψ̄_2 of action a (frames 0-4): every move goes to action b (5-8)
    best = 5 + int(np.argmax(log_s[1, 5:]))
    nxt = min(best + 1, 8)  # b is not cyclic
    np.testing.assert_array_equal(np.asarray(aux["window"]), nxt)
    np.testing.assert_allclose(np.asarray(phi), np.broadcast_to(np.asarray(m.mean)[nxt], phi.shape), atol=1e-12)
    assert bool(jnp.all(ok))


def test_switch_windows_search_only_the_switching_rows(pair, monkeypatch):
    """`_switch_windows` against a NumPy argmax over the parent's row restricted to the
    new action's frames; predictions that do not switch keep their window; beyond the
    static cap K the extra switches are dropped (never a wrong window)."""
    _, _, m, _ = pair  # frames 0-6: walk, 7-11: reach
    rng = np.random.default_rng(5)
    N, FP, M = 6, 16, 40
    w = rng.uniform(size=(N, FP))
    w[:, m.F :] = 0.0  # the table's padding
    parents = rng.integers(0, N, size=M)
    sw = rng.uniform(size=M) < 0.7
    new_a = rng.integers(0, 2, size=M)
    i0 = rng.integers(0, m.F, size=M)
    action = np.r_[np.zeros(7, int), np.ones(5, int)]

    def ref(sw_):
        out = i0.copy()
        for j in np.where(sw_)[0]:
            cols = np.where(action == new_a[j])[0]
            out[j] = cols[np.argmax(w[parents[j], cols])]
        return out

    fn = jax.jit(lambda *a: proposals._switch_windows(m, *a))
    args = [jnp.asarray(a) for a in (w, parents, sw, new_a, i0.astype(np.int32))]
    monkeypatch.setattr(proposals, "ACTION_SWITCH", 1.0)  # K = M: every switch kept
    i, kept = fn(*args)
    np.testing.assert_array_equal(np.asarray(kept), sw)
    np.testing.assert_array_equal(np.asarray(i), ref(sw))
    monkeypatch.setattr(proposals, "ACTION_SWITCH", 0.0)  # K = 16: the first 16 switch
    i, kept = jax.jit(lambda *a: proposals._switch_windows(m, *a))(*args)
    first = sw & (np.cumsum(sw) <= 16)
    assert sw.sum() > 16
    np.testing.assert_array_equal(np.asarray(kept), first)
    np.testing.assert_array_equal(np.asarray(i), ref(first))


def test_one_rate_is_the_thesis_proposal_draw_for_draw(rate_draw):
    rd = rate_draw
    m, st = rd["m"], rd["state"]
    params = rd["params"]._replace(noise_scale=jnp.asarray(0.4))
    rng = np.random.default_rng(29)
    st = st._replace(
        particles=jnp.asarray(rd["phi0"][None] + 0.05 * rng.normal(size=(6, 2))), log_weights=jnp.zeros(6), cache=None
    )
    parents = jnp.asarray([0, 1, 2, 3, 4, 5, 0, 1])
    props = (proposals.learnt(m, params, 2), proposals.learnt(m, params, 2, rates=(1.0,)))

    @jax.jit
    def run(key, st):
        outs = []
        for pr in props:
            s_ = st._replace(cache=pr.cache(st))
            s_ = s_._replace(aux=pr.initial_aux(s_))
            outs.append(pr.sample(key, s_, parents, None, pr.prepare(s_, None)))
        return outs

    outs = run(jax.random.key(5), st)
    for o in outs[1:]:
        np.testing.assert_array_equal(o[0], outs[0][0])
        np.testing.assert_array_equal(o[1], outs[0][1])
        assert set(o[2]) == {"window"}
        np.testing.assert_array_equal(o[2]["window"], outs[0][2]["window"])
    # the thesis's posture filter (eq. 5.7 on 2 dims) at the window kept, by hand
    mean, sigma = np.asarray(m.mean), np.asarray(m.sigma)
    phi, ok, aux = (np.asarray(a) for a in (outs[0][0], outs[0][1], outs[0][2]["window"]))
    want = np.all(np.abs(phi[:, :2] - mean[aux, :2]) < float(params.k) * sigma[aux, :2], axis=-1)
    np.testing.assert_array_equal(ok, want)


# ----------------------------------------------------------------------------- 9. config


def test_rates_config_is_checked(pair):
    for bad in ((), (0,), (0.0, 1.0), (1.0, 1.0), ("a",), (float("nan"),), (5.0,), None):
        with pytest.raises(ValueError, match="rates"):
            TrackerConfig(rates=bad)
    cfg = TrackerConfig(rates=[0.8, 1.2])
    assert cfg.rates == (0.8, 1.2) and isinstance(cfg.rates, tuple)
    assert TrackerConfig(rates=1.1).rates == (1.1,)
    assert TrackerConfig().rates == (1.0,)
    hash(cfg)  # still a static jit argument
    # a window at the fastest rate must fit in the shortest action (F=5): 3·2.0 ≥ 5
    m = pair[2]
    with pytest.raises(ValueError, match="rates"):
        tracker.build(m, TrackerConfig(d=DWIN, rates=(1.0, 2.0)))
    tracker.build(m, TrackerConfig(d=DWIN, rates=(1.0, 1.3)))  # 3·1.3 < 5


# ----------------------------------------------------------------------------- 10. end to end


D_E2E = 5
T_E2E = 10


@pytest.fixture(scope="module")
def walks():
    """A synthetic walk (A) in a walker-fitted aSpace, and for a far (3 sd) and a near
    (0.5 sd) shift: the same walk shifted in aSpace (B), the model of both actions,
    and ground truth generated from B's mean (B's frames 7, 8, …, one per frame)."""
    motions = synthetic.walker(seed=0, n_subjects=2, n_cycles=2, trials_per_subject=1)
    J = np.asarray(motions[0].joints)
    psi = np.asarray(jax.jit(body.directions)(jnp.asarray(np.concatenate([np.asarray(mm.joints) for mm in motions]))))
    space = aspace.fit(psi, b=4)
    x = np.asarray(aspace.project(space, psi[: len(J)]))
    cycle = x[::3][:40]  # about one cycle at 40 fps
    F, b = cycle.shape
    eig = np.asarray(space.eigvals)

    def one(mean):
        cov = np.broadcast_to(np.diag(0.02 * eig), (F, b, b)).copy()
        return am.ActionModel(
            mean=jnp.asarray(mean),
            sigma=jnp.asarray(np.broadcast_to(0.3 * np.sqrt(eig), (F, b)).copy()),
            direction=jnp.asarray(am.directions(mean, D_E2E, True)),
            noise_cov=jnp.asarray(cov),
            noise_chol=jnp.asarray(np.linalg.cholesky(cov)),
            generic_cov=jnp.asarray(np.diag(0.05 * eig)),
            cyclic=jnp.asarray(True),
            d=jnp.asarray(D_E2E),
            space=space,
            fps=jnp.asarray(40.0),
        )

    a = one(cycle)
    lengths = np.asarray(body.limb_lengths(jnp.asarray(J)))
    T = D_E2E + T_E2E
    roots = np.stack([1.3 * np.arange(T) / 40.0, np.full(T, 0.9), np.zeros(T)], axis=-1)
    cam = camera.lateral(roots)

    @jax.jit
    def observed(xs):
        """Observations and contexts of the frames after the first d, from aSpace postures."""
        gt = body.forward(aspace.reconstruct(space, xs), jnp.asarray(lengths), jnp.asarray(roots))
        return (
            tracker.observe(cam, gt[D_E2E:]),
            tracker.make_contexts(cam, jnp.asarray(roots[D_E2E:]), jnp.asarray(lengths)),
        )

    out = {}
    for name, sd in (("far", 3.0), ("near", 0.5)):
        shift = np.zeros(b)
        shift[:2] = sd * np.sqrt(eig[:2])
        bm = one(cycle + shift)
        xs = (cycle + shift)[np.arange(7, 7 + T) % F]
        data = (jnp.asarray(xs[:D_E2E]),) + observed(jnp.asarray(xs))
        out[name] = (bm, combined.combine([a, bm], ["walk", "shifted"]), xs, data)
    return out


@functools.partial(jax.jit, static_argnames=("config",))
def _track(key, model, initial, obs, ctxs, config):
    """The default tracker's run (model traced: models of one structure share a compile)."""
    trk = tracker.build(model, config, TrackerParams.defaults())
    return trk.run(trk.init(key, initial), obs, ctxs)


def _weight_shares(final, F_a, rates=None):
    """NumPy: the weight share of the particles' windows per action, and their weighted
    mean rate, from a filter state."""
    lw = np.asarray(final.log_weights)
    pi = np.exp(lw - lw.max())
    pi /= pi.sum()
    win = np.asarray(final.aux["window"])
    assert win.min() >= 0 and win.max() < 2 * F_a
    post = np.array([pi[win < F_a].sum(), pi[win >= F_a].sum()])
    return post, (None if rates is None else float(np.sum(pi * np.asarray(rates)[np.asarray(final.aux["rate"])])))


def test_action_posterior_of_a_filter_on_two_actions(walks):
    cfg = TrackerConfig.defaults("npft", n_particles=64, d=D_E2E)
    bm, m, xs, data = walks["far"]
    final, out = _track(jax.random.key(0), m, *data, cfg)
    post = np.asarray(out.action_posterior)
    assert post.shape == (T_E2E, 2)
    np.testing.assert_allclose(post.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(post[2:, 1] > 0.9), post
    np.testing.assert_array_equal(np.asarray(out.rate), 1.0)
    np.testing.assert_allclose(post[-1], _weight_shares(final, 40)[0], atol=1e-12)
    err = np.abs(np.asarray(out.estimate) - xs[D_E2E:]) / np.sqrt(np.asarray(bm.space.eigvals))
    assert err.mean() < 0.5, err.mean()  # in B's standard deviations; measured 0.07

    # near actions (same compile): a posterior between 0 and 1, still the weight share
    bm, m, xs, data = walks["near"]
    final, out = _track(jax.random.key(0), m, *data, cfg)
    post = np.asarray(out.action_posterior)
    np.testing.assert_allclose(post.sum(axis=1), 1.0, atol=1e-12)
    assert post[:, 1].mean() > 0.5 and post[:, 1].min() < 0.9999, post
    np.testing.assert_allclose(post[-1], _weight_shares(final, 40)[0], atol=1e-12)


def test_playback_rates_in_the_filter(walks):
    rates = (0.8, 1.0, 1.25)
    cfg = TrackerConfig.defaults("pft", n_particles=64, d=D_E2E, max_rounds=8, rates=rates)
    bm, m, xs, (initial, obs, ctxs) = walks["far"]
    # built outside jit: `build` reads the segment lengths of a traced model with NumPy
    # (see test_build_with_rates_under_jit)
    trk = tracker.build(m, cfg, TrackerParams.defaults())
    final, out = jax.jit(lambda key: trk.run(trk.init(key, initial), obs, ctxs))(jax.random.key(0))
    post = np.asarray(out.action_posterior)
    np.testing.assert_allclose(post.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(post[2:, 1] > 0.9), post
    rate = np.asarray(out.rate)
    assert rate.shape == (T_E2E,) and np.all((rate >= 0.8 - 1e-12) & (rate <= 1.25 + 1e-12)), rate
    assert np.ptp(rate) > 0  # a weighted mean of drawn rates, not a constant
    want_post, want_rate = _weight_shares(final, 40, rates)
    np.testing.assert_allclose(post[-1], want_post, atol=1e-12)
    np.testing.assert_allclose(rate[-1], want_rate, atol=1e-12)
    assert float(out.predictions.max()) >= 1.0
    err = np.abs(np.asarray(out.estimate) - xs[D_E2E:]) / np.sqrt(np.asarray(bm.space.eigvals))
    assert err.mean() < 0.5, err.mean()


def test_a_walk_particle_follows_the_mean_in_the_other_actions_directions(walks):
    """A PFT on two actions with dims (2, 4): every particle matched into the walk holds
    ψ̄ of its window in directions 2-3, whatever its history; the shifted action's
    particles move in all four."""
    cfg = TrackerConfig.defaults("pft", n_particles=64, d=D_E2E, max_rounds=8)
    bm, m, xs, data = walks["near"]
    m = combined.combine(combined.split(m), m.action_names, dims=[2, 4])
    final, _ = _track(jax.random.key(3), m, *data, cfg)
    win = np.asarray(final.aux["window"])
    phi, mean = np.asarray(final.particles), np.asarray(m.mean)
    walkers = win < 40
    assert 0 < walkers.sum() < len(win)
    np.testing.assert_array_equal(phi[walkers, 2:], mean[win[walkers], 2:])
    assert np.abs(phi[~walkers, 2:] - mean[win[~walkers], 2:]).min() > 0


def test_build_with_rates_under_jit(pair):
    m = pair[2]
    cfg = TrackerConfig(d=DWIN, rates=(0.9, 1.0))
    jax.jit(lambda mm: tracker.build(mm, cfg).init(jax.random.key(0), mm.mean[:DWIN]).particles)(m)


def test_action_posterior_of_one_action_is_one(walks):
    bm, m, xs, data = walks["far"]
    cfg = TrackerConfig.defaults("npft", n_particles=64, d=D_E2E)
    _, out = _track(jax.random.key(0), bm, *data, cfg)
    assert out.action_posterior.shape == (T_E2E, 1)
    np.testing.assert_array_equal(np.asarray(out.action_posterior), 1.0)
    np.testing.assert_array_equal(np.asarray(out.rate), 1.0)


def test_keypoint_tracking_refuses_a_model_of_several_actions(pair):
    """The world tracker's start search scans one action's phases: a combined model is
    refused by name, before any work, and one of its actions is accepted by `select`."""
    from aspace_jax import world
    from aspace_jax.core import camera

    m = pair[2]._replace(lengths=jnp.full((12,), 0.3), fps=jnp.asarray(120.0))
    pts = np.zeros((5, 15, 2))
    with pytest.raises(ValueError, match=r"one action.*\['walk', 'reach'\].*select"):
        world.track(jax.random.key(0), m, pts, np.ones((5, 15)), camera.default_camera(1280, 720), 30.0)
    assert combined.select(m, "reach").segments is None
