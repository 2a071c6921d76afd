"""Leave-one-subject-out tracking: how the tracker does on a person it has never seen.

For every subject with complete straight cycles of the action, the action model is
trained on all the *other* subjects' straight cycles, and each straight trial of the
subject left out (its complete cycles, at most 4; per straight span for a trial whose
catalogue entry has spans) is tracked in the cells of Table 6.3
(variants × views × joint sets, eval.runs runs each).  Per subject: the aSpace
reconstruction floor at b of its trials (eq. 6.1 after an aSpace round trip with the
trial's own limb lengths and root: what no tracker on that model can beat), the mean
error, the run std, the predictions per accepted particle and the bound hits; then the
mean over subjects — the number to improve, since a new user is a new subject.
"""

from __future__ import annotations

import dataclasses
import itertools
import warnings
from pathlib import Path

import jax
import numpy as np

from aspace_jax.core import aspace, body
from aspace_jax.datasets import catalogue
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.experiments import common, config
from aspace_jax.io.mocap import resample
from aspace_jax.prior import from_motions, population
from aspace_jax.tracker import person
from aspace_jax.tuning.calibration import AdaptConfig

#: a subject is left out in turn when it has at least this many complete straight cycles
#: (one cycle is too little of a person to score: subject 26's one straight cycle trains)
MIN_TEST_CYCLES = 2

#: the aSpace sizes whose reconstruction floor is reported per subject
FLOOR_BS = (5, 10, 15)


def folds(cfg: config.LosoConfig, data=None):
    """(subject, training cycles, the subject's trial ids — or motion files, for the
    people of [data] files —, the training cycles' subjects) for each subject left out."""

    cyc = datasets.action_cycles(cfg.data.action, data, split=None, straight=True, mirror=cfg.model.mirror)
    joints, subject_of, trial_of = list(cyc.joints), list(cyc.subject), list(cyc.trial)
    if cfg.data.files:
        extra, by_name = file_cycles(cfg, data, set(subject_of))
        joints += list(extra.joints)
        subject_of += list(extra.subject)
        trial_of += [by_name[t.split("~")[0]] for t in extra.trial]
    person = [sub.split("~")[0] for sub in subject_of]  # a mirror image is its subject's
    real = sorted({sub for sub in subject_of if "~" not in sub})
    count = {s: subject_of.count(s) for s in real}  # the subject's own cycles, not their mirror images
    subjects = list(cfg.data.subjects) or [s for s in real if count[s] >= MIN_TEST_CYCLES]
    out = []
    for s in subjects:
        if s not in real:
            raise ValueError(
                f"key 'data.subjects': subject {s!r} has no complete straight {cfg.data.action} cycle; "
                f"expected some of {real}"
            )
        train = [j for j, p in zip(joints, person) if p != s]
        if len(train) < 2:
            raise ValueError(f"leaving subject {s!r} out leaves {len(train)} training cycle(s); need 2")
        out.append(
            (s, train, sorted({t for t, sub in zip(trial_of, subject_of) if sub == s}), [p for p in person if p != s])
        )
    return out, cyc.source


def file_cycles(cfg: config.LosoConfig, data, catalogued=()):
    """The complete cycles of the [data] files (`datasets.motion_cycles`, with their
    mirror images under [model] mirror), resampled in time to the catalogue's rate (the
    catalogued cycles' own, which they do not carry) so that every cycle counts frames
    alike; each file is a person named by its motion (the file's name).  -> (Cycles, {person: the file as given}).

    ValueError naming the key for a file that cannot be read, a catalogued trial or a
    person named as a catalogued subject (``catalogued``: they are in the folds already),
    and two files that are one person by name (two people's walk.c3d); a warning for a
    file with fewer than MIN_TEST_CYCLES complete cycles (it trains, or with none is not
    used, but is never left out)."""

    cat = catalogue.load()
    root = datasets.data_dir(data, required=False)
    paths = [str(resolved(f, root)) for f in cfg.data.files]
    try:
        cyc = datasets.motion_cycles(paths, mirror=cfg.model.mirror, min_cycles=1)
    except (ValueError, FileNotFoundError, OSError) as e:
        raise ValueError(f"key 'data.files': {e}") from None
    names = cyc.read[: len(paths)]  # the motions in the files' order (their mirror images follow)
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(
            f"key 'data.files': {', '.join(twice)} named by more than one file; each file is a person named "
            "by its motion, so rename one"
        )
    known = sorted({s for s in cyc.subject if s.split("~")[0] in catalogued} | set(names) & set(cat.entries))
    if known:
        raise ValueError(
            f"key 'data.files': {', '.join(known)}: catalogued trials or subjects, in the folds already; "
            "give files of other people"
        )
    for name, spec in zip(names, cfg.data.files):
        n = list(cyc.subject).count(name)
        if n < MIN_TEST_CYCLES:
            use = "not used" if n == 0 else "it trains every fold but is never left out"
            warnings.warn(
                f"key 'data.files': {spec} has {n} complete cycle(s) with every joint, fewer than "
                f"{MIN_TEST_CYCLES}: {use}",
                stacklevel=2,
            )
    fps = float(cat.fps)
    if cyc.fps is not None and abs(float(cyc.fps) - fps) > 1e-9:
        cyc = cyc._replace(joints=[resample(j, float(cyc.fps), fps) for j in cyc.joints], fps=fps)
    return cyc, dict(zip(names, cfg.data.files))


