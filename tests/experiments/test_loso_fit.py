"""Leave-one-subject-out with learnt tracker parameters (`experiments.loso_fit`): the fit
and its judge never see the subject scored, the judge's subjects are never fitted on,
and the output is the learnt parameters only where the judge preferred them."""

from __future__ import annotations

import json
from typing import NamedTuple

import numpy as np
import pytest

from aspace_jax.experiments import common, config, loso, loso_fit
from aspace_jax.tracker import TrackerParams
from aspace_jax.tuning import fit as learn


class _Seq(NamedTuple):
    joints: np.ndarray
    name: str


class _Model(tuple):
    """A fake model: the subjects it was trained on, with a history length."""

    d = 10


class _Bar:
    def update(self, *a, **k):
        pass

    def close(self):
        pass


def _cfg(subjects=1):
    raw = {
        "experiment": {"name": "fit", "kind": "loso_fit", "seed": 4},
        "model": {"pace": "median"},
        "tracker": {"variants": ["pft"], "particles": 10, "alpha": 30.0, "noise_scale": 1.0},
        "eval": {"runs": 3, "views": ["lateral", "frontal"], "joint_sets": ["all", "3"], "timing_pass": False},
        "person": {"estimate": True},
        "learn": {"steps": 3, "params": ["alpha", "noise_scale"]},
        "holdout": {"subjects": subjects, "runs": 1, "frames": 30},
    }
    return config.validate(raw, "fit.toml")


def test_holdouts_are_the_next_subjects_with_two_cycles():
    owners = ["A", "A", "B", "C", "C", "D", "D"]  # B: one cycle, never judges
    assert loso_fit.holdouts("E", "ABCDE", owners, 2) == ["A", "C"]
    assert loso_fit.holdouts("B", "ABCDE", owners, 2) == ["C", "D"]
    assert loso_fit.holdouts("C", "ABCDE", ["A", "A", "D", "D", "B"], 1) == ["D"]
    assert loso_fit.holdouts("D", "ABCDE", ["A", "A", "C", "C", "B"], 3) == ["A", "C"]
    with pytest.raises(ValueError, match=r"holdout\.subjects: fold C has 2 training subject\(s\); holding out 2"):
        loso_fit.holdouts("C", "ABCD", ["A", "A", "D", "D"], 2)
    # with mirror images each cycle is there twice: B's one cycle and its image do not judge
    mirrored = [o for o in owners for _ in range(2)]
    assert loso_fit.holdouts("E", "ABCDE", mirrored, 2, copies=2) == ["A", "C"]
    assert loso_fit.holdouts("A", "ABCDE", mirrored, 1, copies=2) == ["C"]
    assert loso_fit.holdouts("A", "ABCDE", mirrored, 1) == ["B"]


@pytest.mark.parametrize(
    "change, match",
    [
        ({"person": {"ceiling": True}}, r"fit\.toml: key 'person\.ceiling' must be false"),
        ({"holdout": {"frames": 10}}, r"key 'holdout\.frames' must be 0 \(all\) or more than model\.d=10, got 10"),
    ],
)
def test_config_refuses_what_the_experiment_cannot_score(change, match):
    raw = {"experiment": {"name": "fit", "kind": "loso_fit"}, "model": {"d": 10}} | change
    with pytest.raises(ValueError, match=match):
        config.validate(raw, "fit.toml")
    assert config.validate({"experiment": {"name": "fit", "kind": "loso_fit"}, "holdout": {"frames": 0}}, "f.toml")


