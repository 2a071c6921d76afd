"""Gait parameters (aspace_jax.evaluation.gait_parameters): on a walk whose feet are
planted at known places and times (tests.helpers.planted_walk) every value equals the
construction, computed here by hand; the contact rule's parts (speed, height, the
cleaning of short phases) each matter; real CMU walks give physiological values."""

import warnings

import numpy as np
import pytest

from aspace_jax.core import body
from aspace_jax.evaluation.gait_parameters import EventConfig, gait_parameters
from aspace_jax.io import mocap
from tests.helpers import PLANTED, planted_contacts, planted_walk

FPS = PLANTED["fps"]


def _hand_runs(mask):
    """[start, stop) of each run of True, by walking the frames."""
    out, start = [], None
    for t, m in enumerate(list(mask) + [False]):
        if m and start is None:
            start = t
        elif not m and start is not None:
            out.append((start, t))
            start = None
    return out


def _hand_strides(contact):
    """(HS₀, TO, HS₁, HSₒ, TOₒ) of each foot from the contacts of the construction."""
    T = len(contact)
    runs = [_hand_runs(contact[:, s]) for s in range(2)]
    out = []
    for s in range(2):
        own, other = runs[s], runs[1 - s]
        rows = []
        for (a0, b0), (a1, _b1) in zip(own[:-1], own[1:]):
            o_hs = [a for a, _ in other if a0 < a < a1 and a > 0]
            o_to = [b for _, b in other if a0 < b < a1 and b < T]
            if a0 > 0 and len(o_hs) == 1 and len(o_to) == 1:
                rows.append((a0, b0, a1, o_hs[0], o_to[0]))
        out.append(rows)
    return out