def resolved(spec: str, root) -> Path:
    """A motion file of [data] files: a relative path under the data folder when it is
    there, else as given (relative to the working directory)."""
    p = Path(spec)
    if p.is_absolute() or root is None or not (Path(root) / p).exists():
        return p
    return Path(root) / p


def sequences(trial: str, data=None) -> list:
    """The test sequences of a trial left out: a catalogued trial's
    (`datasets.trial_sequences`), or a motion file's (`datasets.test_sequence`)."""

    if trial in catalogue.load().entries:
        return datasets.trial_sequences(trial, data)
    return [datasets.test_sequence(str(resolved(trial, datasets.data_dir(data, required=False))), data)]


def floors_mm(train, owners, joints, bs=FLOOR_BS) -> dict:
    """The reconstruction floors of one sequence (T,15,3) at each b of ``bs`` (mm): plain
    (an aSpace of the training postures) and offset-free (an aSpace of the training
    postures freed of their subjects' offsets, the sequence freed of its own mean
    offset: what a tracker that knew the person's offset could reach).  Over the frames
    that give every joint.  -> {"plain": {b: mm}, "offset_free": {b: mm}}."""

    joints = body.complete_frames(joints)
    psi_train = [np.asarray(body.directions(j)) for j in train]
    offs = population.subject_offsets(psi_train, owners)
    flat = np.concatenate(psi_train)
    free = np.concatenate([p - offs[o] for p, o in zip(psi_train, owners)])
    psi = np.asarray(body.directions(joints))
    lengths, root = body.limb_lengths(joints), joints[:, body.PELVIS]
    out = {"plain": {}, "offset_free": {}}
    for name, post, seq in (("plain", flat, psi), ("offset_free", free, psi - psi.mean(axis=0) + free.mean(axis=0))):
        space = aspace.fit(post, b=max(bs))
        for b in bs:
            out[name][int(b)] = float(np.mean(aspace.reconstruction_error_mm(space, seq, lengths, root, b=int(b))))
    return out


def cycle_frames(cfg: config.LosoConfig, train) -> int | None:
    """F of the fold's models: None (the longest training cycle) or the median length."""
    return None if cfg.model.pace == "longest" else int(np.median([len(j) for j in train]))


def floor_mm(model, joints) -> float:
    """Reconstruction floor of one sequence (T,15,3) at the model's b (mm), over the
    frames that give every joint."""

    joints = body.complete_frames(joints)
    psi = body.directions(joints)
    return float(
        np.mean(aspace.reconstruction_error_mm(model.space, psi, body.limb_lengths(joints), joints[:, body.PELVIS]))
    )


def adapts(cfg: config.LosoConfig, joints: str) -> bool:
    """Whether a cell of joint set ``joints`` estimates the person's offset: [person]
    estimate is on and the set observes at least min_points joints (fewer do not
    constrain a 36-D offset against the posture's own motion)."""

    return bool(cfg.person.estimate) and person.observes_enough(body.parse_joint_set(joints), cfg.person.min_points)


def cell_config(cfg: config.LosoConfig, joints: str) -> config.LosoConfig:
    """The config a cell of joint set ``joints`` tracks with: ``cfg``, with person.b_observed
    replaced by b_many where the set observes at least person.many_points joints (and
    many_points then 0, so that the result is its own fixed point)."""

    p = cfg.person
    if p.many_points and person.observes_enough(body.parse_joint_set(joints), p.many_points):
        return dataclasses.replace(cfg, person=dataclasses.replace(p, b_observed=p.b_many, many_points=0))
    return cfg


