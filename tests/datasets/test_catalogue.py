"""Tests of the CMU trial catalogue (configs/cmu.toml) and its validation, and of the data
access built on it (`aspace_jax.datasets`: the data folder, names, cycles, test sequences)."""

import csv
from pathlib import Path

import numpy as np
import pytest

from aspace_jax.datasets import catalogue
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.io import mocap

TABLE_4_2_PRESENT = {
    "02_01",
    "02_02",
    "16_15",
    "16_16",
    "16_21",
    "16_22",
    "16_31",
    "16_32",
    "35_01",
    "05_01",
    "07_01",
    "07_02",
    "07_03",
    "07_06",
    "07_07",
    "07_08",
    "07_09",
    "07_10",
    "07_11",
    "08_01",
    "08_02",
    "08_03",
    "08_06",
    "08_09",
    "08_10",
}
#: the straight walks outside Table 4.2 (S2, the straight parts of 09_12 and 26_01, 06_01, 08_08)
OTHER_STRAIGHT = {"10_04", "09_12", "26_01", "06_01", "08_08"}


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
    assert set(cat.trials("walk", straight=True)) == TABLE_4_2_PRESENT | OTHER_STRAIGHT
    assert cat.entries["09_12"].spans == ((0, 160), (620, 830))  # its two straight forward parts
    assert cat.entries["26_01"].spans == ((650, 810),)  # the last cycle of its loop
    assert all(not cat.entries[t].spans for t in TABLE_4_2_PRESENT)
    assert {t for t, e in cat.entries.items() if e.in_table_4_2} == TABLE_4_2_PRESENT
    assert cat.fps == 120.0
    # veers, turns, slow, brisk and exaggerated walks, uneven terrain, loops
    for t in (
        "16_11",
        "16_17",
        "16_23",
        "16_30",
        "16_33",
        "16_34",
        "07_04",
        "07_05",
        "07_12",
        "08_04",
        "08_05",
        "08_07",
        "08_11",
        "03_01",
        "29_01",
    ):
        assert not cat.entries[t].straight, t


@pytest.mark.realdata
def test_catalogue_matches_index(cat, data_root):
    rows = [r for r in csv.DictReader(open(data_root / "cmu" / "INDEX.csv")) if r["category"] != "skeleton"]
    # the later rows give the trial number alone ("01" of subject 03)
    for r in rows:
        r["trial"] = r["trial"] if "_" in r["trial"] else f"{r['subject']}_{r['trial']}"
    assert {r["trial"] for r in rows} == set(cat.entries)
    # uneven-terrain walks ("other") and walks that loop back ("turn") are walking
    to_action = {"walk": "walk", "run/jog": "run", "jump": "jump", "kick": "kick", "other": "walk", "turn": "walk"}
    for r in rows:
        e = cat.entries[r["trial"]]
        assert e.action == to_action.get(r["category"], "exercise"), r["trial"]
        assert e.in_table_4_2 == (r["in_table_4_2"] == "yes"), r["trial"]
        assert e.subject == r["subject"]
        assert datasets.trial_path(data_root, r["trial"]) == data_root / r["file"]


@pytest.mark.realdata
def test_test_sequences_exist(cat, data_root):
    for name in ("S1", "S2"):
        seq = cat.test_sequence(name)
        m = mocap.load(datasets.trial_path(data_root, seq.trial))
        a, b = datasets.test_frames(m, seq)
        assert 0 <= a < b <= len(m.joints)
        assert 0.8 * seq.n_cycles < (b - a) / m.fps < 1.4 * seq.n_cycles


@pytest.mark.realdata
def test_load_action(cat, data_root):
    ms = datasets.load_action("walk", data_root, split="train")
    assert [m.name for m in ms] == cat.trials("walk", "train")


def test_trial_path_rejects_bad_id(tmp_path):
    with pytest.raises(ValueError, match="16-15"):
        datasets.trial_path(tmp_path, "16-15")


