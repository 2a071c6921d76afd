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

import numpy as np

from aspace_jax.experiments import common, config


def folds(cfg: config.LosoConfig, data=None):
    """(subject, training cycles, the subject's trial ids) for each subject left out."""
    from aspace_jax import datasets

    cyc = datasets.action_cycles(cfg.data.action, data, split=None, straight=True, mirror=cfg.model.mirror)
    person = [sub.split("~")[0] for sub in cyc.subject]  # a mirror image is its subject's
    real = sorted({sub for sub in cyc.subject if "~" not in sub})
    subjects = list(cfg.data.subjects) or real
    out = []
    for s in subjects:
        if s not in real:
            raise ValueError(f"key 'data.subjects': subject {s!r} has no complete straight {cfg.data.action} cycle; "
                             f"expected some of {real}")
        train = [j for j, p in zip(cyc.joints, person) if p != s]
        if len(train) < 2:
            raise ValueError(f"leaving subject {s!r} out leaves {len(train)} training cycle(s); need 2")
        out.append((s, train, sorted({t for t, sub in zip(cyc.trial, cyc.subject) if sub == s})))
    return out, cyc.source


def floor_mm(model, joints) -> float:
    """Reconstruction floor of one sequence (T,15,3) at the model's b (mm)."""
    from aspace_jax import aspace, body

    psi = body.directions(joints)
    return float(np.mean(aspace.reconstruction_error_mm(model.space, psi, body.limb_lengths(joints),
                                                        joints[:, body.PELVIS])))


def track(cfg: config.LosoConfig, model, seq, variant: str, view: str, joints: str) -> dict:
    """One cell on one trial (`common.track_cell`), with online subject calibration
    when [adapt] steps > 0.  -> the cell's row."""
    from aspace_jax.calibration import AdaptConfig

    adapt = AdaptConfig(**dataclasses.asdict(cfg.adapt)) if cfg.adapt.steps else None
    return common.track_cell(cfg, model, seq, variant, view, joints, adapt=adapt)[0]


def run(cfg: config.LosoConfig, out_dir, progress, data=None) -> dict:
    """Every fold, every cell.  -> results with per-subject rows and the mean over subjects."""
    from aspace_jax import action_model, datasets

    fold_list, source = folds(cfg, data)
    grid = list(itertools.product(cfg.eval.joint_sets, cfg.eval.views, cfg.tracker.variants))
    n_trials = sum(len(f[2]) for f in fold_list)
    bar = progress(n_trials * len(grid), cfg.experiment.name)
    m = cfg.model
    subjects, rows = [], []
    for subject, train, trials in fold_list:
        model, info = action_model.learn_from_motions(train, b=m.b, d=m.d, max_disparity=common.sync_disparity(
            m.max_disparity), mu=m.mu)
        seqs = [common.first_frames(seq, cfg.data.frames) for tid in trials
                for seq in datasets.trial_sequences(tid, data)]
        floors = [floor_mm(model, np.asarray(s.joints)) for s in seqs]
        subjects.append({"subject": subject, "train_cycles": int(info["n_cycles"]), "F": int(model.mean.shape[0]),
                         "explained": float(model.space.explained), "trials": trials,
                         "frames": [int(len(s.joints)) for s in seqs], "floor_mm": float(np.mean(floors))})
        for joints, view, variant in grid:
            per = []
            for seq in seqs:
                per.append(track(cfg, model, seq, variant, view, joints))
                bar.update()
            w = np.asarray([r["frames"] for r in per], float)
            avg = lambda k: float(np.average([r[k] for r in per], weights=w))
            rows.append({"subject": subject, "joints": joints, "view": view, "tracker": variant,
                         "mean_mm": avg("mean_mm"), "std_mm": avg("std_mm"), "max_mm": max(r["max_mm"] for r in per),
                         "acceptance": avg("acceptance"), "bound_hits": avg("bound_hits"),
                         "per_trial_mm": {r["sequence"]: r["mean_mm"] for r in per}})
    bar.close()
    return {"source": common.source_label(source), "subjects": subjects, "cells": rows,
            "summary": summarise(rows), "tracker": {"particles": cfg.tracker.particles, "b_filt": cfg.tracker.b_filt},
            "model": {"b": m.b, "mirror": m.mirror}, "adapt": dataclasses.asdict(cfg.adapt), "runs": cfg.eval.runs}


def summarise(rows) -> list:
    """Per cell and variant: the mean over subjects, the worst subject, the worst run std."""
    out = []
    keys = list(dict.fromkeys((r["joints"], r["view"], r["tracker"]) for r in rows))
    for joints, view, variant in keys:
        sel = [r for r in rows if (r["joints"], r["view"], r["tracker"]) == (joints, view, variant)]
        worst = max(sel, key=lambda r: r["mean_mm"])
        out.append({"joints": joints, "view": view, "tracker": variant,
                    "mean_mm": float(np.mean([r["mean_mm"] for r in sel])),
                    "worst_mm": worst["mean_mm"], "worst_subject": worst["subject"],
                    "max_std_mm": max(r["std_mm"] for r in sel)})
    return out


def markdown(results: dict) -> str:
    """Per-subject errors and the mean over subjects, mm."""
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
    acc = "; ".join(f"{r['subject']} {r['joints']}/{r['view']} {r['acceptance']:.2f} ({100 * r['bound_hits']:.1f} %)"
                    for r in rows if r["tracker"] == "pft")
    folds_ = "; ".join(f"{s['subject']}: trained on {s['train_cycles']} cycles, tracked {', '.join(s['trials'])}"
                       for s in results["subjects"])
    return "\n".join([
        f"Leave-one-subject-out tracking error (eq. 6.1, mm, mean ± run std), {results['runs']} runs per cell, "
        f"N = {results['tracker']['particles']}; floor = the aSpace reconstruction floor of the subject's trials.",
        f"Folds: {folds_}.",
        f"Model: b = {results['model']['b']}, mirrored training cycles: {'yes' if results['model']['mirror'] else 'no'}; "
        f"online subject calibration: " + (f"{results['adapt']['steps']} Adam steps every {results['adapt']['chunk']} "
                                           f"frames, prior std {results['adapt']['prior_std']}"
                                           + (", symmetric" if results['adapt'].get('symmetric') else "")
                                           if results['adapt']['steps'] else "off") + ".",
        "",
        common.md_table(body, head),
        "",
        f"PFT predictions per accepted particle (bound hits): {acc}.",
    ])