def track(cfg: config.LosoConfig, models: dict, seq, variant: str, view: str, joints: str) -> dict:
    """One cell on one trial (`common.track_cell`): with the offset-free model and the
    person's offset estimated online where `adapts`, else the plain model, with online
    subject calibration when [adapt] steps > 0; variant "pft-ceiling": the PFT with the
    person's true mean offset given (`person.oracle_offset`).  -> the cell's row."""

    if variant == "pft-ceiling":
        # at the b the cell tracks with: b_observed where the offset is estimated, else model.b
        free = models["free"] if adapts(cfg, joints) else models.get("free_plain_b", models["free"])
        model = person.with_offset(free, person.oracle_offset(free, np.asarray(seq.joints)))
        row = common.track_cell(cfg, model, seq, "pft", view, joints)[0]
        return dict(row, tracker=variant)
    if adapts(cfg, joints):
        return common.track_cell(cfg, models["free"], seq, variant, view, joints, person=common.person_config(cfg))[0]
    adapt = AdaptConfig(**dataclasses.asdict(cfg.adapt)) if cfg.adapt.steps else None
    return common.track_cell(cfg, models["plain"], seq, variant, view, joints, adapt=adapt)[0]


def fold_models(cfg: config.LosoConfig, train, owners, F: int | None = None, cache=None) -> tuple[dict, dict]:
    """The fold's models: "plain" (model.b, the training cycles as they are) and, with
    [person] estimate or ceiling, "free" (person.b_observed, offset-free postures and
    the person prior), with the ceiling also "free_plain_b" (the same at model.b).
    F: the frames of Ψ̄ (None: `cycle_frames` of the training cycles); cache: a dict
    kept between calls on the same training cycles, so that configs sharing a model
    train it once.  -> (models, info of the plain model)."""

    m = cfg.model
    F = cycle_frames(cfg, train) if F is None else int(F)
    kw = dict(d=m.d, max_disparity=common.sync_disparity(m.max_disparity), mu=m.mu, F=F)
    cache = {} if cache is None else cache
    prior = dict(person_shrinkage=float(cfg.person.shrinkage), person_target=cfg.person.prior_target)

    def learn(b: int, free: bool):
        key = (dataclasses.astuple(m), F, int(b), tuple(prior.values()) if free else None)
        if key not in cache:
            extra = dict(subjects=owners, **prior) if free else {}
            cache[key] = from_motions.learn_from_motions(train, b=b, **extra, **kw)
        return cache[key]

    plain, info = learn(m.b, False)
    models = {"plain": plain}
    if cfg.person.estimate or cfg.person.ceiling:
        models["free"] = learn(cfg.person.b_observed, True)[0]
        if cfg.person.ceiling and cfg.person.b_observed != m.b:
            models["free_plain_b"] = learn(m.b, True)[0]
    return models, info


def run(cfg: config.LosoConfig, out_dir, progress, data=None, chosen=None) -> dict:
    """Every fold, every cell.  chosen: {subject: {joint set: (name, config)}}, the
    config each cell of a fold tracks with (`loso_nested`'s choice; absent: ``cfg``).
    -> results with per-subject rows and the mean over subjects."""

    fold_list, source = folds(cfg, data)
    variants = list(cfg.tracker.variants) + (["pft-ceiling"] if cfg.person.ceiling else [])
    grid = list(itertools.product(cfg.eval.joint_sets, cfg.eval.views, variants))

    cat = catalogue.load()
    # a trial straight only in parts is one sequence per catalogued span
    n_seqs = sum(len(cat.entries[t].spans) or 1 if t in cat.entries else 1 for f in fold_list for t in f[2])
    bar = progress(n_seqs * len(grid), cfg.experiment.name)
    m = cfg.model
    subjects, rows = [], []
    for subject, train, trials, owners in fold_list:
        # every fold tracks other sequences, so nothing compiled for the last one is of use
        # again; freed, the compiled programs of many folds cannot exhaust the process's
        # memory mappings (each holds its own)
        jax.clear_caches()
        cache = {}  # the models of the configs the cells track with, each trained once
        models, info = fold_models(cfg, train, owners, cache=cache)
        seqs = [common.first_frames(seq, cfg.data.frames) for tid in trials for seq in sequences(tid, data)]
        subjects.append(fold_info(subject, train, owners, trials, info, models["plain"], seqs))
        for joints, view, variant in grid:
            name, c = (chosen or {}).get(subject, {}).get(joints, (None, cfg))
            c = cell_config(c, joints)
            cell_models = fold_models(c, train, owners, cache=cache)[0]
            per = []
            for seq in seqs:
                per.append(track(c, cell_models, seq, variant, view, joints))
                bar.update()
            rows.append(cell_row(subject, joints, view, variant, per, c) | ({"candidate": name} if chosen else {}))
    bar.close()
    return {
        "source": common.source_label(source),
        "subjects": subjects,
        "cells": rows,
        "summary": summarise(rows),
        "tracker": {"particles": cfg.tracker.particles, "b_filt": cfg.tracker.b_filt},
        "model": {"b": m.b, "mirror": m.mirror, "pace": m.pace},
        "adapt": dataclasses.asdict(cfg.adapt),
        "person": dataclasses.asdict(cfg.person),
        "runs": cfg.eval.runs,
    }


