"""Which CMU trial is which action, and the train/test splits (reads ``configs/cmu.toml``).

The walking model trains on straight walks only (Table 4.2); test sequences S1 and S2 of
§6.3 are named runs of complete cycles of held-out trials. The TOML is validated when
read: an unknown key or a value of the wrong type raises ValueError naming the key.
Finding and loading the trials themselves is `aspace_jax.datasets`.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import NamedTuple

from aspace_jax.core.files import REPO_ROOT, read_toml

ACTIONS = ("walk", "run", "jump", "kick", "exercise")
DEFAULT_PATH = REPO_ROOT / "configs" / "cmu.toml"
TRIAL_ID = re.compile(r"^(\d\d)_(\d\d)$")


class Trial(NamedTuple):
    """One catalogued trial."""

    id: str
    subject: str
    action: str
    straight: bool
    in_table_4_2: bool
    note: str
    spans: tuple = ()  # [start, stop) frame spans that are the action (and straight); () = all


class SequenceSpec(NamedTuple):
    """A named test sequence as catalogued: ``n_cycles`` complete cycles of ``trial``
    starting at its cycle ``first_cycle`` (`datasets.test_sequence` loads it)."""

    name: str
    trial: str
    first_cycle: int
    n_cycles: int


class Split(NamedTuple):
    """Training trials of one action and its named test sequences."""

    train: tuple[str, ...]
    test: dict[str, SequenceSpec]


class Catalogue(NamedTuple):
    """The parsed catalogue.  entries: {trial id: Trial}; splits: {action: Split}."""

    entries: dict[str, Trial]
    splits: dict[str, Split]
    fps: float
    source: str

    def trials(self, action: str | None = "walk", split: str | None = None, straight: bool | None = None) -> list[str]:
        """Sorted trial ids of ``action`` (None: all), filtered by ``straight``.

        split: None (all trials of the action), "train", "test" (the trials of every test
        sequence), "table_4_2" (the trials of the thesis's Table 4.2 training set that the
        catalogue holds, less the test sequences' trials) or a test-sequence name such as
        "S1"."""
        if action is not None and action not in ACTIONS:
            raise ValueError(f"action: unknown action {action!r}; expected one of {', '.join(ACTIONS)}")
        ids = [t.id for t in self.entries.values() if action is None or t.action == action]
        if split is not None:
            if action is None or action not in self.splits:
                raise ValueError(f"split: action {action!r} has no splits in {self.source}")
            sp = self.splits[action]
            if split == "train":
                keep = set(sp.train)
            elif split == "test":
                keep = {s.trial for s in sp.test.values()}
            elif split == "table_4_2":
                keep = {t.id for t in self.entries.values() if t.in_table_4_2} - {s.trial for s in sp.test.values()}
            elif split in sp.test:
                keep = {sp.test[split].trial}
            else:
                raise ValueError(
                    f"split: unknown split {split!r} for {action}; expected train, test, table_4_2 or "
                    f"{', '.join(sp.test) or '(no test sequences)'}"
                )
            ids = [i for i in ids if i in keep]
        if straight is not None:
            ids = [i for i in ids if self.entries[i].straight == straight]
        return sorted(ids)

    def test_sequence(self, name: str, action: str = "walk") -> SequenceSpec:
        """The named test sequence of ``action`` (e.g. "S1")."""
        sp = self.splits.get(action)
        if sp is None or name not in sp.test:
            known = ", ".join(sp.test) if sp else "none"
            raise ValueError(f"test sequence: unknown {name!r} for {action} (known: {known})")
        return sp.test[name]


def trial_subject(trial_id: str, where: str = "trial id") -> str:
    """The subject "SS" of a trial id "SS_TT"; ValueError naming ``where`` otherwise."""
    m = TRIAL_ID.match(trial_id)
    if not m:
        raise ValueError(f"{where} {trial_id!r} is not of the form SS_TT (e.g. 16_15)")
    return m.group(1)


def _type_error(where, key, want, got):
    return ValueError(f"{where}: key {key!r} must be {want}, got {type(got).__name__} {got!r}")


def _check_keys(where, table, allowed, required=()):
    for k in table:
        if k not in allowed:
            raise ValueError(f"{where}: unknown key {k!r} (allowed: {', '.join(allowed)})")
    for k in required:
        if k not in table:
            raise ValueError(f"{where}: missing key {k!r}")


def _spans(where, raw) -> tuple:
    """A trial's ``spans`` key: sorted, disjoint [start, stop) frame pairs."""
    want = "a list of [start, stop) frame pairs, 0 <= start < stop, sorted and disjoint"
    if not isinstance(raw, list) or not all(
        isinstance(p, list) and len(p) == 2 and all(type(v) is int for v in p) and 0 <= p[0] < p[1] for p in raw
    ):
        raise _type_error(where, "spans", want, raw)
    if any(b[0] < a[1] for a, b in zip(raw, raw[1:])):
        raise _type_error(where, "spans", want, raw)
    return tuple((p[0], p[1]) for p in raw)


def _parse(doc: dict, source: str) -> Catalogue:
    _check_keys(source, doc, ("version", "fps", "trials", "splits"), ("trials",))
    if "version" in doc and (type(doc["version"]) is not int or doc["version"] != 1):
        raise ValueError(f"{source}: key 'version' must be the integer 1, got {doc['version']!r}")
    fps = doc.get("fps", 120.0)
    if type(fps) not in (int, float) or fps <= 0:
        raise _type_error(source, "fps", "a positive number", fps)
    if not isinstance(doc["trials"], dict):
        raise _type_error(source, "trials", "a table", doc["trials"])
    entries: dict[str, Trial] = {}
    for tid, t in doc["trials"].items():
        where = f"{source}: trials.{tid}"
        subject = trial_subject(tid, f"{where}: key")
        if not isinstance(t, dict):
            raise _type_error(f"{source}: trials", tid, "a table", t)
        _check_keys(where, t, ("action", "straight", "in_table_4_2", "note", "spans"), ("action", "straight"))
        if t["action"] not in ACTIONS:
            raise ValueError(f"{where}: key 'action' must be one of {', '.join(ACTIONS)}, got {t['action']!r}")
        for k in ("straight", "in_table_4_2"):
            if k in t and type(t[k]) is not bool:
                raise _type_error(where, k, "true or false", t[k])
        if "note" in t and not isinstance(t["note"], str):
            raise _type_error(where, "note", "a string", t["note"])
        entries[tid] = Trial(
            tid,
            subject,
            t["action"],
            t["straight"],
            t.get("in_table_4_2", False),
            t.get("note", ""),
            _spans(where, t.get("spans", [])),
        )
    splits: dict[str, Split] = {}
    raw_splits = doc.get("splits", {})
    if not isinstance(raw_splits, dict):
        raise _type_error(source, "splits", "a table", raw_splits)
    for action, sp in raw_splits.items():
        where = f"{source}: splits.{action}"
        if action not in ACTIONS:
            raise ValueError(f"{source}: splits: unknown key {action!r} (allowed: {', '.join(ACTIONS)})")
        if not isinstance(sp, dict):
            raise _type_error(f"{source}: splits", action, "a table", sp)
        _check_keys(where, sp, ("train", "test"), ("train",))
        train = sp["train"]
        if not isinstance(train, list) or not all(isinstance(x, str) for x in train):
            raise _type_error(where, "train", "a list of trial ids", train)
        for x in train:
            if x not in entries:
                raise ValueError(f"{where}: key 'train' names {x!r}, which is not in [trials]")
            if entries[x].action != action:
                raise ValueError(f"{where}: key 'train' names {x!r}, a {entries[x].action} trial")
        tests: dict[str, SequenceSpec] = {}
        raw_tests = sp.get("test", {})
        if not isinstance(raw_tests, dict):
            raise _type_error(where, "test", "a table", raw_tests)
        for name, ts in raw_tests.items():
            w = f"{where}.test.{name}"
            if not isinstance(ts, dict):
                raise _type_error(f"{where}.test", name, "a table", ts)
            _check_keys(w, ts, ("trial", "first_cycle", "n_cycles"), ("trial", "n_cycles"))
            if not isinstance(ts["trial"], str) or ts["trial"] not in entries:
                raise ValueError(f"{w}: key 'trial' must name a trial in [trials], got {ts['trial']!r}")
            if ts["trial"] in train:
                raise ValueError(f"{w}: key 'trial': {ts['trial']} is also in the training set")
            for k, lo in (("first_cycle", 0), ("n_cycles", 1)):
                v = ts.get(k, 0)
                if type(v) is not int or v < lo:
                    raise _type_error(w, k, f"an integer >= {lo}", v)
            tests[name] = SequenceSpec(name, ts["trial"], ts.get("first_cycle", 0), ts["n_cycles"])
        splits[action] = Split(tuple(train), tests)
    return Catalogue(entries, splits, float(fps), source)


def load(path: str | os.PathLike | None = None) -> Catalogue:
    """Read and validate a catalogue TOML (default: the repository's configs/cmu.toml)."""
    p = Path(path) if path is not None else DEFAULT_PATH
    return _parse(read_toml(p, "catalogue"), str(p))