def test_the_fit_and_its_judge_never_see_the_subject_scored(monkeypatch):
    """Fakes in place of training, fitting and tracking.  The fit returns α = 20 + the
    number of its motions; the error is |α − target| with a target per subject on all
    joints and 1 + |α − 30| / 4 on three, so on which folds the learnt α beats the default
    30 is known, over all cells and per joint set; each chosen set must be it there and
    the defaults elsewhere."""
    cycles = {"A": 2, "B": 2, "C": 2, "Z": 1}  # Z: one cycle, trains only, never judges
    trials = {"A": ["A_1"], "B": ["B_1", "B_2"], "C": ["C_1"], "Z": ["Z_1"]}
    target = {"A": 22.0, "B": 40.0, "C": 21.0}

    def folds(cfg_, data=None):
        out = []
        for s in ("A", "B", "C"):
            owners = [o for o in cycles for _ in range(cycles[o]) if o != s]
            out.append((s, [np.zeros((50, 15, 3)) for _ in owners], trials[s], owners))
        return out, "fake"

    monkeypatch.setattr(loso, "folds", folds)
    monkeypatch.setattr(loso_fit, "subject_trials", lambda action: trials)
    monkeypatch.setattr(loso, "sequences", lambda tid, data=None: [_Seq(np.zeros((40, 15, 3)), tid)])
    monkeypatch.setattr(common, "first_frames", lambda seq, n: seq._replace(joints=seq.joints[:n]) if n else seq)
    trained = []

    def fold_models(c, train, owners, F=None, cache=None):
        assert not c.person.ceiling  # the experiment tracks no ceiling
        trained.append(tuple(sorted(set(owners))))
        return {"plain": _Model(sorted(set(owners))), "free": "free"}, {"n_cycles": len(train)}

    monkeypatch.setattr(loso, "fold_models", fold_models)
    fitted = []
    monkeypatch.setattr(
        learn, "make_train_sequences", lambda model, motions, *a: (model, [m.shape[0] for m in motions])
    )

    def fit_tracker_params(model, seqs, init, opt, steps, key, **kw):
        fitted.append((seqs[0], len(seqs[1]), float(init.alpha), steps, kw["learn"], kw["config"].n_particles))
        return init._replace(alpha=20.0 + len(seqs[1]), noise_scale=2.0), {"objective": np.arange(steps + 1.0)}

    monkeypatch.setattr(learn, "fit_tracker_params", fit_tracker_params)
    tracked = []

    def track(c, models, seq, variant, view, joints):
        s = seq.name.split("_")[0]
        a = c.tracker.alpha
        mm = 1.0 + abs(a - 30.0) / 4 if joints == "3" else abs(a - target[s])
        tracked.append((s, len(seq.joints), c.tracker.alpha, c.eval.runs, joints, view))
        r = {"mean_mm": mm, "std_mm": 0.1, "max_mm": mm, "draws_per_accept": 1.0, "bound_hits": 0.0}
        return r | {"frames": len(seq.joints), "sequence": seq.name}

    monkeypatch.setattr(loso, "track", track)

    cfg = _cfg(subjects=1)
    res = loso_fit.run(cfg, None, lambda *a, **k: _Bar())

    folds_ = {f["subject"]: f for f in res["folds"]}
    # A's fold judges on B (the next subject with two cycles), B's on C, C's on A
    assert {s: f["holdouts"] for s, f in folds_.items()} == {"A": ["B"], "B": ["C"], "C": ["A"]}
    # each fit: the inner model (neither s nor the judge), from α = 30, on every trial of
    # the remaining subjects, Z's one-cycle trial included
    assert [f[0] for f in fitted] == [("C", "Z"), ("A", "Z"), ("B", "Z")]
    assert [f[1] for f in fitted] == [2, 2, 3]  # C_1 + Z_1; A_1 + Z_1; B_1, B_2 + Z_1
    assert {f[2:] for f in fitted} == {(30.0, 3, ("alpha", "noise_scale"), cfg.learn.particles)}
    assert [f["fit_subjects"] for f in res["folds"]] == [["C", "Z"], ["A", "Z"], ["B", "Z"]]
    # the models: the fit's and the judge's without s and its judge (1 + 2 parameter sets x
    # 2 joint sets per fold), the scored cells' with every training subject (2 x 4 cells)
    inner = [("C", "Z"), ("A", "Z"), ("B", "Z")]
    fold_owners = [("B", "C", "Z"), ("A", "C", "Z"), ("A", "B", "Z")]
    assert trained == [o for i, f in zip(inner, fold_owners) for o in [i] * 5 + [f] * 8]
    for s, f in folds_.items():
        assert s not in f["fit_subjects"] and not set(f["holdouts"]) & set(f["fit_subjects"])
    # learnt α: 22, 22, 23.  Over all cells A's judge B (target 40) prefers the default 30:
    # (10 + 1) / 2 < (18 + 3) / 2; B's judge C (21) the learnt 22: (1 + 3) / 2 < (9 + 1) / 2;
    # C's judge A (22) the learnt 23.  On three joints alone the default is best everywhere
    assert {s: f["learnt"]["alpha"] for s, f in folds_.items()} == {"A": 22.0, "B": 22.0, "C": 23.0}
    assert {s: f["selected"] for s, f in folds_.items()} == {"A": "defaults", "B": "learnt", "C": "learnt"}
    assert {s: f["selected_by_joints"] for s, f in folds_.items()} == {
        "A": {"all": "defaults", "3": "defaults"},
        "B": {"all": "learnt", "3": "defaults"},
        "C": {"all": "learnt", "3": "defaults"},
    }
    assert folds_["A"]["holdout_mm"] == {"defaults": pytest.approx(5.5), "learnt": pytest.approx(10.5)}
    assert folds_["B"]["holdout_by_joints_mm"] == {
        "all": {"defaults": pytest.approx(9.0), "learnt": pytest.approx(1.0)},
        "3": {"defaults": pytest.approx(1.0), "learnt": pytest.approx(3.0)},
    }
    # the judge: the held-out subject's sequence cut to holdout.frames, holdout.runs runs
    judged = [t for t in tracked if t[1] == 30]
    assert {(t[0], t[3]) for t in judged} == {("B", 1), ("C", 1), ("A", 1)}
    assert len(judged) == 3 * 2 * 2 * 2  # folds x parameter sets x joint sets x views
    # the scored subject: whole sequences, eval.runs, tracked by the fold's own model
    outer = [t for t in tracked if t[1] == 40]
    assert {t[3] for t in outer} == {3}
    assert len(outer) == 2 * 2 * 2 * (1 + 2 + 1)  # parameter sets x cells x the folds' sequences
    rows = {(r["subject"], r["joints"], r["view"], r["params"]): r["mean_mm"] for r in res["cells"]}
    assert rows[("A", "all", "lateral", "output")] == rows[("A", "all", "lateral", "defaults")] == 8.0
    assert rows[("B", "3", "frontal", "output")] == rows[("B", "3", "frontal", "learnt")] == 3.0
    assert rows[("B", "3", "frontal", "per_joint_set")] == rows[("B", "3", "frontal", "defaults")] == 1.0
    assert rows[("B", "all", "frontal", "per_joint_set")] == rows[("B", "all", "frontal", "learnt")] == 18.0
    assert rows[("C", "all", "frontal", "output")] == rows[("C", "all", "frontal", "learnt")] == 2.0
    # the summary, against the rows: means over subjects and the output's worst change
    summ = {(r["joints"], r["view"], r["params"]): r for r in res["summary"]}
    d = {"all": np.array([8.0, 10.0, 9.0]), "3": np.ones(3)}
    o = {"all": np.array([8.0, 18.0, 2.0]), "3": np.array([1.0, 3.0, 2.75])}
    per = {"all": o["all"], "3": d["3"]}
    for j in ("all", "3"):
        assert summ[(j, "lateral", "defaults")]["mean_mm"] == pytest.approx(d[j].mean())
        for name, want in (("output", o[j]), ("per_joint_set", per[j])):
            assert summ[(j, "lateral", name)]["mean_mm"] == pytest.approx(want.mean())
            assert summ[(j, "lateral", name)]["worst_gain_mm"] == pytest.approx((want - d[j]).max())
    text = loso_fit.markdown(res)
    assert "| A | B | 22 | 2 | 5.50 | 10.50 | defaults | 10.00 | 18.00 | defaults | 1.00 | 3.00 | defaults |" in text
    assert "| PFT all/lateral | 9.00 | 6.67 | 9.33 | 9.33 | +8.00 | +8.00 | 0.10 |" in text
    assert "| PFT 3/lateral | 1.00 | 2.92 | 2.25 | 1.00 | +2.00 | +0.00 | 0.10 |" in text
    json.dumps(common.clean(res))


