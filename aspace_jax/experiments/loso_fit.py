"""Leave-one-subject-out with tracker parameters learnt on each fold's training subjects.

What it answers: does ``aspace-jax fit-params`` help a person it has never seen?  The
fit lowers the 2D reprojection error of its training windows; that need not lower the
3D error of somebody else.  So, for every subject s left out (`loso.folds`):

- ``holdout.subjects`` of the training subjects are held out of the fit: those that
  follow s in the sorted list of the catalogue's subjects, cyclically, among those with
  two cycles or more, so each judges about as many folds and none is chosen by its
  own numbers;
- an inner model trains on the cycles of every subject but s and the held-out ones (at
  the outer fold's pace F) and the parameters ``learn.params`` are fitted from the
  config's own (``[tracker]``) with optax Adam on windows of the remaining subjects'
  trials (`fit.make_train_sequences`, `fit.fit_tracker_params`), PFT at
  ``learn.particles`` particles;
- the learnt and the config's parameters track each held-out subject (the first
  ``holdout.frames`` frames of its longest trial, ``holdout.runs`` runs, every view and
  joint set, PFT, with the inner model and the cells' own settings: `loso.track`); the
  learnt ones are kept only if their mean error there is lower.  This is the rule of
  ``fit-params --holdout`` ("output"); the same rule applied to each joint set's cells
  alone gives "per_joint_set";
- s is then tracked by the fold's model (every training subject) with the config's
  parameters, the learnt ones and both kept ones, in every cell of
  ``tracker.variants`` x views x joint sets, ``eval.runs`` runs, exactly as `loso.run`
  tracks it.

Nothing of s enters its fit or its choice.
"""

from __future__ import annotations

import dataclasses
import itertools

import jax
import numpy as np

from aspace_jax.datasets import catalogue
from aspace_jax.experiments import common, config, loso, loso_nested
from aspace_jax.tracker import TrackerParams
from aspace_jax.tuning import fit as learn

#: the parameter sets every outer cell is tracked with: "output" is whichever the holdout
#: kept over all its cells, "per_joint_set" whichever it kept for the cell's joint set
PARAM_SETS = ("defaults", "learnt", "output", "per_joint_set")
#: the sets chosen by the holdout, each scored against the defaults
CHOSEN = ("output", "per_joint_set")


def holdouts(subject: str, order, owners, k: int, copies: int = 1) -> list[str]:
    """Up to ``k`` training subjects held out of fold ``subject``'s fit: those after it in
    the sorted ``order`` (cyclically) with at least `loso.MIN_TEST_CYCLES` cycles among
    ``owners`` (the fold's training cycles' subjects, ``copies`` entries per cycle: 2 when
    each cycle comes with its mirror image).  Fewer when fewer qualify.  ValueError when
    the fold would keep no subject to fit on."""

    order = sorted(order)
    start = order.index(subject) if subject in order else -1
    cyclic = order[start + 1 :] + order[: max(start, 0)]
    need = loso.MIN_TEST_CYCLES * int(copies)
    out = [t for t in cyclic if t != subject and owners.count(t) >= need][: int(k)]
    if not set(owners) - set(out):
        raise ValueError(
            f"holdout.subjects: fold {subject} has {len(set(owners))} training subject(s); holding out "
            f"{len(out)} leaves none to fit on"
        )
    return out


def subject_trials(action: str) -> dict:
    """{subject: its straight trials of ``action`` in the catalogue, sorted}."""
    cat = catalogue.load()
    out = {}
    for t in cat.trials(action, None, straight=True):
        out.setdefault(cat.entries[t].subject, []).append(t)
    return out


def with_params(cfg: config.LosoFitConfig, params: TrackerParams) -> config.LosoFitConfig:
    """``cfg`` tracking with ``params`` in place of its [tracker] α, γ, k and noise scale."""
    p = {f: float(getattr(params, f)) for f in TrackerParams._fields}
    return dataclasses.replace(cfg, tracker=dataclasses.replace(cfg.tracker, params_file="", **p))


def defaults(cfg: config.LosoFitConfig) -> TrackerParams:
    """The config's own tracker parameters (its [tracker] values or params_file)."""
    return common.tracker_setup(cfg, "pft", int(cfg.model.d))[1]


def fit_fold(cfg: config.LosoFitConfig, model, motions, seed: int):
    """The parameters ``learn.params`` fitted from `defaults` on windows of ``motions``
    ((T, 15, 3) each) with ``model``.  -> (TrackerParams, objective history (steps+1,))."""
    L, e = cfg.learn, cfg.eval
    seqs = learn.make_train_sequences(model, motions, L.train_frames, e.views, e.joint_sets, L.windows)
    params, hist = common.fit_learnt(cfg, model, seqs, defaults(cfg), seed)
    return params, [float(v) for v in hist["objective"]]


