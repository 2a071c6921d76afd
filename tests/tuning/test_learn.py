"""fit_tracker_params decreases its objective; the other objectives are finite with
gradients equal finite differences; TOML round trip; compare_params.

Small on purpose (compilation dominates): the synthetic model of test_differentiable
(shared, cached), 4 training windows of 5 frames, N=16-32, one compiled update per
fit (the final objective reuses it)."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from aspace_jax.tracker import TrackerConfig, TrackerParams
from aspace_jax.tracker import differentiable as diff
from aspace_jax.tuning import fit as learn
from aspace_jax.tuning.refine import RefineConfig
from tests.tracker.test_differentiable import TH0, D, N, T, synthetic_case


@pytest.fixture(scope="module")
def small():
    model, motions = synthetic_case()
    # 4 windows: lateral/all, frontal/all, lateral/3, frontal/3
    seqs = learn.make_train_sequences(model, [m.joints for m in motions[0::2]], frames=T, max_windows=4)
    return model, seqs, motions


def test_train_sequences_shapes(small):
    model, seqs, _ = small
    assert seqs.initial_postures.shape == (4, D, model.mean.shape[1])
    assert seqs.points2d.shape == (4, T, 15, 2) and seqs.joints.shape == (4, T, 15, 3)
    # the first two windows observe every joint, the last two only the 3-joint set
    assert seqs.observations.mask[:2].all() and seqs.observations.mask[2:, 0].sum(-1).tolist() == [3, 3]
    np.testing.assert_allclose(
        np.where(seqs.observations.mask[..., None], seqs.points2d, 0.0),
        np.where(seqs.observations.mask[..., None], seqs.observations.points2d, 0.0),
    )


def test_fit_decreases_objective(small):
    """From a deliberately poor start (noise scale s=0.3; the thesis γ=80) 6 Adam steps
    (lr 0.2) on log γ and log s lower the 2D reprojection objective clearly.  The
    objective is deterministic for fixed θ (2 fixed filter keys, common random
    numbers), so the decrease is the parameters'; observed 9.49 -> ~7.3 mm, asserted
    at least 10 %, with both parameters moving up (the objective falls with both at
    this size: wider predictions and sharper weights)."""
    model, seqs, _ = small
    cfg = TrackerConfig.defaults("pft", n_particles=2 * N)
    init = TrackerParams.defaults(noise_scale=0.3)
    params, hist = learn.fit_tracker_params(
        model,
        seqs,
        init,
        optax.adam(0.2),
        6,
        jax.random.PRNGKey(0),
        config=cfg,
        grad=diff.GradConfig(),
        n_keys=2,
        learn=("gamma", "noise_scale"),
    )
    h = hist["objective"]
    assert h.shape == (7,) and np.all(np.isfinite(h)) and hist["params"].shape == (7, 4)
    assert h[-1] < 0.9 * h[0], h
    assert float(params.noise_scale) > 0.3 and float(params.gamma) > 80.0
    assert float(params.alpha) == pytest.approx(30.0) and float(params.k) == pytest.approx(3.0)


def test_objective_errors_and_toml_roundtrip(small, tmp_path):
    """Bad objective / parameter names are named; TrackerParams.to_toml reads back."""
    model, seqs, _ = small
    cfg = TrackerConfig.defaults("pft", n_particles=8)
    with pytest.raises(ValueError, match="objective"):
        learn.fit_tracker_params(
            model,
            seqs,
            TrackerParams.defaults(),
            optax.adam(0.1),
            1,
            jax.random.PRNGKey(0),
            config=cfg,
            objective="nope",
        )
    with pytest.raises(ValueError, match="learn"):
        learn.fit_tracker_params(
            model,
            seqs,
            TrackerParams.defaults(),
            optax.adam(0.1),
            1,
            jax.random.PRNGKey(0),
            config=cfg,
            learn=("beta",),
        )
    p = TrackerParams.defaults(alpha=12.5, gamma=101.0, k=2.5, noise_scale=1.3)
    f = tmp_path / "p.toml"
    f.write_text(p.to_toml("test"))
    q = TrackerParams.from_toml(f)
    for name in TrackerParams._fields:
        assert float(getattr(q, name)) == pytest.approx(float(getattr(p, name)))


NAMES = ("reprojection", "heldout_joints", "marginal_likelihood", "3d")


def test_objectives_finite_with_gradients(small):
    """All four learning objectives from one pass, finite, each with a finite non-zero
    gradient in every parameter (sigmoid filter, stop-gradient estimator)."""
    model, seqs, _ = small
    cfg = TrackerConfig.defaults("pft", n_particles=N)
    grad = diff.GradConfig(filter="sigmoid", resampling_grad="stop_gradient")
    keys = jax.random.split(jax.random.PRNGKey(1), 1)

    def vec(th):
        o = learn.objectives(TrackerParams(*th), keys, model, seqs, cfg, grad)
        return jnp.stack([o[k] for k in NAMES])

    th0 = jnp.asarray(TH0)
    v0, jac = jax.jit(lambda th: (vec(th), jax.jacrev(vec)(th)))(th0)
    v0, jac = np.asarray(v0), np.asarray(jac)
    assert np.all(np.isfinite(v0)) and np.all(np.isfinite(jac)) and np.all(np.abs(jac) > 0)
    assert np.all(v0[[0, 1, 3]] > 0.0)


def test_compare_params_structure(small):
    from aspace_jax.datasets.catalogued import TestSequence

    model, _, motions = small
    # the same length / N / max_rounds / runs / RefineConfig as test_differentiable's
    # run_refined and forward tests: their compilations are reused
    seq = TestSequence(motions[1].joints[: D + T], "t", "t", (0, D + T), 1, 120.0, "synthetic")
    out = learn.compare_params(
        model,
        seq,
        TrackerParams.defaults(),
        TrackerParams.defaults(gamma=100.0),
        [("pft", "frontal", "3")],
        runs=2,
        particles=N,
        refine=RefineConfig(steps=3),
        max_rounds=1,
    )
    row = out["pft/frontal/3"]
    assert set(row) >= {"thesis_mm", "learnt_mm", "thesis_refined_mm", "learnt_refined_mm"}
    assert all(np.isfinite(v) for v in row.values())
    assert row["thesis_mm"] != row["learnt_mm"]


# ----------------------------------------------------------------------------- held-out selection


def test_fit_params_holdout_subject():
    from aspace_jax.tuning import holdout

    # the default split trains on 02 (2 trials), 16 (5) and 35 (1): auto holds out 35
    assert holdout.holdout_subject("auto", "walk") == "35"
    assert holdout.holdout_subject("02", "walk") == "02"
    assert holdout.holdout_subject("none", "walk") is None
    with pytest.raises(ValueError, match="not a training subject"):
        holdout.holdout_subject("10", "walk")


@pytest.mark.parametrize("learnt_mm,written", [(30.0, "defaults"), (20.0, "learnt")])
def test_fit_params_writes_what_tracks_the_held_out_subject_better(
    learnt_mm, written, tmp_path, monkeypatch, data_root, capsys
):
    """fit-params never fits on the held-out subject's trials, and writes the learnt
    parameters only when they track that subject better than the defaults."""
    import json

    from aspace_jax import cli
    from aspace_jax.datasets import synthetic
    from aspace_jax.prior import action_model
    from aspace_jax.tracker import TrackerParams
    from aspace_jax.tuning import fit as learn
    from aspace_jax.tuning import holdout

    walks = synthetic.walker(seed=0, n_subjects=2, n_cycles=2, trials_per_subject=1)
    model_path = tmp_path / "m.npz"
    action_model.save(action_model.learn_from_motions(walks, b=5, d=10)[0], model_path)
    seen = {}
    real_load = learn.load_train_sequences

    def spy_load(*a, **kw):
        seen["exclude"] = kw.get("exclude_subjects")
        return real_load(*a, **kw)

    learnt = TrackerParams.defaults(alpha=12.0, noise_scale=2.0)
    monkeypatch.setattr(learn, "load_train_sequences", spy_load)
    monkeypatch.setattr(
        learn,
        "fit_tracker_params",
        lambda *a, **kw: (learnt, {"objective": np.array([2.0, 1.0]), "params": np.zeros((2, 4))}),
    )
    monkeypatch.setattr(
        holdout,
        "judge_on_holdout",
        lambda model, subject, l, d, v, j, **kw: {
            "learnt_mm": learnt_mm,
            "defaults_mm": 25.0,
            "selected": "learnt" if learnt_mm < 25.0 else "defaults",
            "cells": {},
        },
    )
    out = tmp_path / "p.toml"
    assert cli.main(["fit-params", "--model", str(model_path), "-o", str(out), "--steps", "1", "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().split("\n")[-1])
    assert seen["exclude"] == ("35",) and res["holdout"] == "35" and res["judged"]["selected"] == written
    got = TrackerParams.from_toml(out)
    want = learnt if written == "learnt" else TrackerParams.defaults()
    assert float(got.alpha) == pytest.approx(float(want.alpha)) and float(got.noise_scale) == pytest.approx(
        float(want.noise_scale)
    )
    assert "held-out subject 35" in out.read_text()
