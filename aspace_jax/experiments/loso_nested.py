"""Leave-one-subject-out with every fold's hyper-parameters chosen by an inner
leave-one-subject-out on that fold's training subjects alone.

Why.  A setting picked on the folds it is then scored on (the aSpace size, the person
estimate's noise, when to estimate the person at all) flatters the score it was picked
for; a new user's person was never among the folds.  So each subject s left out gets
its settings from the other subjects only:

- for each candidate (``[nested.candidates.NAME]``, override tables of the config's
  model, tracker, adapt and person sections) and each other subject t left out in turn
  (those of [data] subjects; the subjects that only train stay in training), an inner
  model trains on every subject but s and t and tracks t (its longest trial, the first
  ``nested.frames`` frames, ``nested.runs`` runs, ``nested.variant``, every view);
- the candidate with the lowest error averaged over the t's tracks s, in the outer
  run (`loso.run`), with the config's own variants and runs.

The choice is made per joint set: what a setting does depends on what is observed (the
person's offset is identifiable from all joints and not from three), and the rule
chosen is the data's, not the view's name.  Ties go to the earlier candidate, so the
shipped setting, listed first, stays unless another does better.

Nothing of s enters its choice: not its error, not its cycles.  One approximation: with
``model.pace = "median"`` the inner models take the outer fold's pace F (the median
cycle of every subject but s, t's cycles among them), so that the inner folds of one
outer fold share their compiled programs; without t the median moves by a frame or so.
With "longest" each inner fold takes its own longest cycle.  A candidate therefore may
not set the pace, nor what the folds and cells are built from (`config.NESTED_FIXED`).
Two candidates that track a joint set alike (e.g. ones differing only in the person
estimate, for a joint set that does not estimate it) are tracked once.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from aspace_jax.experiments import common, config, loso


def inner_config(cfg: config.LosoConfig, nested: config.Nested) -> config.LosoConfig:
    """How an inner fold scores a candidate: nested.runs runs, no timing pass, no ceiling."""
    return dataclasses.replace(
        cfg,
        eval=dataclasses.replace(cfg.eval, runs=nested.runs, timing_pass=False),
        person=dataclasses.replace(cfg.person, ceiling=False),
    )


def cell_key(cfg: config.LosoConfig, joints: str) -> tuple:
    """What a cell of joint set ``joints`` tracks with under ``cfg`` (`loso.track`): the
    joint set, the model, the tracker, and either the person estimate or the online
    calibration.  Two configs with the same key track that joint set alike."""
    cfg = loso.cell_config(cfg, joints)
    est = loso.adapts(cfg, joints)
    p = cfg.person
    return (
        joints,
        dataclasses.astuple(cfg.model),
        dataclasses.astuple(cfg.tracker),
        (p.obs_std, p.prior_scale, p.shrinkage, p.prior_target, p.in_span, p.b_observed) if est else None,
        dataclasses.astuple(cfg.adapt) if not est and cfg.adapt.steps else None,
    )


def inner_sequence(trials, frames: int, data=None):
    """The sequence an inner fold tracks for a subject: the longest of its trials'
    sequences, cut to its first ``frames`` frames (0 = all)."""
    seqs = [seq for tid in trials for seq in loso.sequences(tid, data)]
    return common.first_frames(max(seqs, key=lambda s: len(s.joints)), frames)


def inner_errors(cfg: config.NestedLosoConfig, candidates: dict, fold_list, data, progress) -> dict:
    """Every candidate's error on every inner fold.  candidates: {name: config};
    fold_list: `loso.folds`.  -> {s: {t: {joint set: {name: mm}}}}, mm the inner error
    of t tracked by the model trained without s and t, averaged over the views."""
    scored = {name: inner_config(c, cfg.nested) for name, c in candidates.items()}
    keys = {(name, j): cell_key(c, j) for name, c in scored.items() for j in cfg.eval.joint_sets}
    subjects = [f[0] for f in fold_list]
    seqs = {s: inner_sequence(trials, cfg.nested.frames, data) for s, _, trials, _ in fold_list}
    n_inner = sum(t != s and t in owners for s, _, _, owners in fold_list for t in subjects)
    bar = progress(n_inner * len(set(keys.values())) * len(cfg.eval.views), f"{cfg.experiment.name} (inner folds)")
    out = {}
    for s, train, _, owners in fold_list:
        jax.clear_caches()  # as loso.run: nothing compiled for one outer fold's F serves the next
        F = loso.cycle_frames(cfg, train)
        out[s] = {}
        for t in subjects:
            if t == s or t not in owners:
                continue
            keep = [o != t for o in owners]
            itrain = [j for j, k in zip(train, keep) if k]
            iowners = [o for o, k in zip(owners, keep) if k]
            out[s][t] = inner_fold(cfg, scored, keys, itrain, iowners, F, seqs[t], bar)
    bar.close()
    return out


def inner_fold(cfg, scored: dict, keys: dict, train, owners, F, seq, bar) -> dict:
    """One inner fold: each distinct cell of the candidates tracked once on ``seq``.
    -> {joint set: {name: mm averaged over the views}}."""
    cache, done = {}, {}
    out = {j: {} for j in cfg.eval.joint_sets}
    for name, c in scored.items():
        for j in cfg.eval.joint_sets:
            if keys[(name, j)] not in done:
                cj = loso.cell_config(c, j)
                models = loso.fold_models(cj, train, owners, F=F, cache=cache)[0]
                errs = []
                for view in cfg.eval.views:
                    errs.append(loso.track(cj, models, seq, cfg.nested.variant, view, j)["mean_mm"])
                    bar.update()
                done[keys[(name, j)]] = float(np.mean(errs))
            out[j][name] = done[keys[(name, j)]]
    return out


def choose(inner: dict, names) -> tuple[dict, dict]:
    """Per subject left out and joint set, the candidate whose error averaged over that
    fold's inner folds is lowest (the earlier of ``names`` on a tie).  inner: `inner_errors`.
    -> ({s: {joint set: name}}, {s: {joint set: {name: mean mm}}})."""
    choice, means = {}, {}
    for s, per_t in inner.items():
        choice[s], means[s] = {}, {}
        sets = list(next(iter(per_t.values()))) if per_t else []
        for j in sets:
            m = {n: float(np.mean([per_t[t][j][n] for t in per_t])) for n in names}
            means[s][j] = m
            # a candidate whose inner runs gave no number (NaN) is never the best
            score = lambda n: (m[n] if np.isfinite(m[n]) else np.inf, list(names).index(n))  # noqa: E731
            choice[s][j] = min(names, key=score)
    return choice, means


def run(cfg: config.NestedLosoConfig, out_dir, progress, data=None) -> dict:
    """The inner folds, the choice, then the outer leave-one-subject-out with each fold's
    cells tracked by their chosen candidate.  -> `loso.run`'s results with "nested"."""
    fold_list, _ = loso.folds(cfg, data)
    if len(fold_list) < 2:
        raise ValueError(
            "key 'data.subjects': the nested selection scores a fold's candidates on the other subjects "
            f"left out in turn, so it needs two or more; got {[f[0] for f in fold_list]}"
        )
    names = list(cfg.nested.candidates)
    candidates = {n: config.candidate(cfg, n) for n in names}
    inner = inner_errors(cfg, candidates, fold_list, data, progress)
    choice, means = choose(inner, names)
    chosen = {s: {j: (n, candidates[n]) for j, n in per.items()} for s, per in choice.items()}
    results = loso.run(cfg, out_dir, progress, data, chosen=chosen)
    results["nested"] = {
        "candidates": {n: common.clean(cfg.nested.candidates[n]) for n in names},
        "choice": choice,
        "inner_mean_mm": means,
        "inner_mm": inner,
        "frames": cfg.nested.frames,
        "runs": cfg.nested.runs,
        "variant": cfg.nested.variant,
    }
    return results


