"""fit_tracker_params decreases its objective; TOML round trip; compare_params."""

import jax
import numpy as np
import optax
import pytest

from aspace_jax import action_model, learn, synthetic
from aspace_jax.cli.track import load_params
from aspace_jax.tracker import TrackerConfig, TrackerParams
from aspace_jax.tracker import differentiable as diff


@pytest.fixture(scope="module")
def small():
    motions = synthetic.walker(seed=0, n_subjects=3, n_cycles=3, trials_per_subject=2)
    model, _ = action_model.learn_from_motions(motions[0::2], b=5, d=10)
    seqs = learn.make_train_sequences(model, [m.joints for m in motions[0::2]], frames=20, max_windows=4)
    return model, seqs, motions


def test_fit_decreases_objective(small):
    """From a deliberately poor noise scale (s=0.1) 8 Adam steps lower the 2D
    reprojection objective (by 1 % here; asserted 0.5 %) (only s moves: the other parameters'
    objective is flat enough at this size that common-random-number noise dominates)."""
    model, seqs, _ = small
    cfg = TrackerConfig.defaults("pft", n_particles=32)
    init = TrackerParams.defaults(noise_scale=0.1)
    params, hist = learn.fit_tracker_params(model, seqs, init, optax.adam(0.1), 8, jax.random.PRNGKey(0),
                                            config=cfg, grad=diff.GradConfig(), n_keys=1, learn=("noise_scale",))
    h = hist["objective"]
    assert h.shape == (9,) and np.all(np.isfinite(h))
    assert h[-1] < 0.995 * h[0]  # observed 13.19 -> 13.05 mm
    assert float(params.noise_scale) > 0.1 and float(params.gamma) == pytest.approx(80.0)


def test_objective_errors_and_toml_roundtrip(small, tmp_path):
    model, seqs, _ = small
    cfg = TrackerConfig.defaults("pft", n_particles=8)
    with pytest.raises(ValueError, match="objective"):
        learn.fit_tracker_params(model, seqs, TrackerParams.defaults(), optax.adam(0.1), 1, jax.random.PRNGKey(0),
                                 config=cfg, objective="nope")
    p = TrackerParams.defaults(alpha=12.5, gamma=101.0, k=2.5, noise_scale=1.3)
    f = tmp_path / "p.toml"
    f.write_text(learn.params_toml(p, "test"))
    q = load_params(f)
    for name in TrackerParams._fields:
        assert float(getattr(q, name)) == pytest.approx(float(getattr(p, name)))


def test_marginal_likelihood_objective_is_finite(small):
    model, seqs, _ = small
    cfg = TrackerConfig.defaults("pft", n_particles=16)
    theta = learn.to_log(TrackerParams.defaults())
    v, g = jax.value_and_grad(learn.objective)(theta, jax.random.split(jax.random.PRNGKey(0), 1), model, seqs, cfg,
                                               diff.GradConfig(), "marginal_likelihood")
    assert np.isfinite(float(v)) and all(np.isfinite(float(x)) for x in g)


def test_compare_params_structure(small):
    from aspace_jax.datasets import TestSequence

    model, _, motions = small
    seq = TestSequence(motions[1].joints[:30], "t", "t", (0, 30), 1, 120.0, "synthetic")
    out = learn.compare_params(model, seq, TrackerParams.defaults(), TrackerParams.defaults(gamma=100.0),
                               [("pft", "frontal", "3")], runs=2, particles=16, refine=diff.RefineConfig(steps=3))
    row = out["pft/frontal/3"]
    assert set(row) >= {"thesis_mm", "learnt_mm", "thesis_refined_mm", "learnt_refined_mm"}
    assert all(np.isfinite(v) for v in row.values())
