import numpy as np
import pytest

from aspace_jax.core import metrics as evaluate


def test_joint_error_is_mean_euclidean_in_mm():
    rng = np.random.default_rng(0)
    gt = rng.normal(size=(4, 15, 3))
    est = gt.copy()
    est[:, :, 0] += 0.003  # 3 mm on every joint
    np.testing.assert_allclose(np.asarray(evaluate.joint_error_mm(est, gt)), 3.0, rtol=1e-12)
    est = gt.copy()
    est[1, 4] += [0.0, 0.03, 0.04]  # 50 mm on one joint of frame 1
    np.testing.assert_allclose(np.asarray(evaluate.joint_error_mm(est, gt)), [0, 50 / 15, 0, 0], atol=1e-9)


def test_summary_and_estimate_std():
    errors = np.array([[10.0, 12.0], [20.0, 22.0], [14.0, 16.0]])
    s = evaluate.summarise_runs(errors)
    assert (s.mean, s.max, s.min, s.runs) == pytest.approx((47.0 / 3, 21.0, 11.0, 3))
    assert s.std == pytest.approx(np.std([11.0, 21.0, 15.0]))
    rng = np.random.default_rng(1)
    J = rng.normal(size=(3, 5, 15, 3))
    pair = [1000 * np.linalg.norm(J[r] - J[s], axis=-1).mean(-1) for r, s in [(0, 1), (0, 2), (1, 2)]]
    assert evaluate.estimate_std_mm(J) == pytest.approx(np.std(np.stack(pair), axis=0).mean())
    assert evaluate.estimate_std_mm(J[:1]) == 0.0
    assert set(evaluate.summarise_runs(errors, J[:, :2]).as_dict()) == {
        "mean",
        "max",
        "min",
        "std",
        "estimate_std",
        "runs",
    }
