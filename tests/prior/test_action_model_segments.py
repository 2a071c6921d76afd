"""`action_model` for models of several actions (`combine`, segments): frame rules,
fractional positions, combine / split / select, rate resampling and files, each against
a plain NumPy reference (`tests/reference/actions_ref.py`, which never calls the
function it checks: frames, windows and positions by loops over the actions' (start,
length, cyclic) and linear interpolation by hand)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax import prior
from aspace_jax.core.aspace import ASpace
from aspace_jax.prior import matching
from tests.helpers import DWIN, B, make_model, make_space, two_actions
from tests.reference.actions_ref import ref_interp, ref_offset


@pytest.fixture(scope="module")
def pair():
    """A cyclic action (F=7) and a non-cyclic one (F=5) in one aSpace, and their model
    (`helpers.two_actions`)."""
    return two_actions()


# ----------------------------------------------------------------------------- frame rules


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
            nxt=prior.successor(m, ii),
            prev=prior.predecessor(m, ii),
            off={k: prior.offset_frames(m, ii, k) for k in KS},
            grid=prior.offset_frames(m, ii[:, None], jnp.asarray(ks)[None, :]),
            action=prior.frame_action(m, ii),
            walk_action=prior.frame_action(walk, ii[:7]),
            seg=prior.frame_segments(m, ii),
            walk_next=prior.successor(walk, ii[:7]),
            reach_prev=prior.predecessor(reach, ii[:5]),
            reach_off=prior.offset_frames(reach, ii[:5], 2),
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


# ----------------------------------------------------------------------------- positions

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
        i0, i1, w = prior.fractional_frames(m, i, off)
        ii = jnp.arange(12)
        whole = {}
        for k in WHOLE:
            f0, f1, fw = prior.fractional_frames(m, ii, float(k))
            whole[k] = (f0, fw, prior.at_position(m.mean, f0, f1, fw), prior.offset_frames(m, ii, k))
        return dict(
            pos=(i0, i1, w),
            mean=prior.at_position(m.mean, i0, i1, w),
            chol=prior.at_position(m.noise_chol, i0, i1, w),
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
        lambda m: prior.at_position(m.mean, *prior.fractional_frames(m, jnp.asarray([1]), jnp.asarray([off])))
    )(m)
    np.testing.assert_allclose(np.asarray(got)[0], np.asarray(m.mean)[0], atol=1e-12)


# ----------------------------------------------------------------------------- combine / files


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
    parts = prior.split(m)
    assert len(parts) == 2
    for orig, part in zip((walk, reach), parts):
        _fields_equal(orig, part)
        assert part.segments is None
        np.testing.assert_array_equal(part.generic_cov, m.generic_cov)
    _fields_equal(prior.select(m, "reach"), reach)
    _fields_equal(prior.select(m, "walk"), walk)
    again = prior.combine(parts, m.action_names)
    _fields_equal(
        again,
        m,
        names=("mean", "sigma", "direction", "noise_cov", "noise_chol", "generic_cov", "cyclic", "d", "fps", "lengths"),
    )
    for a, b_ in zip(again.segments[:4], m.segments[:4]):
        np.testing.assert_array_equal(a, b_)
    assert prior.split(walk) == [walk]
    # a model of several actions passes through jit (the names are static)
    np.testing.assert_array_equal(
        jax.jit(lambda mm: prior.successor(mm, jnp.arange(12)))(m), prior.successor(m, np.arange(12))
    )

    with pytest.raises(ValueError, match="aSpace"):
        prior.combine([walk, make_model(5, B, DWIN, False, make_space(B, seed=9), seed=3)], ["a", "b"])
    with pytest.raises(ValueError, match="distinct"):
        prior.combine([walk, reach], ["a", "a"])
    with pytest.raises(ValueError, match="one name per model"):
        prior.combine([walk, reach], ["a"])
    with pytest.raises(ValueError, match="several actions"):
        prior.combine([m, reach], ["a", "b"])
    with pytest.raises(ValueError, match="d="):
        prior.combine([walk, reach._replace(d=jnp.asarray(DWIN + 1))], ["a", "b"])
    with pytest.raises(ValueError, match="walk"):
        prior.select(m, "run")
    assert m.segments.dims is None and prior.free_dims(m, jnp.arange(12)) is None
    dm = prior.combine([walk, reach], ["walk", "reach"], dims=[2, 3])
    np.testing.assert_array_equal(
        prior.free_dims(dm, jnp.array([0, 6, 7, 11])), [[1, 1, 0], [1, 1, 0], [1, 1, 1], [1, 1, 1]]
    )
    for bad in ([2], [0, 3], [2, 4]):
        with pytest.raises(ValueError, match="dims"):
            prior.combine([walk, reach], ["walk", "reach"], dims=bad)


def test_resample_rate_of_a_combined_model_is_per_action(pair):
    walk, reach, m, segs = pair
    r = prior.resample_rate(m, 60.0)
    assert r.action_names == ("walk", "reach")
    for name, orig in (("walk", walk), ("reach", reach)):
        want = prior.resample_rate(orig, 60.0)
        got = prior.select(r, name)
        for f in ("mean", "sigma", "direction", "noise_cov", "noise_chol", "cyclic", "d", "fps"):
            np.testing.assert_allclose(np.asarray(getattr(got, f)), np.asarray(getattr(want, f)), atol=1e-12, err_msg=f)
    np.testing.assert_array_equal(
        r.segments.length, [prior.resample_rate(walk, 60.0).F, prior.resample_rate(reach, 60.0).F]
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
    prior.save(m, path)
    back = prior.load(path)
    _fields_equal(
        back,
        m,
        names=("mean", "sigma", "direction", "noise_cov", "noise_chol", "generic_cov", "cyclic", "d", "fps", "lengths"),
    )
    assert back.action_names == ("walk", "reach") and back.n_actions == 2
    for a, b_ in zip(back.segments[:4], m.segments[:4]):
        np.testing.assert_array_equal(a, b_)
    np.testing.assert_array_equal(prior.successor(back, np.arange(12)), prior.successor(m, np.arange(12)))
    # one action: no segment fields written, none read back
    prior.save(walk, tmp_path / "one.npz")
    assert prior.load(tmp_path / "one.npz").segments is None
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
        prior.load(write("short.npz", seg_length=np.array([7, 4], np.int32)))
    with pytest.raises(ValueError, match="seg_length"):
        prior.load(write("long.npz", seg_length=np.array([7, 6], np.int32)))
    with pytest.raises(ValueError, match="seg_length"):
        prior.load(write("shape.npz", seg_length=np.array([12], np.int32)))
    with pytest.raises(ValueError, match="action_names"):
        prior.load(write("names.npz", action_names=np.array(["a", "a"])))
    with pytest.raises(ValueError, match="seg_cyclic"):
        prior.load(write("missing.npz", seg_cyclic=None))
    assert back.segments.dims is None and "seg_dims" not in arrays

    # the directions each action moves in are kept; a file without them moves in all
    prior.save(prior.combine([walk, reach], ["walk", "reach"], dims=[2, 3]), tmp_path / "dims.npz")
    np.testing.assert_array_equal(prior.load(tmp_path / "dims.npz").segments.dims, [2, 3])
    np.testing.assert_array_equal(prior.resample_rate(prior.load(tmp_path / "dims.npz"), 60.0).segments.dims, [2, 3])
    for name, v in (
        ("dims0.npz", np.array([0, 3], np.int32)),
        ("dims4.npz", np.array([2, 4], np.int32)),
        ("dims_shape.npz", np.array([2], np.int32)),
        ("dims_float.npz", np.array([2.0, 3.0])),
    ):
        with pytest.raises(ValueError, match="seg_dims"):
            prior.load(write(name, seg_dims=v))
