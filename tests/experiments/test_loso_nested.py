"""Nested leave-one-subject-out (`experiments.loso_nested`): the choice is made on the
training subjects alone, per joint set, and the outer run tracks with it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest

from aspace_jax.experiments import common, config, loso, loso_nested

REPO = Path(__file__).resolve().parents[2]


def _choose_reference(inner, names):
    """Independent of the code under test: for each outer subject s and joint set, the
    mean over the inner subjects t of s's own table, argmin with the first name winning."""
    out = {}
    for s in inner:
        out[s] = {}
        ts = sorted(inner[s])
        for j in inner[s][ts[0]]:
            best, best_v = None, np.inf
            for n in names:
                v = sum(inner[s][t][j][n] for t in ts) / len(ts)
                if v < best_v:
                    best, best_v = n, v
            out[s][j] = best
    return out


def test_choose_matches_the_reference_and_ignores_the_scored_subject():
    rng = np.random.default_rng(3)
    subs, names, sets = ["a", "b", "c", "d"], ["n0", "n1", "n2"], ["all", "3"]
    inner = {
        s: {t: {j: {n: float(rng.integers(0, 4)) for n in names} for j in sets} for t in subs if t != s} for s in subs
    }
    choice, means = loso_nested.choose(inner, names)
    assert choice == _choose_reference(inner, names)
    for s in subs:
        for j in sets:
            m = np.mean([[inner[s][t][j][n] for n in names] for t in inner[s]], axis=0)
            np.testing.assert_allclose([means[s][j][n] for n in names], m, rtol=1e-15)
    # a tie goes to the earlier candidate; a candidate without a number is never chosen
    tie = {"a": {"b": {"all": {"n0": 1.0, "n1": 1.0, "n2": 1.0}}}}
    assert loso_nested.choose(tie, names)[0] == {"a": {"all": "n0"}}
    nan = {"a": {"b": {"all": {"n0": np.nan, "n1": 2.0, "n2": 3.0}}}}
    assert loso_nested.choose(nan, names)[0] == {"a": {"all": "n1"}}


def _cfg(**candidates):
    raw = {
        "experiment": {"name": "nest", "kind": "loso_nested"},
        "model": {"pace": "median"},
        "tracker": {"variants": ["pft"], "particles": 10},
        "eval": {"runs": 1, "views": ["lateral", "frontal"], "joint_sets": ["all", "3"], "timing_pass": False},
        "person": {"estimate": True, "obs_std": 0.05, "min_points": 8},
        "nested": {"frames": 30, "candidates": candidates},
    }
    return config.validate(raw, "nest.toml")


class _Seq(NamedTuple):
    joints: np.ndarray
    name: str


