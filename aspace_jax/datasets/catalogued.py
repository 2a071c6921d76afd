"""Data access, all of it: where the motion-capture data lives, how names resolve to
files, and the training and test material cut from the trials (or from the synthetic
walker).

Data folder: the ``data`` argument, else ``$ASPACE_DATA``, else ``../shared/data`` relative to
the repository, all with the layout of that folder (``cmu/INDEX.csv``,
``cmu/<SS>/<SS>.asf``, ``cmu/<SS>/<SS>_<TT>.amc``).  Which trial is which action, the
training split and the named test sequences (S1, S2) come from the catalogue
(`catalogue`, configs/cmu.toml), which this module reads and never duplicates.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from aspace_jax.core import body
from aspace_jax.core.files import REPO_ROOT
from aspace_jax.datasets import catalogue, synthetic
from aspace_jax.datasets import catalogue as catalogue_mod
from aspace_jax.io import mocap
from aspace_jax.io.mocap import cycle_performances, cycles, resample

DEFAULT_DATA = REPO_ROOT.parent / "shared" / "data"


def data_dir(explicit: str | os.PathLike | None = None, *, required: bool = True) -> Path | None:
    """The data folder to use, or None when none is found and ``required`` is False.

    Raises ValueError naming the folder when one was asked for (argument or
    ``ASPACE_DATA``) but does not hold ``cmu/``.
    """
    if explicit is not None:
        cand, why = Path(explicit), "data"
    elif os.environ.get("ASPACE_DATA"):
        cand, why = Path(os.environ["ASPACE_DATA"]), "ASPACE_DATA"
    else:
        cand, why = DEFAULT_DATA, None
    if (cand / "cmu").is_dir():
        return cand
    if why is not None:
        raise ValueError(
            f"{why}: data folder {cand} has no cmu/ subfolder (expected "
            f"cmu/<subject>/<trial>.amc files and their .asf skeletons)"
        )
    if required:
        raise ValueError(
            "no motion-capture data found: give data (a folder holding cmu/), set ASPACE_DATA, "
            f"or place it at {DEFAULT_DATA}"
        )
    return None


def trial_path(data_root: str | os.PathLike, trial_id: str) -> Path:
    """The motion file of trial ``SS_TT``: ``<data_root>/cmu/SS/SS_TT.amc``, or the
    ``.bvh`` of that name where only a BVH conversion of the trial is present (data_root:
    see `data_dir`).  A trial with neither gives the ``.amc`` path, which the reader
    then refuses by name."""

    subject = catalogue.trial_subject(trial_id)
    amc = Path(data_root) / "cmu" / subject / f"{trial_id}.amc"
    bvh = amc.with_suffix(".bvh")
    return bvh if not amc.is_file() and bvh.is_file() else amc


#: the `mocap.load` options each motion file type takes (`load_options`)
LOAD_OPTIONS = {
    ".amc": ("skeleton",),
    ".bvh": ("joint_map", "units", "up"),
    ".trc": ("markerset", "static", "up"),
    ".c3d": ("markerset", "static", "up"),
}


def load_options(path: str | os.PathLike, options: dict | None) -> dict:
    """The options of ``options`` (`mocap.load`'s skeleton, joint_map, units, up,
    markerset, static; None values dropped) that the type of file ``path`` takes (`LOAD_OPTIONS`):
    one set of options can be given for files of several types."""
    takes = LOAD_OPTIONS.get(Path(path).suffix.lower(), ())
    return {k: v for k, v in (options or {}).items() if v is not None and k in takes}


def motion_path(spec: str | os.PathLike, data: str | os.PathLike | None = None) -> Path:
    """A motion file named by its path (.amc, .bvh, .trc, .c3d), by a CMU trial id such as
    16_15 or by a catalogue test-sequence name such as S1 (its trial's file), the last two
    looked up in the data folder — the names `test_sequence` accepts."""

    p = Path(spec)
    if p.suffix or p.exists():
        return p
    cat = catalogue.load()
    for split in cat.splits.values():
        for name, seq in split.test.items():
            if name.lower() == str(spec).lower():
                return trial_path(data_dir(data), seq.trial)
    if not catalogue.TRIAL_ID.match(str(spec)):
        names = sorted({n for split in cat.splits.values() for n in split.test})
        raise ValueError(
            f"{spec!r}: expected a motion file (.amc, .bvh, .trc, .c3d), a CMU trial id such as "
            f"16_15, or a test sequence ({', '.join(names)})"
        )
    return trial_path(data_dir(data), str(spec))


def motion_summary(path, skeleton=None) -> dict:
    """What one motion file (.amc with its ASF, .bvh) holds: file, name, frames, fps,
    duration_s, cycles and their cycle_frames, limb_lengths_mm (per limb of `body.LIMB_NAMES`)."""

    m = mocap.load(path, skeleton)
    cyc = mocap.cycles(m)
    lengths = np.asarray(body.limb_lengths(m.joints)) * 1000.0
    return {
        "file": str(path),
        "name": m.name,
        "frames": int(m.joints.shape[0]),
        "fps": float(m.fps),
        "duration_s": float(m.joints.shape[0] / m.fps),
        "cycles": len(cyc),
        "cycle_frames": [list(c) for c in cyc],
        "limb_lengths_mm": {n: round(float(v), 2) for n, v in zip(body.LIMB_NAMES, lengths)},
    }


def load_action(
    action: str = "walk",
    data: str | os.PathLike | None = None,
    split: str | None = "train",
    straight: bool | None = None,
    catalogue=None,
    world: bool = False,
) -> list:
    """The catalogued trials of ``action`` in ``split`` (see `Catalogue.trials`) as a list
    of `Motion` (performance frame, or world frame with ``world=True``), in trial-id order."""

    cat = catalogue if catalogue is not None else catalogue_mod.load()
    ids = cat.trials(action, split, straight)
    if not ids:
        raise ValueError(f"catalogue {cat.source}: no trials of action {action!r} in split {split!r}")
    root = data_dir(data)
    reader = mocap.load_world if world else mocap.load
    return [reader(trial_path(root, t), fps=cat.fps) for t in ids]


# ----------------------------------------------------------------------------- training cycles


class Skipped(NamedTuple):
    """A complete cycle left out of training because joints are missing in it: the
    trial (file stem or trial id), its [start, stop) frames, the joints missing (names);
    or, with frames () and no joints, a motion in which no complete cycle was found."""

    trial: str
    frames: tuple
    joints: tuple


class Cycles(NamedTuple):
    """Performances of one action, one per complete cycle: ``joints[i]`` (T_i,15,3) m in
    the performance frame of that cycle, ``trial[i]`` its trial id, ``subject[i]`` its
    subject id, ``frames[i]`` its [start, stop) frames in the trial; ``read``: every trial
    read, in order, including any without a complete cycle; ``skipped``: the cycles left
    out because a joint is missing in some of their frames (`Skipped`; an aSpace takes
    no NaN posture); ``fps``: the frame rate of the cycles when known."""

    joints: list
    trial: list
    subject: list
    source: str  # "cmu:<folder>", "synthetic" or "files"
    frames: list
    read: list
    skipped: tuple = ()
    fps: float | None = None

    def names(self) -> list:
        """One label per cycle, "<trial>:<start>-<stop>"."""
        return [f"{t}:{a}-{b}" for t, (a, b) in zip(self.trial, self.frames)]

    def trials(self) -> list:
        """The trial ids that gave cycles, sorted."""
        return sorted(set(self.trial))


def in_spans(cycles, spans) -> list:
    """The [start, stop) cycles that lie inside one of ``spans`` (() keeps them all)."""
    if not spans:
        return list(cycles)
    return [(a, b) for a, b in cycles if any(s <= a and b <= e for s, e in spans)]


def _cut_cycles(motions, subjects, source: str, spans=None, fps: float | None = None) -> Cycles:
    """Every motion cut into its complete cycles (`mocap.cycle_performances`), keeping
    those inside the motion's catalogued ``spans`` (one tuple per motion; None: all);
    a cycle with a joint missing (NaN) in any of its frames goes to ``skipped``.  fps:
    the rate every cycle is resampled to in time (`mocap.resample`) after it is cut
    at its motion's own rate, so ``frames`` are the motion's own frames."""

    out = Cycles([], [], [], source, [], [m.name for m in motions], [], fps)
    spans = spans if spans is not None else [()] * len(motions)
    for m, s, keep in zip(motions, subjects, spans):
        perf, cyc = cycle_performances(m)
        if not cyc:
            out.skipped.append(Skipped(m.name, (), ()))
        inside = set(in_spans(cyc, keep))
        for joints, (a, b) in zip(perf, cyc):
            if (a, b) not in inside:
                continue
            joints = np.asarray(joints)
            lost = ~np.isfinite(joints).all(axis=-1).all(axis=0)
            if lost.any():
                names = tuple(body.JOINTS[j] for j in np.flatnonzero(lost))
                out.skipped.append(Skipped(m.name, (int(a), int(b)), names))
                continue
            if fps is not None and abs(float(m.fps) - float(fps)) > 1e-9:
                joints = resample(joints, float(m.fps), float(fps))
            out.joints.append(joints)
            out.trial.append(m.name)
            out.subject.append(s)
            out.frames.append((int(a), int(b)))
    return out._replace(skipped=tuple(out.skipped))


def skipped_messages(skipped) -> list:
    """One line per trial of `Cycles.skipped`: which of its cycles were left out of
    training and the joints missing in them."""

    by = {}
    for s in skipped:
        by.setdefault(s.trial, []).append(s)
    out = []
    for trial, items in by.items():
        if not items[0].frames:
            out.append(f"{trial}: no complete gait cycle in it (too short, or no heel strikes found)")
            continue
        joints = sorted({j for s in items for j in s.joints}, key=body.JOINT_INDEX.get)
        frames = ", ".join(f"{a}-{b}" for a, b in (s.frames for s in items))
        out.append(
            f"{trial}: {len(items)} cycle(s) skipped (frames {frames}): joint(s) {', '.join(joints)} missing "
            "in them (an aSpace takes no posture with a missing joint)"
        )
    return out


def motion_cycles(specs, data=None, options: dict | None = None, mirror: bool = False, min_cycles: int = 2) -> Cycles:
    """The complete cycles of given motions, to train on: ``specs`` are files (.amc,
    .bvh, .trc, .c3d), CMU trial ids (16_15) or `mocap.Motion`s; options: `mocap.load`'s
    options, each passed to the files whose type takes it (`load_options`).

    Motions at different frame rates: each cycle is resampled in time to the highest of
    them (linear interpolation), so every cycle counts frames at one rate (``fps``).  A
    cycle with a joint missing in some frame is skipped (``skipped``, `skipped_messages`;
    its frames are its file's own).
    mirror: add the left-right mirror images (as `action_cycles`).  Subjects: the
    catalogue's for trial ids, else the file's name.
    -> Cycles (source "files").  ValueError naming the files when fewer than
    ``min_cycles`` complete cycles are left."""

    if isinstance(specs, (str, os.PathLike)) or not len(specs):
        raise ValueError(f"files: expected a list of motion files to train on, got {specs!r}")
    cat = catalogue.load()
    motions, subjects = [], []
    for spec in specs:
        if hasattr(spec, "joints"):
            motions.append(spec)
            subjects.append(spec.name)
            continue
        path = motion_path(spec, data)
        motions.append(mocap.load(path, **load_options(path, options)))
        entry = cat.entries.get(motions[-1].name)
        subjects.append(entry.subject if entry is not None and path.suffix.lower() == ".amc" else motions[-1].name)
    fps = max(float(m.fps) for m in motions)
    if mirror:
        motions, subjects = _with_mirrors(motions, subjects)
    out = _cut_cycles(motions, subjects, "files", fps=fps)
    if len(out.joints) < min_cycles:
        names = ", ".join(str(s.name) if hasattr(s, "joints") else str(s) for s in specs)
        why = "; ".join(skipped_messages(out.skipped))
        raise ValueError(
            f"{names}: {len(out.joints)} complete cycle(s) with every joint present, need at least "
            f"{min_cycles} to train" + (f" ({why})" if why else "")
        )
    return out


def _with_mirrors(motions, subjects):
    """Motions followed by their mirror images (`mocap.mirror`), re-expressed in their
    performance frame."""

    mirrored = [
        m._replace(joints=mocap.to_performance_frame(mocap.mirror(m.joints)), name=f"{m.name}~m") for m in motions
    ]
    return list(motions) + mirrored, list(subjects) + [f"{s}~m" for s in subjects]


def synthetic_cycles(seed: int = 0, n_subjects: int = 4, n_cycles: int = 4, trials_per_subject: int = 2) -> Cycles:
    """Cycles of synthetic walkers (`synthetic.walker`); subject ids "00", "01", …"""

    motions = synthetic.walker(
        seed=seed, n_subjects=n_subjects, n_cycles=n_cycles, trials_per_subject=trials_per_subject
    )
    return _cut_cycles(motions, [m.name.split("_")[1] for m in motions], "synthetic")


def action_cycles(
    action: str = "walk",
    data: str | Path | None = None,
    split: str | None = "train",
    straight: bool | None = None,
    synthetic_fallback: bool = False,
    min_cycles: int = 1,
    mirror: bool = False,
) -> Cycles:
    """All cycles of the catalogue's ``split`` trials of ``action`` (split None: every
    trial of the action; ``straight`` filters on the catalogue's flag).

    ``data``: the data folder (see `data_dir`).  With ``synthetic_fallback`` and no folder
    found, the synthetic walkers of `synthetic_cycles` stand in (``source`` says so).
    ``mirror``: add every trial's left-right mirror image (`mocap.mirror`, trial id
    "<id>~m", subject "<subject>~m") cut into its own cycles.
    """

    root = data_dir(data, required=not synthetic_fallback)
    if root is None:
        out = synthetic_cycles()
    else:
        cat = catalogue.load()
        motions = load_action(action, root, split, straight, catalogue=cat)
        subjects = [cat.entries[m.name].subject for m in motions]
        spans = [cat.entries[m.name].spans for m in motions]
        if mirror:
            motions, subjects = _with_mirrors(motions, subjects)
            spans = spans + spans
        out = _cut_cycles(motions, subjects, f"cmu:{root}", spans)
    if len(out.joints) < min_cycles:
        raise ValueError(f"action {action!r}: found {len(out.joints)} cycles, need at least {min_cycles}")
    return out


# ----------------------------------------------------------------------------- test sequences


class TestSequence(NamedTuple):
    """A ground-truth test sequence: joints (T,15,3) m in its own performance frame (the
    frame of its first posture, as every training cycle is in its own); a joint the
    file does not give is NaN.  resampled_from_fps: the file's own rate when the joints
    were resampled in time to ``fps`` (`at_rate`), else None."""

    joints: np.ndarray
    name: str
    trial: str
    frames: tuple  # [start, stop) in the trial, at the trial's own rate
    cycles: int
    fps: float
    source: str
    resampled_from_fps: float | None = None


def at_rate(seq: TestSequence, fps: float) -> TestSequence:
    """The test sequence at frame rate ``fps``: joints interpolated linearly in time
    (`mocap.resample`: frame k at time k/fps within the sequence's span; a missing
    joint stays missing, and a frame next to one where it is missing has it missing);
    ``resampled_from_fps`` says the rate it had.  The same sequence when already at ``fps``."""

    if abs(float(seq.fps) - float(fps)) < 1e-9:
        return seq
    joints = resample(seq.joints, float(seq.fps), float(fps)).astype(np.asarray(seq.joints).dtype)
    return seq._replace(joints=joints, fps=float(fps), resampled_from_fps=float(seq.resampled_from_fps or seq.fps))


def test_frames(motion, spec) -> tuple[int, int]:
    """[start, stop) frames in its trial's `Motion` of a catalogued test sequence
    (``spec``: a `catalogue.SequenceSpec`)."""

    cyc = cycles(motion)
    last = spec.first_cycle + spec.n_cycles
    if len(cyc) < last:
        raise ValueError(
            f"test sequence {spec.name}: {spec.trial} has {len(cyc)} complete cycles, "
            f"needs cycles {spec.first_cycle}..{last - 1}"
        )
    return cyc[spec.first_cycle][0], cyc[last - 1][1]


def named_test(name: str, action: str = "walk", cat: catalogue.Catalogue | None = None):
    """The catalogue's test sequence called ``name`` (any case): of ``action``'s split,
    else of another action's ("R1" of run).  -> `catalogue.SequenceSpec`, or None when
    no test sequence has that name.  cat: the catalogue (default `catalogue.load`)."""
    cat = catalogue.load() if cat is None else cat
    named = {k.lower(): (k, action) for k in cat.splits.get(action, catalogue.Split((), {})).test}
    for other, split in cat.splits.items():
        for k in split.test:
            named.setdefault(k.lower(), (k, other))
    key = name.lower()
    return cat.test_sequence(*named[key]) if key in named else None


def test_sequence(
    spec: str,
    data: str | Path | None = None,
    cycles: int | None = None,
    action: str = "walk",
    options: dict | None = None,
) -> TestSequence:
    """A test sequence by catalogue name ("S1", "S2"), trial id ("16_16") or file path
    (.amc, .bvh, .trc, .c3d).

    Named sequences take their cycles from the catalogue (``cycles`` may ask for fewer);
    a trial or file gives its first ``cycles`` complete cycles (default 4, or as many as
    it has: the OpenSim walk has one).  "synthetic" gives a held-out synthetic trial of a
    subject of the synthetic training set (the demo's fallback when no data folder is
    found).  options: `mocap.load`'s options for a file (skeleton, joint_map, units, up,
    markerset, static; None values are not given); a file's joints no marker or joint gives are NaN.
    """

    given = {k: v for k, v in (options or {}).items() if v is not None}
    if given and (spec.lower() == "synthetic" or not Path(spec).suffix):
        raise ValueError(
            f"{', '.join(k + '=' for k in given)}: apply to a motion file (.amc, .bvh, .trc, .c3d), "
            f"not to the test sequence {spec!r}"
        )
    if spec.lower() == "synthetic":
        # a third trial of the first synthetic training subject (training uses its first
        # two): held out, its subject in training, as S1 is
        m = synthetic.walker(seed=0, n_subjects=1, n_cycles=4 if cycles is None else cycles, trials_per_subject=3)[2]
        seg = mocap.cycles(m)
        n = len(seg) if cycles is None else min(cycles, len(seg))
        a, b = seg[0][0], seg[n - 1][1]
        return TestSequence(
            mocap.to_performance_frame(m.joints[a:b]), "synthetic", m.name, (a, b), n, m.fps, "synthetic"
        )
    cat = catalogue.load()
    seq = named_test(spec, action, cat)
    if seq is not None:
        if cycles is not None:
            if cycles < 1 or cycles > seq.n_cycles:
                raise ValueError(f"cycles: test sequence {seq.name} has {seq.n_cycles} cycles, asked for {cycles}")
            seq = seq._replace(n_cycles=cycles)
        m = mocap.load(trial_path(data_dir(data), seq.trial), fps=cat.fps)
        a, b = test_frames(m, seq)
        return TestSequence(
            mocap.to_performance_frame(m.joints[a:b]), seq.name, seq.trial, (a, b), seq.n_cycles, m.fps, m.source
        )
    if spec in cat.entries and cat.entries[spec].spans:
        return trial_sequences(spec, data, cycles)[0]  # its first straight part
    path = motion_path(spec, data)
    m = mocap.load(path, **given)
    seg = mocap.cycles(m)
    if not seg:
        raise ValueError(f"{path}: no complete walking cycle found")
    want = 4 if cycles is None else cycles
    n = min(want, len(seg))
    if cycles is not None and n < cycles:
        raise ValueError(f"cycles: {path} has {len(seg)} complete cycles, asked for {cycles}")
    a, b = seg[0][0], seg[n - 1][1]
    return TestSequence(mocap.to_performance_frame(m.joints[a:b]), m.name, m.name, (a, b), n, m.fps, m.source)


def trial_sequences(trial: str, data: str | Path | None = None, cycles: int | None = None) -> list:
    """A catalogued trial's test sequences: one per span of its catalogued ``spans``,
    each the first consecutive complete cycles inside the span (at most 4, or exactly
    ``cycles``); a trial without spans gives `test_sequence` of the trial.
    -> list of `TestSequence`, a span's named "<trial>:<start>-<stop>"."""

    cat = catalogue.load()
    if trial not in cat.entries:
        raise ValueError(f"trial {trial!r}: not in the catalogue {cat.source}")
    spans = cat.entries[trial].spans
    if not spans:
        return [test_sequence(trial, data, cycles)]
    want = 4 if cycles is None else int(cycles)
    m = mocap.load(trial_path(data_dir(data), trial), fps=cat.fps)
    seg = mocap.cycles(m)
    out = []
    for span in spans:
        inside = in_spans(seg, [span])
        run = inside[:1]
        for c in inside[1:]:  # consecutive cycles only: a gap is motion of another kind
            if c[0] != run[-1][1] or len(run) == want:
                break
            run.append(c)
        if not run or (cycles is not None and len(run) < want):
            raise ValueError(
                f"{trial} frames {span[0]}-{span[1]}: {len(run)} consecutive complete cycles, "
                f"need {want if cycles is not None else 1}"
            )
        a, b = run[0][0], run[-1][1]
        out.append(
            TestSequence(
                mocap.to_performance_frame(m.joints[a:b]), f"{trial}:{a}-{b}", trial, (a, b), len(run), m.fps, m.source
            )
        )
    return out