def judge(cfg: config.LosoFitConfig, candidates: dict, train, owners, F: int, seqs: dict, bar, cache=None) -> tuple:
    """Mean PFT error (mm, over the held-out subjects, views and joint sets) of each of
    ``candidates`` ({name: config}) on ``seqs`` ({held-out subject: sequence}), tracked
    with the models of ``train`` / ``owners`` at pace F.  -> ({name: mm}, {joint set:
    {name: mm}}, the latter over the held-out subjects and views of that joint set)."""
    cache, out, by_joints = ({} if cache is None else cache), {}, {j: {} for j in cfg.eval.joint_sets}
    for name, c in candidates.items():
        c = dataclasses.replace(c, eval=dataclasses.replace(c.eval, runs=cfg.holdout.runs, timing_pass=False))
        errs = []
        for j in cfg.eval.joint_sets:
            cj = loso.cell_config(c, j)
            models = loso.fold_models(cj, train, owners, F=F, cache=cache)[0]
            per = []
            for seq, view in itertools.product(seqs.values(), cfg.eval.views):
                per.append(loso.track(cj, models, seq, "pft", view, j)["mean_mm"])
                bar.update()
            by_joints[j][name] = float(np.mean(per))
            errs += per
        out[name] = float(np.mean(errs))
    return out, by_joints


def better(judged: dict) -> str:
    """ "learnt" where its holdout error ({"defaults": mm, "learnt": mm}) is strictly the
    lower, else "defaults" (a tie, or a NaN, keeps the defaults)."""
    return "learnt" if judged["learnt"] < judged["defaults"] else "defaults"


def run(cfg: config.LosoFitConfig, out_dir, progress, data=None) -> dict:
    """Every fold: the fit, the holdout's choice, the outer cells with each parameter set.
    -> {"folds": per fold its held-out subjects, learnt values, objective history, holdout
    errors and choice; "cells": `loso.cell_row` rows with "params"; "summary": `summarise`;
    the defaults, [learn], [holdout], tracker settings and runs}."""

    fold_list, source = loso.folds(cfg, data)
    trials_of = subject_trials(cfg.data.action)
    grid = list(itertools.product(cfg.eval.joint_sets, cfg.eval.views, cfg.tracker.variants))
    copies = 2 if cfg.model.mirror else 1
    held_of = {s: holdouts(s, trials_of, owners, cfg.holdout.subjects, copies) for s, _, _, owners in fold_list}
    per_held = 2 * len(cfg.eval.views) * len(cfg.eval.joint_sets)
    outer = {
        s: [common.first_frames(q, cfg.data.frames) for t in trials for q in loso.sequences(t, data)]
        for s, _, trials, _ in fold_list
    }
    bar = progress(
        sum(1 + per_held * len(held_of[s]) + 2 * len(grid) * len(q) for s, q in outer.items()), cfg.experiment.name
    )
    folds, rows = [], []
    base = defaults(cfg)
    for i, (subject, train, _, owners) in enumerate(fold_list):
        jax.clear_caches()  # as loso.run: nothing compiled for one fold's F serves the next
        F = loso.cycle_frames(cfg, train)
        held = held_of[subject]
        keep = [o not in held for o in owners]
        itrain = [c for c, kk in zip(train, keep) if kk]
        iowners = [o for o, kk in zip(owners, keep) if kk]
        cache = {}  # the inner models, trained once for the fit and the judge
        inner = loso.fold_models(cfg, itrain, iowners, F=F, cache=cache)[0]["plain"]
        fit_subjects = sorted(set(iowners) & set(trials_of))
        motions = [
            np.asarray(q.joints) for t in fit_subjects for tid in trials_of[t] for q in loso.sequences(tid, data)
        ]
        learnt, objective = fit_fold(cfg, inner, motions, cfg.experiment.seed + i)
        bar.update()
        seqs = {t: loso_nested.inner_sequence(trials_of[t], cfg.holdout.frames, data) for t in held}
        candidates = {"defaults": cfg, "learnt": with_params(cfg, learnt)}
        judged, by_joints = judge(cfg, candidates, itrain, iowners, F, seqs, bar, cache)
        selected = {"output": better(judged), "per_joint_set": {j: better(m) for j, m in by_joints.items()}}
        folds.append(
            {
                "subject": subject,
                "holdouts": held,
                "fit_subjects": fit_subjects,
                "learnt": {f: float(getattr(learnt, f)) for f in TrackerParams._fields},
                "objective": objective,
                "holdout_mm": judged,
                "holdout_by_joints_mm": by_joints,
                "selected": selected["output"],
                "selected_by_joints": selected["per_joint_set"],
            }
        )
        rows += outer_cells(cfg, candidates, selected, subject, train, owners, outer[subject], grid, bar)
    bar.close()
    return {
        "source": common.source_label(source),
        "defaults": {f: float(getattr(base, f)) for f in TrackerParams._fields},
        "learn": dataclasses.asdict(cfg.learn),
        "holdout": dataclasses.asdict(cfg.holdout),
        "folds": folds,
        "cells": rows,
        "summary": summarise(rows),
        "tracker": {"particles": cfg.tracker.particles, "variants": list(cfg.tracker.variants)},
        "runs": cfg.eval.runs,
    }