def test_inner_folds_leave_out_both_subjects_and_the_outer_run_tracks_the_choice(monkeypatch):
    """Fakes in place of training and tracking: a fold's error is a rule of the config
    and of the subject tracked, so the right choice is known; the inner folds must never
    train on the outer subject s nor the inner one t, must take the outer fold's pace
    and track t's longest trial cut to nested.frames, and must track a cell that two
    candidates share once."""
    cfg = _cfg(shipped={}, fast={"person": {"obs_std": 0.02}}, none={"person": {"estimate": False}})
    cycles = {"A": [50, 52], "B": [60, 62], "C": [70, 72], "Z": [90]}  # Z: one cycle, trains only
    lengths = {"A": [40, 80], "B": [90, 35], "C": [45, 44]}

    def folds(cfg_, data=None):
        out = []
        for s in ("A", "B", "C"):
            owners = [o for o in cycles for _ in cycles[o] if o != s]
            train = [np.zeros((n, 15, 3)) for o in cycles if o != s for n in cycles[o]]
            out.append((s, train, [f"{s}_1", f"{s}_2"], owners))
        return out, "fake"

    def sequences(tid, data=None):
        s, k = tid.split("_")
        return [_Seq(np.zeros((lengths[s][int(k) - 1], 15, 3)), tid)]

    trained = []

    def fold_models(c, train, owners, F=None, cache=None):
        trained.append((tuple(owners), F, c.person.estimate))
        return {"plain": "plain", "free": "free"}, {"n_cycles": len(train)}

    tracked = []

    def track(c, models, seq, variant, view, joints):
        subject = seq.name.split("_")[0]
        est = loso.adapts(c, joints)
        # the person estimate: better the faster it is; the plain model: 20 mm, but 0 on C
        mm = 10.0 + 100.0 * c.person.obs_std if est else (0.0 if subject == "C" else 20.0)
        tracked.append((subject, len(seq.joints), variant, view, joints, est, c.person.obs_std))
        return {
            "mean_mm": mm,
            "std_mm": 0.0,
            "max_mm": mm,
            "draws_per_accept": 1.0,
            "bound_hits": 0.0,
            "frames": len(seq.joints),
            "sequence": seq.name,
        }

    monkeypatch.setattr(loso, "folds", folds)
    monkeypatch.setattr(loso, "sequences", sequences)
    monkeypatch.setattr(loso, "fold_models", fold_models)
    monkeypatch.setattr(loso, "track", track)
    info = lambda s, *a: {"subject": s, "floor_mm": 1.0, "trials": [], "train_cycles": 0}
    monkeypatch.setattr(loso, "fold_info", info)
    monkeypatch.setattr(common, "first_frames", lambda seq, n: seq._replace(joints=seq.joints[:n]) if n else seq)

    # an inner subject's sequence: its longest trial, cut
    assert [len(loso_nested.inner_sequence(["B_1", "B_2"], n).joints) for n in (0, 50)] == [90, 50]
    assert len(loso_nested.inner_sequence(["A_1", "A_2"], 0).joints) == 80

    res = loso_nested.run(cfg, None, lambda *a, **k: _Bar())

    inner_calls = [t for t in tracked if t[2] == "pft" and t[1] == 30]
    # 6 inner folds x (all: shipped, fast, none; 3: one cell all three share) x 2 views
    assert len(inner_calls) == 6 * 4 * 2
    # t's longest trial, cut to 30 frames (B's longest is its first, A's its second)
    assert {t[1] for t in inner_calls} == {30}
    # the inner folds pass the outer fold's pace F; the outer run lets each fold find its own
    inner_trained = [t for t in trained if t[1] is not None]
    assert len(inner_trained) == 6 * 4  # per inner fold: a model per cell tracked (the fake has no cache)
    med = lambda s: int(np.median([n for o in cycles if o != s for n in cycles[o]]))
    for k, (owners, F, _) in enumerate(inner_trained):
        s = "ABC"[k // 8]  # the outer folds in turn, two inner folds of four cells each
        t = [x for x in "ABC" if x != s][(k % 8) // 4]
        assert s not in owners and t not in owners and "Z" in owners
        assert sorted(set(owners)) == sorted({"A", "B", "C", "Z"} - {s, t})
        assert F == med(s)

    # A and B see C's 0 mm without the estimate: "none" wins their "all" cells (10 < 12);
    # C never sees its own 0 mm and takes "fast"; the 3-joint cells tie, so "shipped"
    assert res["nested"]["choice"] == {
        "A": {"all": "none", "3": "shipped"},
        "B": {"all": "none", "3": "shipped"},
        "C": {"all": "fast", "3": "shipped"},
    }
    assert res["nested"]["inner_mean_mm"]["C"]["all"] == {"shipped": 15.0, "fast": 12.0, "none": 20.0}
    rows = {(r["subject"], r["joints"], r["view"]): r for r in res["cells"]}
    assert rows[("A", "all", "lateral")]["candidate"] == "none" and not rows[("A", "all", "lateral")]["person"]
    assert rows[("C", "all", "frontal")]["candidate"] == "fast" and rows[("C", "all", "frontal")]["person"]
    assert rows[("C", "all", "frontal")]["mean_mm"] == pytest.approx(12.0)
    outer = [t for t in tracked if t[1] != 30]
    assert {(t[0], t[6]) for t in outer if t[4] == "all" and t[5]} == {("C", 0.02)}
    text = loso_nested.markdown(res)
    assert "| C | fast | shipped |" in text and "fast: person.obs_std = 0.02" in text
    json.dumps(common.clean(res))  # the results and the candidates are plain JSON
    # one subject has no other to score the candidates on
    monkeypatch.setattr(loso, "folds", lambda cfg_, data=None: (folds(cfg_)[0][:1], "fake"))
    with pytest.raises(ValueError, match=r"data\.subjects.*two or more; got \['A'\]"):
        loso_nested.run(cfg, None, lambda *a, **k: _Bar())


class _Bar:
    def update(self, *a, **k):
        pass

    def close(self):
        pass


def test_candidates_are_checked_like_a_file():
    with pytest.raises(ValueError, match=r"nest\.toml: key 'nested\.candidates\.x\.data': a candidate sets only"):
        _cfg(x={"data": {"frames": 10}})
    with pytest.raises(ValueError, match=r"unknown key 'nested\.candidates\.x\.person\.obs_sd'"):
        _cfg(x={"person": {"obs_sd": 0.1}})
    with pytest.raises(ValueError, match=r"key 'nested\.candidates\.x\.person\.obs_std' must be a number"):
        _cfg(x={"person": {"obs_std": "slow"}})
    with pytest.raises(ValueError, match=r"key 'nested\.candidates' must name at least one candidate"):
        _cfg()
    raw = {"experiment": {"name": "n", "kind": "loso_nested"}, "nested": {"candidates": {"x": 3}}}
    with pytest.raises(ValueError, match=r"key 'nested\.candidates' must be a table of tables"):
        config.validate(raw, "n.toml")
    for cand, match in (
        ({"model": {"pace": "longest"}}, r"nested\.candidates\.x\.model\.pace': a candidate may not set"),
        ({"person": {"ceiling": True}}, r"nested\.candidates\.x\.person\.ceiling'"),
        ({"tracker": {"variants": ["pft"]}}, r"nested\.candidates\.x\.tracker\.variants'"),
        ({"person": 3}, r"key 'nested\.candidates\.x\.person' must be a table, got int 3"),
        ({"model": {"d": 300}}, r"nested\.frames' must be 0 \(all\) or more than nested\.candidates\.x\.model\.d=300"),
    ):
        with pytest.raises(ValueError, match=match):
            _cfg(x=cand)
    # the kind without nesting does not take the section
    with pytest.raises(ValueError, match=r"unknown section 'nested'"):
        config.validate({"experiment": {"name": "n", "kind": "loso"}, "nested": {}}, "n.toml")
    cfg = config.load(REPO / "configs" / "loso_nested.toml")
    assert list(cfg.nested.candidates)[0] == "shipped" and config.candidate(cfg, "shipped").person == cfg.person
    assert config.candidate(cfg, "estimate_8").person.min_points == 8
    assert type(config.candidate(cfg, "shipped")) is config.LosoConfig
    # a candidate carries no [quick] of its own: the nested run's [quick] shrinks the base
    assert not config.candidate(cfg, "shipped").quick and config.apply_quick(config.candidate(cfg, "shipped"))
    assert json.loads(json.dumps(config.to_dict(cfg)))["nested"]["candidates"]["one_b"] == {
        "person": {"many_points": 0}
    }


def test_cell_key_tells_which_candidates_track_a_joint_set_alike():
    cfg = _cfg(shipped={}, fast={"person": {"obs_std": 0.02}}, none={"person": {"estimate": False}})
    c = {n: config.candidate(cfg, n) for n in cfg.nested.candidates}
    key = loso_nested.cell_key
    # three joints do not estimate the person under any of them: one cell
    assert key(c["shipped"], "3") == key(c["fast"], "3") == key(c["none"], "3")
    assert len({key(v, "all") for v in c.values()}) == 3
    assert key(c["shipped"], "all") != key(c["shipped"], "3")


def test_fold_models_trains_a_model_shared_by_two_configs_once(monkeypatch):
    """`loso.fold_models` with a cache: configs that differ only in how the person is
    estimated share their models; a new b_observed trains one more."""
    from aspace_jax.prior import from_motions

    calls = []

    targets = []

    def learn(train, b, **kw):
        calls.append((b, "subjects" in kw))
        if "subjects" in kw:
            targets.append(kw["person_target"])
        return f"model b={b} free={'subjects' in kw}", {"n_cycles": len(train)}

    monkeypatch.setattr(from_motions, "learn_from_motions", learn)
    cfg = _cfg(shipped={})
    c = lambda **p: config.override(config.candidate(cfg, "shipped"), person={"b_observed": 10, **p})  # noqa: E731
    train, owners, cache = [np.zeros((40, 15, 3))] * 3, ["A", "A", "B"], {}
    first = loso.fold_models(c(obs_std=0.05), train, owners, cache=cache)[0]
    assert calls == [(5, False), (10, True)] and first["free"] == "model b=10 free=True"
    assert loso.fold_models(c(obs_std=0.1), train, owners, cache=cache)[0] == first
    assert loso.fold_models(c(estimate=False), train, owners, cache=cache)[0] == {"plain": first["plain"]}
    assert len(calls) == 2
    loso.fold_models(c(b_observed=7), train, owners, cache=cache)
    assert calls[2:] == [(7, True)]
    # another pace is another model
    loso.fold_models(c(obs_std=0.05), train, owners, F=33, cache=cache)
    assert calls[3:] == [(5, False), (10, True)]
    # another prior of the person is another offset-free model, trained with it
    targets.clear()
    loso.fold_models(c(prior_target="mirror"), train, owners, cache=cache)
    assert calls[5:] == [(10, True)] and targets == ["mirror"]


def test_a_cell_tracks_in_the_dimensions_of_its_joint_count(monkeypatch):
    """[person] many_points: a joint set observing at least that many joints tracks at
    b_many, one with fewer at b_observed, one under min_points at model.b; the outer run
    trains and tracks each cell with its own b and says which in its row, and the nested
    key counts a b_many cell alike with a b_observed one of the same b."""
    cfg = _cfg(shipped={"person": {"min_points": 3, "b_observed": 10, "many_points": 8, "b_many": 15}})
    c = config.candidate(cfg, "shipped")
    assert loso.cell_config(c, "all").person.b_observed == 15
    assert loso.cell_config(c, "3").person.b_observed == 10
    assert loso.cell_config(loso.cell_config(c, "all"), "all") == loso.cell_config(c, "all")
    # eight joints are enough, seven are not
    seven = "head,l_wrist,r_wrist,l_heel,r_heel,l_knee,r_knee"
    eight = seven + ",pelvis"
    assert [loso.cell_config(c, j).person.b_observed for j in (eight, seven)] == [15, 10]
    plain15 = config.override(c, person={"b_observed": 15, "many_points": 0})
    assert loso_nested.cell_key(c, "all") == loso_nested.cell_key(plain15, "all")
    assert loso_nested.cell_key(c, "3") != loso_nested.cell_key(plain15, "3")
    off = config.override(c, person={"many_points": 0})
    assert loso.cell_config(off, "all") is off

    monkeypatch.setattr(
        loso, "folds", lambda cfg_, data=None: ([("A", [np.zeros((40, 15, 3))], ["A_1"], ["B"])], "fake")
    )
    monkeypatch.setattr(loso, "sequences", lambda tid, data=None: [_Seq(np.zeros((30, 15, 3)), tid)])
    monkeypatch.setattr(loso, "fold_models", lambda c_, *a, **k: ({"plain": 0, "free": c_.person.b_observed}, {}))
    monkeypatch.setattr(loso, "fold_info", lambda s, *a: {"subject": s, "trials": [], "train_cycles": 0})
    monkeypatch.setattr(common, "first_frames", lambda seq, n: seq)
    seen = []

    def track(c_, models, seq, variant, view, joints):
        seen.append((joints, loso.adapts(c_, joints) and models["free"]))
        return {
            "mean_mm": 1.0,
            "std_mm": 0.0,
            "max_mm": 1.0,
            "draws_per_accept": 1.0,
            "bound_hits": 0.0,
            "frames": 30,
            "sequence": seq.name,
        }

    monkeypatch.setattr(loso, "track", track)
    few = config.override(
        c,
        person={"min_points": 5},
        eval={"views": ["lateral"], "joint_sets": ["all", "3"]},
        tracker={"variants": ["pft"]},
    )
    res = loso.run(few, None, lambda *a, **k: _Bar(), data=None)
    assert set(seen) == {("all", 15), ("3", False)}
    assert {r["joints"]: r["b"] for r in res["cells"]} == {"all": 15, "3": few.model.b}
    assert "(15 with at least 8 joints)" in loso.settings_line(res)
