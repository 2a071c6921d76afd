"""Gait identification (§6.2, Tables 6.1-6.2) on synthetic subjects and on CMU walks."""

import jax
import numpy as np
import pytest

from aspace_jax.datasets import catalogued as datasets
from aspace_jax.evaluation import gait_id
from aspace_jax.prior import sync


@pytest.fixture(scope="module")
def synthetic_set():
    cyc = datasets.synthetic_cycles(seed=0, n_subjects=3, n_cycles=3, trials_per_subject=1)
    return gait_id.prepare(cyc.joints, cyc.subject, b=10, names=cyc.names())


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
    for name in a._fields:
        x, y = getattr(a, name), getattr(b, name)
        if name != "space" and x is not None:
            np.testing.assert_allclose(x, y, atol=1e-12)


def test_confusion_percent():
    C = gait_id.confusion([0, 0, 1, 1, 1, 2], [0, 1, 1, 1, 2, 2], 3)
    np.testing.assert_allclose(C, [[50, 50, 0], [0, 200 / 3, 100 / 3], [0, 0, 100]])


def test_prepare_needs_two_subjects():
    cyc = datasets.synthetic_cycles(seed=1, n_subjects=2, n_cycles=2, trials_per_subject=1)
    subj = ["a"] * (len(cyc.joints) - 1) + ["b"]  # "b" has one cycle: dropped, one subject left
    with pytest.raises(ValueError, match="at least 2 subjects"):
        gait_id.prepare(cyc.joints, subj)


@pytest.mark.realdata
@pytest.mark.slow
def test_real_gait_identification(data_root):
    out, _ = gait_id.identification_report(data_root, b=10, d=10, repeats=2, seed=0)
    S = len(out["subjects"])
    counts = out["cycles_per_subject"]
    assert S >= 3 and out["b"] == 10 and out["source"] == f"cmu:{data_root}"
    full, subseq = np.asarray(out["confusion_full"]), np.asarray(out["confusion_subseq"])
    assert full.shape == subseq.shape == (S, S)
    np.testing.assert_allclose(full.sum(axis=1), 100.0, atol=0.05)  # percent of each row, 2 decimals
    np.testing.assert_allclose(subseq.sum(axis=1), 100.0, atol=0.05)
    assert out["n_full_tests"] == sum(counts.values())
    assert out["n_subseq_tests"] == 2 * S * (out["F"] - 10 + 1)
    chance = 100.0 / S
    # measured on the straight CMU walks of nine subjects (02, 05, 06 3 cycles each, 07 12,
    # 08 10, 09 2, 10 2, 16 10, 35 2; subject 26's one straight cycle cannot be held out;
    # seed 0, 2 repeats): 46 of the 47 full cycles right (97.9 %, a cycle of 16 given to 35,
    # the same actor in §6.2), 92.6 % of the subsequences, every diagonal 69-100 %.
    # Guessing the largest subject would give 26 % full cycles and an 11 % diagonal.
    assert S >= 9 and sum(counts.values()) >= 47
    assert out["full_cycle_accuracy"] >= 95.0 and out["full_cycle_diag_mean"] >= 95.0  # the thesis: 81 %
    assert out["subsequence_accuracy"] >= 88.0 and out["subsequence_diag_mean"] >= 88.0  # the thesis: 88 %
    assert np.diag(subseq).min() > 5 * chance
    assert np.diag(full).min() >= 50.0