def test_data_dir(tmp_path, monkeypatch):
    (tmp_path / "cmu").mkdir()
    monkeypatch.delenv("ASPACE_DATA", raising=False)
    assert datasets.data_dir(tmp_path) == tmp_path
    monkeypatch.setenv("ASPACE_DATA", str(tmp_path))
    assert datasets.data_dir() == tmp_path
    with pytest.raises(ValueError, match=r"^data: data folder .*empty has no cmu/"):
        datasets.data_dir(tmp_path / "empty")
    monkeypatch.setenv("ASPACE_DATA", str(tmp_path / "empty"))
    with pytest.raises(ValueError, match="ASPACE_DATA"):
        datasets.data_dir(required=False)  # a folder asked for by name must exist
    monkeypatch.delenv("ASPACE_DATA")
    monkeypatch.setattr(datasets, "DEFAULT_DATA", tmp_path / "nowhere")
    assert datasets.data_dir(required=False) is None
    with pytest.raises(ValueError, match="no motion-capture data found"):
        datasets.data_dir()


def test_motion_path(tmp_path):
    (tmp_path / "cmu").mkdir()
    assert datasets.motion_path("some/file.bvh") == Path("some/file.bvh")
    assert datasets.motion_path("16_15", tmp_path) == tmp_path / "cmu" / "16" / "16_15.amc"
    with pytest.raises(ValueError, match="'walk': expected a motion file .*a CMU trial id such as 16_15.*S1, S2"):
        datasets.motion_path("walk", tmp_path)
    assert datasets.motion_path("s1", tmp_path) == tmp_path / "cmu" / "16" / "16_16.amc"  # a catalogue name


def test_synthetic_cycles_and_test_sequence():
    cyc = datasets.synthetic_cycles(seed=0, n_subjects=2, n_cycles=3, trials_per_subject=1)
    assert cyc.source == "synthetic" and set(cyc.subject) == {"00", "01"}
    assert len(cyc.joints) == len(cyc.trial) == len(cyc.frames) > 0
    assert all(j.shape == (b - a, 15, 3) for j, (a, b) in zip(cyc.joints, cyc.frames))
    assert cyc.names()[0] == f"{cyc.trial[0]}:{cyc.frames[0][0]}-{cyc.frames[0][1]}"
    assert cyc.trials() == sorted(set(cyc.trial)) == cyc.read == ["synthetic_00_00", "synthetic_01_00"]
    seq = datasets.test_sequence("synthetic", cycles=1)
    assert isinstance(seq, datasets.TestSequence) and seq.cycles == 1
    assert seq.joints.shape == (seq.frames[1] - seq.frames[0], 15, 3)


@pytest.mark.realdata
def test_walking_cycles_cover_every_straight_walk(cat, data_root):
    cyc = datasets.action_cycles("walk", data_root, split=None, straight=True)
    assert cyc.read == cyc.trials() == cat.trials("walk", straight=True)  # every straight walk gives cycles
    assert cyc.source == f"cmu:{data_root}"
    assert all(cat.entries[t].subject == s for t, s in zip(cyc.trial, cyc.subject))
    train = datasets.action_cycles("walk", data_root)
    assert train.trials() == cat.trials("walk", "train") and len(train.joints) < len(cyc.joints)


@pytest.mark.realdata
def test_named_test_sequences(cat, data_root):
    s1 = datasets.test_sequence("s1", data_root)  # names are case-insensitive
    spec = cat.test_sequence("S1")
    assert (s1.name, s1.trial, s1.cycles) == ("S1", spec.trial, spec.n_cycles)
    assert datasets.test_sequence("S1", data_root, cycles=1).frames[0] == s1.frames[0]
    with pytest.raises(ValueError, match="^cycles: test sequence S1"):
        datasets.test_sequence("S1", data_root, cycles=spec.n_cycles + 1)
    by_id = datasets.test_sequence(spec.trial, data_root, cycles=1)
    assert by_id.trial == spec.trial and by_id.cycles == 1


def test_named_test_looks_in_every_split(cat):
    """A test sequence's name resolves in its action's split first, then in the others';
    anything else (a trial id, a path) is not a name."""
    assert datasets.named_test("s2") == cat.test_sequence("S2")
    assert datasets.named_test("R1") == cat.test_sequence("R1", "run")  # asked for walk
    assert datasets.named_test("r1", "run") == cat.test_sequence("R1", "run")
    assert datasets.named_test(cat.test_sequence("S1").trial) is None
    assert datasets.named_test("S9") is None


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
    assert c.test_sequence("S1") == catalogue.SequenceSpec("S1", "01_02", 0, 2)


