"""Tests of the CMU trial catalogue (configs/cmu.toml) and its validation."""

import csv

import pytest

from aspace_jax import mocap
from aspace_jax.mocap import catalogue

TABLE_4_2_PRESENT = {"02_01", "02_02", "16_15", "16_16", "16_21", "16_22", "16_31", "16_32", "35_01"}


@pytest.fixture(scope="module")
def cat():
    return catalogue.load()


def test_default_catalogue(cat):
    train = cat.trials("walk", "train")
    assert set(train) <= TABLE_4_2_PRESENT
    s1, s2 = cat.test_sequence("S1"), cat.test_sequence("S2")
    assert s1.trial not in train and s2.trial not in train
    subjects = {cat.entries[t].subject for t in train}
    assert cat.entries[s1.trial].subject in subjects  # S1: subject seen in training
    assert cat.entries[s2.trial].subject not in subjects  # S2: subject never seen
    assert all(cat.entries[t].straight for t in train)
    assert cat.trials("walk", "test") == sorted([s1.trial, s2.trial])
    assert cat.trials("walk", "S1") == [s1.trial]
    assert set(cat.trials("walk", straight=True)) == TABLE_4_2_PRESENT | {"10_04"}
    assert {t for t, e in cat.entries.items() if e.in_table_4_2} == TABLE_4_2_PRESENT
    assert cat.fps == 120.0
    for t in ("16_11", "16_17", "16_23", "16_30", "09_12", "16_33", "16_34"):
        assert not cat.entries[t].straight


@pytest.mark.realdata
def test_catalogue_matches_index(cat, data_root):
    rows = [r for r in csv.DictReader(open(data_root / "cmu" / "INDEX.csv")) if r["category"] != "skeleton"]
    assert {r["trial"] for r in rows} == set(cat.entries)
    to_action = {"walk": "walk", "run/jog": "run", "jump": "jump", "kick": "kick"}
    for r in rows:
        e = cat.entries[r["trial"]]
        assert e.action == to_action.get(r["category"], "exercise"), r["trial"]
        assert e.in_table_4_2 == (r["in_table_4_2"] == "yes"), r["trial"]
        assert e.subject == r["subject"]
        assert catalogue.trial_path(data_root, r["trial"]) == data_root / r["file"]


@pytest.mark.realdata
def test_test_sequences_exist(cat, data_root):
    for name in ("S1", "S2"):
        seq = cat.test_sequence(name)
        m = mocap.load(catalogue.trial_path(data_root, seq.trial))
        a, b = catalogue.test_frames(m, seq)
        assert 0 <= a < b <= len(m.joints)
        assert 0.8 * seq.n_cycles < (b - a) / m.fps < 1.4 * seq.n_cycles


@pytest.mark.realdata
def test_load_action(cat, data_root):
    ms = catalogue.load_action("walk", data_root, split="train")
    assert [m.name for m in ms] == cat.trials("walk", "train")


def test_trial_path_rejects_bad_id(tmp_path):
    with pytest.raises(ValueError, match="16-15"):
        catalogue.trial_path(tmp_path, "16-15")


def test_trials_rejects_unknown(cat):
    with pytest.raises(ValueError, match="swim"):
        cat.trials("swim")
    with pytest.raises(ValueError, match="S9"):
        cat.trials("walk", "S9")
    with pytest.raises(ValueError, match="S9"):
        cat.test_sequence("S9")


GOOD = """
version = 1
fps = 120.0
[splits.walk]
train = ["01_01"]
[splits.walk.test.S1]
trial = "01_02"
n_cycles = 2
[trials]
"01_01" = { action = "walk", straight = true, in_table_4_2 = true, note = "walk" }
"01_02" = { action = "walk", straight = true }
"""


def _cat(tmp_path, text):
    p = tmp_path / "c.toml"
    p.write_text(text)
    return catalogue.load(p)


def test_small_catalogue(tmp_path):
    c = _cat(tmp_path, GOOD)
    assert c.trials("walk", "train") == ["01_01"]
    assert c.test_sequence("S1") == catalogue.TestSequence("S1", "01_02", 0, 2)


@pytest.mark.parametrize("old,new,key", [
    ("fps = 120.0", "fps = 120.0\nseed = 3", "seed"),
    ("fps = 120.0", 'fps = "fast"', "fps"),
    ("version = 1", "version = 2", "version"),
    ('straight = true }', 'straight = "yes" }', "straight"),
    ('note = "walk"', 'notes = "walk"', "notes"),
    ('action = "walk", straight = true }', 'action = "swim", straight = true }', "action"),
    ('train = ["01_01"]', 'train = "01_01"', "train"),
    ('train = ["01_01"]', 'train = ["01_03"]', "train"),
    ('train = ["01_01"]', 'train = ["01_01", "01_02"]', "trial"),
    ("n_cycles = 2", "n_cycles = 0", "n_cycles"),
    ("n_cycles = 2", "n_cycles = 2\nframes = 3", "frames"),
    ('"01_02" =', '"1_2" =', "1_2"),
    ("[splits.walk]", "[splits.swim]\ntrain=[]\n[splits.walk]", "swim"),
])
def test_catalogue_validation(tmp_path, old, new, key):
    assert old in GOOD
    with pytest.raises(ValueError, match=f"c.toml.*'?{key}'?"):
        _cat(tmp_path, GOOD.replace(old, new, 1))


def test_catalogue_bad_toml(tmp_path):
    with pytest.raises(ValueError, match="c.toml"):
        _cat(tmp_path, "trials = [")