def _overrides_text(tables) -> str:
    items = [f"{sec}.{k} = {v}" for sec, vals in tables.items() for k, v in vals.items()]
    return ", ".join(items) or "the config as it is"


def markdown(results: dict) -> str:
    """The outer errors (`loso.markdown`), then the candidates, each fold's choice and the
    inner errors it was made on."""
    nest = results["nested"]
    names = list(nest["candidates"])
    sets = list(dict.fromkeys(j for per in nest["choice"].values() for j in per))
    head = ["subject"] + [f"{j}: chosen" for j in sets] + [f"{j}: {n}" for j in sets for n in names]
    rows = []
    for s, per in nest["choice"].items():
        m = nest["inner_mean_mm"][s]
        rows.append([s] + [per[j] for j in sets] + [common.fmt(m[j][n]) for j in sets for n in names])
    return "\n".join(
        [
            loso.markdown(results),
            "",
            "Nested selection: each subject's cells tracked with the candidate whose mean error over the "
            f"inner folds of its training subjects was lowest, per joint set (inner folds: {nest['variant'].upper()}, "
            f"{nest['runs']} run(s), the first {nest['frames'] or 'all'} frames of each training subject's longest "
            "trial, every view; the mean inner errors in mm below). The settings line above is the config's "
            "own; each fold's cells track with its choice.",
            "Candidates: " + "; ".join(f"{n}: {_overrides_text(t)}" for n, t in nest["candidates"].items()) + ".",
            "",
            common.md_table(rows, head),
        ]
    )