@pytest.mark.parametrize(
    "old,new,key",
    [
        ("fps = 120.0", "fps = 120.0\nseed = 3", "seed"),
        ("fps = 120.0", 'fps = "fast"', "fps"),
        ("version = 1", "version = 2", "version"),
        ("straight = true }", 'straight = "yes" }', "straight"),
        ('note = "walk"', 'notes = "walk"', "notes"),
        ('action = "walk", straight = true }', 'action = "swim", straight = true }', "action"),
        ('train = ["01_01"]', 'train = "01_01"', "train"),
        ('train = ["01_01"]', 'train = ["01_03"]', "train"),
        ('train = ["01_01"]', 'train = ["01_01", "01_02"]', "trial"),
        ("n_cycles = 2", "n_cycles = 0", "n_cycles"),
        ("n_cycles = 2", "n_cycles = 2\nframes = 3", "frames"),
        ('"01_02" =', '"1_2" =', "1_2"),
        ("[splits.walk]", "[splits.swim]\ntrain=[]\n[splits.walk]", "swim"),
    ],
)
def test_catalogue_validation(tmp_path, old, new, key):
    assert old in GOOD
    with pytest.raises(ValueError, match=f"c.toml.*'?{key}'?"):
        _cat(tmp_path, GOOD.replace(old, new, 1))


def test_catalogue_bad_toml(tmp_path):
    with pytest.raises(ValueError, match="c.toml"):
        _cat(tmp_path, "trials = [")


@pytest.mark.parametrize(
    "spans", ["0-160", [[0]], [[5, 5]], [[-1, 4]], [[0, 10], [5, 20]], [[10, 20], [0, 5]], [[0, 1.5]]]
)
def test_catalogue_rejects_bad_spans(spans):
    doc = {"trials": {"09_12": {"action": "walk", "straight": True, "spans": spans}}}
    with pytest.raises(ValueError, match=r"trials\.09_12: key 'spans' must be a list of \[start, stop\)"):
        catalogue._parse(doc, "cat.toml")


def test_in_spans():
    cyc = [(0, 10), (10, 25), (25, 40), (40, 52)]
    assert datasets.in_spans(cyc, ()) == cyc
    assert datasets.in_spans(cyc, ((0, 25), (39, 60))) == [(0, 10), (10, 25), (40, 52)]
    assert datasets.in_spans(cyc, ((5, 30),)) == [(10, 25)]  # a cycle must lie wholly inside


@pytest.mark.realdata
def test_spans_keep_only_the_straight_parts(cat, data_root):
    """09_12 walks forward, backward and sideways: its cycles outside the catalogued
    spans are not training cycles, and its test sequences are one per span."""
    whole = mocap.cycles(mocap.load(data_root / "cmu" / "09" / "09_12.amc"))
    assert len(whole) > 6  # backward and sideways strides are cycles too
    cyc = datasets.action_cycles("walk", data_root, split=None, straight=True)
    mine = [f for t, f in zip(cyc.trial, cyc.frames) if t == "09_12"]
    assert mine == [c for c in whole if any(a <= c[0] and c[1] <= b for a, b in cat.entries["09_12"].spans)]
    assert len(mine) == 2 and "09" in cyc.subject
    seqs = datasets.trial_sequences("09_12", data_root)
    assert [(s.name, s.frames, s.cycles) for s in seqs] == [(f"09_12:{a}-{b}", (a, b), 1) for a, b in mine]
    w = mocap.load_world(data_root / "cmu" / "09" / "09_12.amc").joints
    for s in seqs:  # forward: the pelvis moves along the facing direction at a walking pace
        a, b = s.frames
        assert s.joints.shape == (b - a, 15, 3)
        assert np.allclose(s.joints, mocap.to_performance_frame(w[a:b]))
        adv = s.joints[-1, 0, 0] - s.joints[0, 0, 0]
        assert 0.9 < adv / ((b - a) / 120.0) < 1.4
    assert datasets.test_sequence("09_12", data_root).frames == seqs[0].frames
    with pytest.raises(ValueError, match="09_12 frames 0-160: 1 consecutive complete cycles, need 2"):
        datasets.trial_sequences("09_12", data_root, cycles=2)
    assert [s.name for s in datasets.trial_sequences("16_15", data_root)] == [
        datasets.test_sequence("16_15", data_root).name
    ]