def test_with_params_replaces_the_tracker_values_only():
    cfg = _cfg()
    p = TrackerParams.defaults(alpha=12.5, gamma=70.0, k=2.0, noise_scale=3.0)
    c = loso_fit.with_params(cfg, p)
    assert (c.tracker.alpha, c.tracker.gamma, c.tracker.k, c.tracker.noise_scale) == (12.5, 70.0, 2.0, 3.0)
    assert c.tracker.particles == cfg.tracker.particles and c.person == cfg.person
    assert common.tracker_setup(c, "pft", 10)[1] == p
    assert loso_fit.defaults(cfg) == TrackerParams.defaults(alpha=30.0, gamma=80.0, k=3.0, noise_scale=1.0)


def test_fit_fold_is_the_fit_of_its_learn_section():
    """A fold's fit (the synthetic walking model, 2 Adam steps) against the same fit
    called directly with what [learn] and [tracker] say: the same parameters and
    objective, to the last bit; and the parameters not named stay the config's."""
    import jax
    import optax

    from aspace_jax.tracker import TrackerConfig
    from aspace_jax.tracker.differentiable import GradConfig
    from tests.tracker.test_differentiable import synthetic_case

    model, motions = synthetic_case()
    raw = {
        "experiment": {"name": "fit", "kind": "loso_fit"},
        "model": {"d": 10},
        "tracker": {"alpha": 25.0, "noise_scale": 1.5, "b_filt": 2, "max_rounds": 6},
        "learn": {"steps": 2, "particles": 16, "train_frames": 5, "windows": 4, "learning_rate": 0.1},
    }
    cfg = config.validate(raw, "fit.toml")
    joints = [m.joints for m in motions[0::2]]
    got, objective = loso_fit.fit_fold(cfg, model, joints, seed=7)
    seqs = learn.make_train_sequences(model, joints, 5, ("lateral", "frontal"), ("all", "3"), 4)
    want, hist = learn.fit_tracker_params(
        model,
        seqs,
        TrackerParams.defaults(alpha=25.0, noise_scale=1.5),
        optax.adam(0.1),
        2,
        jax.random.PRNGKey(7),
        config=TrackerConfig.defaults("pft", n_particles=16, d=10, b_filt=2, max_rounds=6),
        grad=GradConfig(),
        n_keys=1,
        learn=("alpha", "noise_scale"),
    )
    assert [float(v) for v in got] == [float(v) for v in want]
    assert objective == [float(v) for v in hist["objective"]] and len(objective) == 3
    assert (float(got.gamma), float(got.k)) == pytest.approx((80.0, 3.0), rel=1e-12)
    assert abs(float(got.alpha) - 25.0) > 1e-3