def fold_info(subject, train, owners, trials, info, model, seqs) -> dict:
    """A fold's row: its training cycles, F, the plain model's explained variance, the
    trials and their frames, the reconstruction floor at model.b and at `FLOOR_BS`."""
    floors = [floor_mm(model, np.asarray(s.joints)) for s in seqs]
    w = np.asarray([len(s.joints) for s in seqs], float)
    per_b = [floors_mm(train, owners, np.asarray(s.joints)) for s in seqs]
    return {
        "subject": subject,
        "train_cycles": int(info["n_cycles"]),
        "F": int(model.mean.shape[0]),
        "explained": float(model.space.explained),
        "trials": trials,
        "frames": [int(len(s.joints)) for s in seqs],
        "floor_mm": float(np.average(floors, weights=w)),
        "floors_mm": {
            k: {str(b): float(np.average([f[k][b] for f in per_b], weights=w)) for b in FLOOR_BS}
            for k in ("plain", "offset_free")
        },
    }


def cell_row(subject, joints, view, variant, per, cfg) -> dict:
    """One cell of a fold: the per-trial rows ``per`` averaged with their frames as weights."""
    w = np.asarray([r["frames"] for r in per], float)
    avg = lambda k: float(np.average([r[k] for r in per], weights=w))
    return {
        "subject": subject,
        "joints": joints,
        "view": view,
        "tracker": variant,
        "mean_mm": avg("mean_mm"),
        "std_mm": avg("std_mm"),
        "max_mm": max(r["max_mm"] for r in per),
        "draws_per_accept": avg("draws_per_accept"),
        "bound_hits": avg("bound_hits"),
        "per_trial_mm": {r["sequence"]: r["mean_mm"] for r in per},
        "person": variant != "pft-ceiling" and adapts(cfg, joints),
        # the aSpace's dimensions the cell tracked in (the ceiling's too: `track`)
        "b": int(cfg.person.b_observed if adapts(cfg, joints) else cfg.model.b),
    }


def summarise(rows) -> list:
    """Per cell and variant: the mean over subjects, the worst subject, the worst run std."""
    out = []
    keys = list(dict.fromkeys((r["joints"], r["view"], r["tracker"]) for r in rows))
    for joints, view, variant in keys:
        sel = [r for r in rows if (r["joints"], r["view"], r["tracker"]) == (joints, view, variant)]
        worst = max(sel, key=lambda r: r["mean_mm"])
        out.append(
            {
                "joints": joints,
                "view": view,
                "tracker": variant,
                "mean_mm": float(np.mean([r["mean_mm"] for r in sel])),
                "worst_mm": worst["mean_mm"],
                "worst_subject": worst["subject"],
                "max_std_mm": max(r["std_mm"] for r in sel),
            }
        )
    return out


