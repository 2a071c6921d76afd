"""The per-frame fit of a keypoint track and its flags (`aspace_jax.world.fit`), against
a plain loop written here."""

import numpy as np
import pytest

from aspace_jax import world


def _reference(log_lik, gamma, fps, ratio, q, window_s):
    D = [-v / gamma for v in log_lik]
    s = sorted(v for v in D if np.isfinite(v))
    pos = q * (len(s) - 1)  # the linear-interpolation quantile
    good = s[int(pos)] + (pos - int(pos)) * (s[min(int(pos) + 1, len(s) - 1)] - s[int(pos)])
    n = max(1, round(window_s * fps))
    out = []
    for t in range(len(D)):
        last = [v for v in D[max(0, t - n + 1) : t + 1] if np.isfinite(v)]
        out.append(bool(np.isfinite(D[t]) and last and sum(last) / len(last) > ratio * good))
    return np.array(D), np.array(out), good


def test_fit_flags_the_frames_that_fit_far_worse_than_the_rest():
    rng = np.random.default_rng(0)
    T, gamma, fps = 200, 80.0, 30.0
    D = 0.06 + 0.01 * rng.standard_normal(T)
    D[120:150] = 0.35  # the skeleton left the person for a second
    D[170:] = 0.4  # and for good
    ll = -gamma * D
    ll[:4] = np.nan  # the start search's frames
    ll[60:66] = np.nan  # no keypoints
    got = world.keypoint_fit(ll, gamma, fps)
    want_D, want_flags, want_good = _reference(list(ll), gamma, fps, 3.0, 0.2, 0.25)
    np.testing.assert_allclose(got.distance, want_D, rtol=1e-15)
    np.testing.assert_array_equal(got.flagged, want_flags)
    assert got.good == pytest.approx(want_good, rel=1e-12)
    assert got.median == np.median(want_D[np.isfinite(want_D)])
    # each episode is flagged, from a few frames in (the trailing mean) to its end, and
    # nothing else; frames without keypoints are not
    (a, b), (c, d) = world.flagged_runs(got.flagged)
    assert 120 <= a <= 124 and 149 <= b <= 155 and 170 <= c <= 174 and d == T - 1
    assert not got.flagged[60:66].any() and not got.flagged[:4].any()


def test_fit_of_nothing_scored_flags_nothing():
    got = world.keypoint_fit(np.full(10, np.nan), 80.0, 30.0)
    assert not got.flagged.any() and np.isnan(got.median) and np.isnan(got.distance).all()
    assert world.flagged_runs(np.array([True, True, False, True])) == [(0, 1), (3, 3)]
    assert world.flagged_runs(np.zeros(3, bool)) == []