def outer_cells(cfg, candidates: dict, selected: dict, subject, train, owners, seqs, grid, bar) -> list:
    """The fold's cells tracked with each of ``candidates`` ({"defaults", "learnt"}: config),
    and the kept ones copied: as "output" the set ``selected["output"]`` names, as
    "per_joint_set" the set ``selected["per_joint_set"][joints]`` names for the cell's
    joint set (`loso.cell_row` rows with a "params" key)."""
    cache, rows = {}, []
    for name, c in candidates.items():
        for joints, view, variant in grid:
            cj = loso.cell_config(c, joints)
            models = loso.fold_models(cj, train, owners, cache=cache)[0]
            per = []
            for seq in seqs:
                per.append(loso.track(cj, models, seq, variant, view, joints))
                bar.update()
            rows.append(loso.cell_row(subject, joints, view, variant, per, cj) | {"params": name})
    made = list(rows)
    rows += [dict(r, params="output") for r in made if r["params"] == selected["output"]]
    rows += [dict(r, params="per_joint_set") for r in made if r["params"] == selected["per_joint_set"][r["joints"]]]
    return rows


def summarise(rows) -> list:
    """Per cell, variant and parameter set: the mean over subjects (`loso.summarise`), and
    per cell the largest amount by which each chosen set (`CHOSEN`) is worse than the
    defaults on a subject."""
    out = []
    for name in PARAM_SETS:
        for r in loso.summarise([r for r in rows if r["params"] == name]):
            out.append(r | {"params": name})
    key = lambda r: (r["subject"], r["joints"], r["view"], r["tracker"])  # noqa: E731
    base = {key(r): r["mean_mm"] for r in rows if r["params"] == "defaults"}
    for r in out:
        if r["params"] in CHOSEN:
            worse = [
                q["mean_mm"] - base[key(q)]
                for q in rows
                if q["params"] == r["params"]
                and (q["joints"], q["view"], q["tracker"]) == (r["joints"], r["view"], r["tracker"])
            ]
            r["worst_gain_mm"] = float(max(worse))
    return out


def markdown(results: dict) -> str:
    """The folds' fits and choices, then the mean error per cell for each parameter set."""
    d = results["defaults"]
    L, H = results["learn"], results["holdout"]
    head = (
        f"Leave-one-subject-out tracking error (eq. 6.1, mm, mean over subjects), {results['runs']} runs per cell, "
        f"N = {results['tracker']['particles']}, with the config's parameters (defaults: "
        + ", ".join(f"{k} {v:.3g}" for k, v in d.items())
        + f"), with {', '.join(L['params'])} learnt on each fold's training subjects ({L['objective']} objective, "
        f"{L['steps']} Adam steps at {L['learning_rate']:g}, {L['windows']} windows of {L['train_frames']} frames, "
        f"N = {L['particles']}; {H['subjects']} training subjects held out of the fit), and with the output: the "
        f"learnt parameters where they tracked the held-out subjects better (PFT, {H['runs']} run(s), the first "
        f"{H['frames']} frames of each one's longest trial, every cell), else the defaults; per_joint_set: the "
        "same rule on each joint set's cells alone."
    )
    joint_sets = list(results["folds"][0]["holdout_by_joints_mm"]) if results["folds"] else []
    fold_rows = []
    for f in results["folds"]:
        row = [f["subject"], ", ".join(f["holdouts"])] + [common.fmt(f["learnt"][p], ".3g") for p in L["params"]]
        for m, kept in [(f["holdout_mm"], f["selected"])] + [
            (f["holdout_by_joints_mm"][j], f["selected_by_joints"][j]) for j in joint_sets
        ]:
            row += [common.fmt(m["defaults"]), common.fmt(m["learnt"]), kept]
        fold_rows.append(row)
    head_cols = [
        f"{w}: {c}" for w in ["all cells", *(f"{j} joints" for j in joint_sets)] for c in ("defaults", "learnt", "kept")
    ]
    fold_table = common.md_table(fold_rows, ["subject", "held out of the fit", *L["params"], *head_cols])
    cells = list(dict.fromkeys((r["joints"], r["view"], r["tracker"]) for r in results["summary"]))
    by = {(r["joints"], r["view"], r["tracker"], r["params"]): r for r in results["summary"]}
    cell_rows = []
    for j, v, t in cells:
        cell_rows.append(
            [f"{t.upper()} {j}/{v}"]
            + [common.fmt(by[(j, v, t, n)]["mean_mm"]) for n in PARAM_SETS]
            + [common.fmt(by[(j, v, t, n)]["worst_gain_mm"], "+.2f") for n in CHOSEN]
            + [common.fmt(max(by[(j, v, t, n)]["max_std_mm"] for n in PARAM_SETS))]
        )
    cell_table = common.md_table(
        cell_rows,
        ["cell", *PARAM_SETS, *(f"{n} − defaults, worst subject" for n in CHOSEN), "largest run std"],
    )
    return "\n\n".join([head, fold_table, cell_table])