def markdown(results: dict) -> str:
    """Per-subject errors and the mean over subjects, mm."""
    floor_rows = floors_table(results)
    return "\n".join(
        [
            f"Leave-one-subject-out tracking error (eq. 6.1, mm, mean ± run std), {results['runs']} runs per cell, "
            f"N = {results['tracker']['particles']}; floor = the aSpace reconstruction floor of the subject's trials.",
            settings_line(results),
            "",
            common.md_table(*errors_table(results)),
            "",
        ]
        + (
            [
                "Reconstruction floors (mm) at b = "
                + ", ".join(str(b) for b in FLOOR_BS)
                + ": plain aSpace, and offset-free "
                "(training postures and the sequence freed of their people's mean offsets).",
                "",
                common.md_table(
                    floor_rows, ["subject"] + [f"{k} b={b}" for k in ("plain", "offset-free") for b in FLOOR_BS]
                ),
                "",
            ]
            if floor_rows
            else []
        )
        + [
            "PFT predictions per accepted particle (bound hits): "
            + "; ".join(
                f"{r['subject']} {r['joints']}/{r['view']} {r['draws_per_accept']:.2f} ({100 * r['bound_hits']:.1f} %)"
                for r in results["cells"]
                if r["tracker"] == "pft"
            )
            + ".",
        ]
    )


def errors_table(results: dict) -> tuple:
    """Per subject its floor and each cell's error (mean ± run std), then the mean over
    subjects.  -> (rows, header)."""
    rows = results["cells"]
    variants = list(dict.fromkeys(r["tracker"] for r in rows))
    cells = list(dict.fromkeys((r["joints"], r["view"]) for r in rows))
    by = {(r["subject"], r["joints"], r["view"], r["tracker"]): r for r in rows}
    head = ["subject", "floor"] + [f"{j}/{v} {t.upper()}" for j, v in cells for t in variants]
    body = []
    for s in results["subjects"]:
        line = [s["subject"], common.fmt(s["floor_mm"])]
        for j, v in cells:
            for t in variants:
                r = by.get((s["subject"], j, v, t))
                line.append("–" if r is None else f"{common.fmt(r['mean_mm'])} ± {common.fmt(r['std_mm'])}")
        body.append(line)
    summ = {(r["joints"], r["view"], r["tracker"]): r for r in results["summary"]}
    mean_line = ["mean", common.fmt(float(np.mean([s["floor_mm"] for s in results["subjects"]])))]
    for j, v in cells:
        for t in variants:
            r = summ.get((j, v, t))
            mean_line.append("–" if r is None else common.fmt(r["mean_mm"]))
    body.append(mean_line)
    return body, head


def floors_table(results: dict) -> list:
    """Per subject the plain and offset-free reconstruction floors at each b of
    `FLOOR_BS`, then their mean ([] for results without them)."""
    floor_rows = [
        [s["subject"]] + [common.fmt(s["floors_mm"][k][str(b)]) for k in ("plain", "offset_free") for b in FLOOR_BS]
        for s in results["subjects"]
        if "floors_mm" in s
    ]
    if floor_rows:
        floor_rows.append(
            ["mean"]
            + [
                common.fmt(float(np.mean([s["floors_mm"][k][str(b)] for s in results["subjects"]])))
                for k in ("plain", "offset_free")
                for b in FLOOR_BS
            ]
        )
    return floor_rows


def settings_line(results: dict) -> str:
    """The folds, the model, the online calibration and the person estimate, one line."""
    pers = results.get("person") or {}
    person_line = (
        "the person's offset estimated online (obs_std "
        f"{pers.get('obs_std')} m, prior scale "
        f"{pers.get('prior_scale')}, shrinkage {pers.get('shrinkage')}"
        + (f" towards the {pers['prior_target']} target" if pers.get("prior_target", "identity") != "identity" else "")
        + ") in cells observing at least "
        f"{pers.get('min_points')} joints, with the offset-free model at b = {pers.get('b_observed')}"
        + (f" ({pers.get('b_many')} with at least {pers.get('many_points')} joints)" if pers.get("many_points") else "")
        if pers.get("estimate")
        else "the person's offset not estimated"
    )
    folds_ = "; ".join(
        f"{s['subject']}: trained on {s['train_cycles']} cycles, tracked {', '.join(s['trials'])}"
        for s in results["subjects"]
    )
    adapt = results["adapt"]
    return (
        f"Folds: {folds_}.\n"
        f"Model: b = {results['model']['b']}, "
        f"mirrored training cycles: {'yes' if results['model']['mirror'] else 'no'}; "
        f"online subject calibration: "
        + (
            f"{adapt['steps']} Adam steps every {adapt['chunk']} frames, prior std {adapt['prior_std']}"
            + (", symmetric" if adapt.get("symmetric") else "")
            if adapt["steps"]
            else "off"
        )
        + f"; {person_line}"
        + ("; PFT-CEILING: the PFT given the person's true mean offset" if pers.get("ceiling") else "")
        + "."
    )
