"""The "not my action" flags and action recognition, against plain NumPy."""

from types import SimpleNamespace

import numpy as np
import pytest

from aspace_jax.core import body
from aspace_jax.evaluation import misfit, recognition
from aspace_jax.tracker import TrackerConfig


def _np_trailing(x, n):
    out = np.empty_like(x, dtype=float)
    for t in range(x.shape[-1]):
        out[..., t] = x[..., max(0, t + 1 - n) : t + 1].mean(axis=-1)
    return out


@pytest.mark.parametrize("n", [1, 3, 7, 50])
def test_trailing_mean_matches_loop(n):
    x = np.random.default_rng(0).normal(size=(2, 20))
    np.testing.assert_allclose(np.asarray(misfit.trailing_mean(x, n)), _np_trailing(x, n), rtol=1e-6, atol=1e-12)


def test_flags_follow_distance_and_bound_hits():
    T, gamma, fps = 40, 80.0, 20.0  # window 0.25 s = 5 frames
    D = np.full((1, T), 0.01)
    D[0, 20:] = 0.5  # the fit breaks from frame 20
    hit = np.zeros((1, T))
    hit[0, 5:8] = 1.0  # a burst of bound hits
    out = SimpleNamespace(log_lik=-gamma * D, hit_bound=hit)
    ref = misfit.Reference(distance=0.01)
    got = np.asarray(misfit.flags(out, ref, gamma, fps))
    n = 5
    want = (_np_trailing(D, n) > 13 * 0.01) | (_np_trailing(hit, n) > 0.05)
    np.testing.assert_array_equal(got, want)
    assert not got[0, :5].any() and got[0, 5:12].all() and got[0, 22:].all()
    # a larger reference raises the bar: the broken fit is then within 13×
    calm = SimpleNamespace(log_lik=out.log_lik, hit_bound=0 * hit)
    assert not np.asarray(misfit.flags(calm, misfit.Reference(0.05), gamma, fps)).any()
    # a likelihood summed over P = 3 points: the same per-point distances, the same flags
    summed = SimpleNamespace(log_lik=3 * out.log_lik, hit_bound=hit)
    np.testing.assert_array_equal(np.asarray(misfit.flags(summed, ref, gamma, fps, points=3)), want)
    assert misfit.points_of(TrackerConfig(), body.JOINT_SETS["3"]) == 3
    assert misfit.points_of(TrackerConfig(), None) == 15
    assert misfit.points_of(TrackerConfig(reduction="mean"), body.JOINT_SETS["3"]) == 1


def test_recognise_labels_accuracy_and_switch():
    post = np.zeros((2, 6, 2))
    post[:, :2, 0] = 0.9
    post[:, :2, 1] = 0.1
    post[:, 2:, 0] = 0.2
    post[:, 2:, 1] = 0.8
    r = recognition.recognise(post, ("walk", "run"), truth="run")
    np.testing.assert_array_equal(r.labels, [0, 0, 1, 1, 1, 1])
    assert r.accuracy == pytest.approx(4 / 6)
    assert r.switch == 2
    assert recognition.switch_delay(r.labels, r.names, "run", at=1) == 1
    r2 = recognition.recognise(post[0], ("walk", "run"), truth=["walk"] * 2 + ["run"] * 4)
    assert r2.accuracy == 1.0
    with pytest.raises(ValueError, match="jump"):
        recognition.recognise(post, ("walk", "run"), truth="jump")
    with pytest.raises(ValueError, match="expected"):
        recognition.recognise(post[..., :1], ("walk", "run"))


def test_reference_fits_the_mean_performance_with_the_mean_of_the_distances():
    """D_ref is the same whatever the tracker's reduction: it is measured with the mean,
    under which the noise-free mean performance is fit less tightly than with the sum."""
    import jax

    from aspace_jax.datasets import catalogued as datasets
    from aspace_jax.prior import from_motions
    from aspace_jax.tracker import TrackerParams, track_sequence

    walk = [np.asarray(j) for j in datasets.synthetic_cycles(n_subjects=2, n_cycles=2, trials_per_subject=1).joints]
    model, _ = from_motions.learn_from_motions(walk, b=3, d=10)
    key = jax.random.PRNGKey(3)
    cfg = TrackerConfig.defaults("pft", n_particles=64)
    summed = misfit.reference(key, model, "lateral", None, cfg.replace(reduction="sum"), runs=2)
    meaned = misfit.reference(key, model, "lateral", None, cfg.replace(reduction="mean"), runs=2)
    assert summed.distance == meaned.distance > 0
    # what the sum itself gives on the same performance: a tighter fit, D well below D_ref
    joints = misfit.mean_performances(model)[0]
    params = TrackerParams.defaults()
    res = track_sequence(
        jax.random.split(key)[0], model, joints, "lateral", None, cfg.replace(reduction="sum"), params, runs=2
    )
    d_sum = np.median(np.asarray(misfit.implied_distance(res.outputs.log_lik, params.gamma, 15)))
    assert d_sum < 0.8 * meaned.distance