def _hand_angles(J, d, s):
    """Hip flexion (the construction's ±25° cosine) and knee flexion as 180° − the angle
    at the knee between the thigh and the shank projected on the plane of d and up."""
    P = PLANTED
    t = np.arange(len(J))
    hip = 25.0 * np.cos(2 * np.pi * (t - P["first"][0]) / P["stride"] + s * np.pi)
    h, k, f = [(body.L_HIP, body.L_KNEE, body.L_HEEL), (body.R_HIP, body.R_KNEE, body.R_HEEL)][s]
    plane = lambda v: np.stack([v @ d, v[:, 1]], axis=-1)  # noqa: E731
    a, b = plane(J[:, h] - J[:, k]), plane(J[:, f] - J[:, k])
    cos = np.sum(a * b, axis=-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    return hip, 180.0 - np.degrees(np.arccos(cos))


def _hand_curve(angle, rows):
    curves = []
    for h0, _to, h1, _o, _oo in rows:
        x = [h0 + i * (h1 - h0) / 100.0 for i in range(101)]
        curves.append(np.interp(x, np.arange(len(angle)), angle))
    curves = np.array(curves)
    n = len(curves)
    mean = curves.sum(0) / n
    return mean, np.sqrt(((curves - mean) ** 2).sum(0) / (n - 1))


def test_a_planted_walk_gives_its_construction():
    P = PLANTED
    J, d, n = planted_walk()
    g = gait_parameters(J, FPS)
    contact = planted_contacts(len(J))
    np.testing.assert_array_equal(g.contact, contact)
    rows = _hand_strides(contact)
    assert [len(r) for r in rows] == [3, 2]
    for s, side in enumerate((g.left, g.right)):
        np.testing.assert_array_equal(side.strides, np.array(rows[s]))
    S, share, stride_s = P["S"], P["share"], P["stride"] / FPS
    # by construction: strides of S, the left foot stepping (1 − share)·S past the right,
    # the right share·S past the left, W apart, the pelvis at S per stride
    np.testing.assert_allclose(g.direction, d, atol=1e-12)
    np.testing.assert_allclose([g.left.stride_length, g.right.stride_length, g.stride_length], S, atol=1e-9)
    np.testing.assert_allclose([g.left.step_length, g.right.step_length], [(1 - share) * S, share * S], atol=1e-9)
    np.testing.assert_allclose(g.step_length, (3 * (1 - share) * S + 2 * share * S) / 5, atol=1e-9)
    np.testing.assert_allclose([g.left.step_width, g.right.step_width, g.step_width], P["W"], atol=1e-9)
    np.testing.assert_allclose(g.speed, S / stride_s, atol=1e-9)
    np.testing.assert_array_equal(g.span, [20, 350])
    # times from the frames of the events: left steps 130 − 72 frames, right 182 − 130
    step_l, step_r = (130 - 72) / FPS, (182 - 130) / FPS
    np.testing.assert_allclose([g.left.step_time, g.right.step_time], [step_l, step_r], atol=1e-12)
    np.testing.assert_allclose(g.step_time, (3 * step_l + 2 * step_r) / 5, atol=1e-12)
    np.testing.assert_allclose(g.cadence, 60.0 / ((3 * step_l + 2 * step_r) / 5), atol=1e-9)
    np.testing.assert_allclose([g.left.stride_time, g.right.stride_time, g.stride_time], stride_s, atol=1e-12)
    stance = 100.0 * np.array(P["stance"]) / P["stride"]
    np.testing.assert_allclose([g.left.stance_pct, g.right.stance_pct], stance, atol=1e-9)
    np.testing.assert_allclose([g.left.swing_pct, g.right.swing_pct], 100.0 - stance, atol=1e-9)
    # the other foot's events: in the left strides the right leaves 6 frames in (26 − 20,
    # 136 − 130) and lands 52 frames in; in the right strides the left 8 and 58 frames in
    np.testing.assert_allclose(g.left.opposite_toe_off_pct, 100 * 6 / 110, atol=1e-9)
    np.testing.assert_allclose(g.left.opposite_heel_strike_pct, 100 * 52 / 110, atol=1e-9)
    np.testing.assert_allclose(g.right.opposite_toe_off_pct, 100 * 8 / 110, atol=1e-9)
    np.testing.assert_allclose(g.right.opposite_heel_strike_pct, 100 * 58 / 110, atol=1e-9)
    both = contact.all(axis=1)
    ds = [[100 * both[h0:h1].sum() / (h1 - h0) for h0, _, h1, _, _ in r] for r in rows]
    np.testing.assert_allclose([g.left.double_support_pct, g.right.double_support_pct], [np.mean(x) for x in ds])
    np.testing.assert_allclose(g.double_support_pct, np.mean(ds[0] + ds[1]), atol=1e-9)
    for s, side in enumerate((g.left, g.right)):
        hip, knee = _hand_angles(J, d, s)
        for curve, angle in ((side.hip, hip), (side.knee, knee)):
            mean, sd = _hand_curve(angle, rows[s])
            np.testing.assert_allclose(curve.mean, mean, atol=1e-6)
            np.testing.assert_allclose(curve.sd, sd, atol=1e-6)
        peak = np.mean([knee[to : h1 + 1].max() for _h0, to, h1, _o, _oo in rows[s]])
        np.testing.assert_allclose(side.knee_peak_swing, peak, atol=1e-6)
    si = lambda a, b: 200 * abs(a - b) / (a + b)  # noqa: E731
    np.testing.assert_allclose(g.symmetry["step_length"], si((1 - share) * S, share * S), atol=1e-6)
    np.testing.assert_allclose(g.symmetry["step_time"], si(step_l, step_r), atol=1e-6)
    np.testing.assert_allclose(g.symmetry["stance_pct"], si(*stance), atol=1e-6)
    np.testing.assert_allclose(g.symmetry["swing_pct"], si(*(100 - stance)), atol=1e-6)
    assert g.symmetry["step_length"] > 10  # the construction is asymmetric


def test_the_frame_does_not_matter():
    """Turned about the vertical, moved, and given Z up, the walk keeps its gait; the
    walking direction turns with it."""
    J, d, _ = planted_walk()
    base = gait_parameters(J, FPS)
    c, s = np.cos(1.1), np.sin(1.1)
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    moved = J @ R.T + np.array([3.0, 0.4, -2.0])
    z_up = moved[..., [0, 2, 1]] * np.array([1.0, -1.0, 1.0])  # (x, y, z) y up -> (x, −z, y) z up
    for joints, up, direction in ((moved, "y", R @ d), (z_up, "z", (R @ d)[[0, 2, 1]] * [1, -1, 1])):
        g = gait_parameters(joints, FPS, up=up)
        np.testing.assert_allclose(g.direction, direction, atol=1e-12)
        for name in ("speed", "cadence", "stride_length", "step_length", "step_width", "double_support_pct"):
            np.testing.assert_allclose(getattr(g, name), getattr(base, name), atol=1e-9, err_msg=name)
        np.testing.assert_allclose(g.left.knee.mean, base.left.knee.mean, atol=1e-9)
        np.testing.assert_allclose(g.right.hip.mean, base.right.hip.mean, atol=1e-9)


def _hand_speed_contacts(J, foot, pace, k=2):
    """Contacts by the speed rule alone: horizontal speed over ±k frames below the pace."""
    T = len(J)
    out = np.zeros(T, bool)
    for t in range(T):
        a, b = max(t - k, 0), min(t + k, T - 1)
        step = J[b, foot] - J[a, foot]
        out[t] = np.hypot(step[0], step[2]) * FPS / (b - a) < pace
    return out


def test_a_shuffling_foot_is_told_by_its_speed():
    """Feet that never leave the floor by more than 1 cm (under the height threshold):
    the contacts are where the foot is slower than the pelvis."""
    J, _, _ = planted_walk(swing_height=0.01, hold=0)
    pace = PLANTED["S"] / (PLANTED["stride"] / FPS)  # the pelvis's ground speed
    g = gait_parameters(J, FPS)
    for s, foot in enumerate((body.L_HEEL, body.R_HEEL)):
        hand = _hand_speed_contacts(J, foot, pace)
        assert min(b - a for a, b in _hand_runs(hand)) >= 10  # nothing for the cleaning to do
        np.testing.assert_array_equal(g.contact[:, s], hand)
    rows = _hand_strides(g.contact)
    stance = [100 * np.mean([(to - h0) / (h1 - h0) for h0, to, h1, _, _ in r]) for r in rows]
    np.testing.assert_allclose([g.left.stance_pct, g.right.stance_pct], stance, atol=1e-9)


def test_a_foot_still_in_the_air_is_no_contact_and_a_flicker_is_cleaned():
    base = gait_parameters(planted_walk()[0], FPS)
    # the left foot stops 0.3 m up for 15 frames mid-swing; one contact frame of the
    # right foot is lifted (a tracking glitch); the cleaning fills that one frame
    paused = gait_parameters(planted_walk(pause=(0, 10, 15))[0], FPS)
    blip = gait_parameters(planted_walk(blip=(1, 200))[0], FPS)
    for g in (paused, blip):
        np.testing.assert_array_equal(g.contact, base.contact)
        for name in ("speed", "cadence", "stride_length", "step_length", "step_width"):
            np.testing.assert_allclose(getattr(g, name), getattr(base, name), atol=1e-9, err_msg=name)
    # and a contact of a few frames in a swing is dropped: the foot touches down for 7
    # frames mid-swing, 4 of them slow by the central differences, under min_phase_s
    J, _, _ = planted_walk()
    J[320:327, body.L_HEEL] = J[320, body.L_HEEL] * [1, 0, 1]
    assert gait_parameters(J, FPS, config=EventConfig(min_phase_s=0.0)).contact[321:325, 0].all()
    np.testing.assert_array_equal(gait_parameters(J, FPS).contact, base.contact)


def test_errors():
    J, _, _ = planted_walk()
    with pytest.raises(ValueError, match=r"joints: 1 walking stride\(s\) of the right foot.*at least 2"):
        gait_parameters(J[:250], FPS)
    with pytest.raises(ValueError, match="pelvis travels at 0.000 m/s"):
        gait_parameters(np.repeat(J[:1], 200, axis=0), FPS)
    on_the_spot = J - (J[:, body.PELVIS] * [1, 0, 1])[:, None]  # a treadmill: the pelvis stays
    with pytest.raises(ValueError, match="walk over the ground"):
        gait_parameters(on_the_spot, FPS)
    with pytest.raises(ValueError, match=r"joints: expected shape \(T,15,3\)"):
        gait_parameters(J[:, :14], FPS)
    bad = J.copy()
    bad[40, body.R_KNEE] = np.nan
    with pytest.raises(ValueError, match=r"joints: 1 frame\(s\) \(first 40\) lack one of"):
        gait_parameters(bad, FPS)
    bad[40] = J[40]
    bad[:, body.HEAD] = np.nan  # a joint the gait does not read may be missing
    assert gait_parameters(bad, FPS).speed > 1.0
    with pytest.raises(ValueError, match="up: expected 'y' or 'z'"):
        gait_parameters(J, FPS, up="x")
    with pytest.raises(ValueError, match="fps must be a positive number"):
        gait_parameters(J, 0.0)
    with pytest.raises(ValueError, match="at least 4 per foot"):
        gait_parameters(J, FPS, config=EventConfig(min_strides=4))
    for bad_config, field in (
        (EventConfig(speed=0.0), "config.speed: must be positive"),
        (EventConfig(floor_percentile=101.0), "floor_percentile in"),
        (EventConfig(min_strides=1), "config.min_strides: must be an integer >= 2"),
    ):
        with pytest.raises(ValueError, match=field):
            gait_parameters(J, FPS, config=bad_config)


def _world(data_root, name):
    from aspace_jax import datasets

    seq = datasets.named_test(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a trial's cut end frames
        return mocap.load_world(datasets.trial_path(data_root, seq.trial))


@pytest.mark.realdata
@pytest.mark.parametrize("name", ["S1", "S2"])
def test_cmu_walks_are_physiological(data_root, name):
    m = _world(data_root, name)
    g = gait_parameters(m.joints, m.fps)
    assert 0.8 < g.speed < 2.0 and 80 < g.cadence < 140
    assert 0.9 < g.stride_length < 1.8 and 0.05 < g.step_width < 0.2
    for side in (g.left, g.right):
        assert len(side.strides) >= 2
        assert 55 < side.stance_pct < 68 and 50 < side.knee_peak_swing < 75
        assert 0.45 < side.step_length / side.stride_length < 0.55
        # a walking cycle: the other foot leaves early in it and lands about halfway
        assert 5 < side.opposite_toe_off_pct < 20 and 40 < side.opposite_heel_strike_pct < 60
        # the hip flexes most at the cycle's ends and extends most late in stance
        assert side.hip.mean[0] > 15 and side.hip.mean[40:65].min() < -5
    assert g.symmetry["step_length"] < 6 and g.symmetry["stance_pct"] < 3
    # the gait does not depend on the frame: the same in the performance frame
    p = gait_parameters(mocap.to_performance_frame(m.joints), m.fps)
    np.testing.assert_allclose([p.speed, p.cadence, p.stride_length], [g.speed, g.cadence, g.stride_length], atol=1e-9)
