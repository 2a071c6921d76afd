"""Gait identification (§6.2, Tables 6.1-6.2) on synthetic subjects and on CMU walks."""

import json

import jax
import numpy as np
import pytest

from aspace_jax import gait_id, sync


@pytest.fixture(scope="module")
def synthetic_set():
    cyc, subj, names, _ = gait_id.synthetic_walking(seed=0, n_subjects=3, n_cycles=3)
    return gait_id.prepare(cyc, subj, b=10, names=names)


def test_synthetic_identification(synthetic_set):
    gs = synthetic_set
    assert gs.X.shape[0] == 9 and gs.X.shape[2] == 10 and gs.subjects == ("00", "01", "02")
    res = gait_id.identify(gs, d=10, repeats=2, key=jax.random.PRNGKey(0))
    assert res.confusion_full.shape == res.confusion_subseq.shape == (3, 3)
    np.testing.assert_allclose(res.confusion_full.sum(axis=1), 100.0)
    np.testing.assert_allclose(res.confusion_subseq.sum(axis=1), 100.0)
    assert res.n_full_tests == 9
    assert res.n_subseq_tests == 2 * 3 * (gs.X.shape[1] - 10 + 1)
    # measured: 100 % for both on these synthetic walkers (distinct gait parameters)
    assert res.full_cycle_accuracy >= 95.0
    assert res.subsequence_accuracy >= 95.0


def test_subset_sync_equals_synchronise(synthetic_set):
    gs = synthetic_set
    costs = sync.pairwise_costs(gs.X)
    a = gait_id.subject_model(gs, 1, exclude=3)
    b = gait_id.subject_model(gs, 1, exclude=3, costs=costs)
    for x, y in zip(a[:-1], b[:-1]):
        np.testing.assert_allclose(x, y, atol=1e-12)


def test_confusion_percent():
    C = gait_id.confusion([0, 0, 1, 1, 1, 2], [0, 1, 1, 1, 2, 2], 3)
    np.testing.assert_allclose(C, [[50, 50, 0], [0, 200 / 3, 100 / 3], [0, 0, 100]])


def test_prepare_needs_two_subjects():
    cyc, subj, _, _ = gait_id.synthetic_walking(seed=1, n_subjects=2, n_cycles=2)
    subj = ["a"] * (len(cyc) - 1) + ["b"]  # "b" has one cycle: dropped, one subject left
    with pytest.raises(ValueError, match="at least 2 subjects"):
        gait_id.prepare(cyc, subj)


@pytest.mark.realdata
@pytest.mark.slow
def test_real_gait_identification(data_root):
    cyc, subj, names, trials = gait_id.load_walking(data_root)
    gs = gait_id.prepare(cyc, subj, b=10, names=names)
    S = len(gs.subjects)
    assert S >= 3 and gs.X.shape[2] == 10
    res = gait_id.identify(gs, d=10, repeats=2, key=jax.random.PRNGKey(0))
    assert res.confusion_full.shape == res.confusion_subseq.shape == (S, S)
    assert res.n_full_tests == len(gs.X)
    chance = 100.0 / S
    # measured on the straight CMU walks (S02, S10, S16, S35): 100 % full cycles,
    # ~90 % subsequences with 2 repeats (S16 and S35 are the same actor, §6.2)
    assert res.full_cycle_accuracy >= 80.0 > chance + 40
    assert res.subsequence_accuracy >= 75.0
    json.dumps(res.confusion_subseq.tolist())
