"""Several actions in one aSpace, action recognition, speed tolerance and the "this is
not my action" flags.

1. **Models.** The walking model of the other experiments (its own aSpace, model.b) and
   a model of data.actions in one nested aSpace (`from_motions.learn_actions`: the
   walk's model.b directions, then model.b_other for each later action), every action
   trained on its catalogue training split.  The PFT of the model of several actions
   filters every direction (b_filt = b): its first directions are the first action's
   alone, so b_filt = 3 would leave the later actions' own directions unchecked.
2. **Walks and runs.** Each held-out walk with both models, each held-out run with the
   model of several actions, in every cell (views × joint sets × variants, eval.runs
   runs): the error (eq. 6.1) and the per-frame action accuracy (`recognition`) against
   the catalogue's label.
3. **A transition.** The two sequences of data.transition (a walk, then a run) joined
   where their postures are closest: the walk's frames up to its frame k and the run's
   from its frame j, (k, j) minimising the 36-D posture distance over the walk's last
   cycle and the run's first half, the run translated so the pelvis continues with the
   walk's last step.  The delay from k until every later frame is labelled with the
   run, in seconds.
4. **Pace.** The walking model on S1 replayed at data.paces (linear interpolation in
   time: 0.7 = slower) and on the slow walks before their stop, with one rate (1,) and
   with tracker.rates; the ratio to S1's own error at rate 1.  With data.synthetic,
   also a model of the synthetic walkers (`datasets.synthetic_cycles`) on the held-out
   synthetic walk, whose cycle is shorter than the mean performance's, and on the same
   walk replayed at the mean performance's pace, the ratio's base.
5. **Not my action.** The walking model on the held-out walks and on data.misfit
   (a jump, a run), PFT: the share of frames that `misfit.flags` marks in most runs.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import jax
import numpy as np

from aspace_jax.core import body
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.evaluation import misfit, recognition
from aspace_jax.evaluation.protocol import for_model, track_test_sequence
from aspace_jax.experiments import common, config
from aspace_jax.io import mocap
from aspace_jax.plots import actions as plots_actions
from aspace_jax.prior import from_motions


def _config(cfg, variant: str, d: int, rates=(1.0,)):
    c, params = common.tracker_setup(cfg, variant, d)
    return c.replace(rates=tuple(rates)), params


def _sequence(joints, name: str, fps: float = 120.0):

    joints = np.asarray(joints)
    return datasets.TestSequence(joints, name, name, (0, len(joints)), 0, fps, "cmu")


def _chunk(spec: str, data=None):
    """'trial' or 'trial:start:stop' -> that chunk in its performance frame."""

    trial, *rng = spec.split(":")
    m = mocap.load(datasets.trial_path(datasets.data_dir(data), trial))
    a, b = (int(rng[0]), int(rng[1])) if rng else (0, len(m.joints))
    if not 0 <= a < b <= len(m.joints):
        raise ValueError(f"sequence {spec!r}: frames {a}:{b} outside the trial's {len(m.joints)} frames")
    return _sequence(mocap.to_performance_frame(m.joints[a:b]), spec, m.fps)


def played_at(joints, pace: float):
    """A joint sequence (T,15,3) played ``pace`` times as fast (linear interpolation)."""
    joints = np.asarray(joints)
    T = joints.shape[0]
    t = np.arange(0.0, T - 1, float(pace))
    i0 = np.floor(t).astype(int)
    w = (t - i0)[:, None, None]
    return (1 - w) * joints[i0] + w * joints[np.minimum(i0 + 1, T - 1)]


def join(first, second, cycle: int, fps: float):
    """`first` then `second` joined at their closest postures (module docstring, 3).
    -> (joints (T,15,3), k: the index of the first frame taken from ``second``)."""

    a, b = np.asarray(first), np.asarray(second)
    pa, pb = np.asarray(body.directions(a)), np.asarray(body.directions(b))
    lo = max(0, len(a) - cycle)
    half = max(2, len(b) // 2)
    d2 = ((pa[lo:, None, :] - pb[None, :half, :]) ** 2).sum(-1)
    k, j = np.unravel_index(np.argmin(d2), d2.shape)
    k += lo
    step = a[k, body.PELVIS] - a[k - 1, body.PELVIS] if k > 0 else np.zeros(3)
    shift = a[k, body.PELVIS] + step - b[j, body.PELVIS]
    shift[1] = 0.0  # heights stay each one's own
    out = np.concatenate([a[: k + 1], b[j:] + shift], axis=0)
    return out, k + 1


def synthetic_pace(b: int, d: int, kw: dict) -> list:
    """The synthetic fast walker and its base (module docstring, 4): [(name, sequence,
    model, base name)] for the walk replayed at the model's pace and at its own."""

    cyc = datasets.synthetic_cycles()
    model, _ = from_motions.learn_from_motions(list(cyc.joints), b=b, d=d, **kw)
    seq = datasets.test_sequence("synthetic", None)
    pace = len(seq.joints) / seq.cycles / int(model.mean.shape[0])  # < 1: slowed to the mean cycle
    normal = _sequence(played_at(seq.joints, pace), "synthetic at 1.0", seq.fps)
    return [
        ("synthetic at 1.0", normal, model, "synthetic at 1.0"),
        (f"synthetic at {1 / pace:.2f}", seq, model, "synthetic at 1.0"),
    ]


def _track(cfg, model, seq, variant, view, joints, rates=(1.0,)):

    c, params = _config(cfg, variant, int(model.d), rates)
    return track_test_sequence(
        model,
        seq,
        view,
        joints,
        for_model(c, model),
        params,
        seed=cfg.experiment.seed,
        runs=int(cfg.eval.runs),
        timing_pass=False,
    )


def run(cfg: config.ActionsConfig, out_dir, progress, data=None) -> dict:
    """The five parts of the module docstring.  -> results: the models, the walks and
    runs, the transition, pace and the flags."""

    m = cfg.model
    kw = dict(max_disparity=common.sync_disparity(m.max_disparity), mu=m.mu)
    cycles = {a: datasets.action_cycles(a, data, split="train", min_cycles=2) for a in cfg.data.actions}
    first = cfg.data.actions[0]
    walk, _ = from_motions.learn_from_motions(list(cycles[first].joints), b=m.b, d=m.d, **kw)
    multi, infos = from_motions.learn_actions(
        {a: list(c.joints) for a, c in cycles.items()}, b=[m.b] + [m.b_other] * (len(cycles) - 1), d=m.d, **kw
    )
    names = multi.action_names
    cells = list(itertools.product(cfg.eval.views, cfg.eval.joint_sets, cfg.tracker.variants))
    tests = {n: datasets.test_sequence(n, data) for n in (*cfg.data.walks, *cfg.data.runs)}
    label = {n: first for n in cfg.data.walks} | {n: "run" if "run" in names else names[-1] for n in cfg.data.runs}
    before, after = (datasets.test_sequence(n, data) for n in cfg.data.transition)
    slow = [_chunk(s, data) for s in cfg.data.slow]
    other = [_chunk(s, data) for s in cfg.data.misfit]
    fps = float(tests[cfg.data.walks[0]].fps)
    bar = progress(n_steps(cfg, len(cells), len(slow), len(other)), cfg.experiment.name)
    actions_rows = recognition_rows(cfg, walk, multi, tests, label, cells, bar)
    transition, figures = transition_cells(cfg, multi, before, after, label, first, fps, out_dir, bar)
    pace_rows = pace_cells(cfg, walk, tests[cfg.data.walks[0]], slow, fps, kw, cells, bar)
    flag_rows = misfit_rows(cfg, walk, [tests[n] for n in cfg.data.walks] + other, int(multi.d), bar)
    bar.close()
    return {
        "source": common.source_label(cycles[first].source),
        "runs": cfg.eval.runs,
        "particles": cfg.tracker.particles,
        "rates": list(cfg.tracker.rates),
        "model": {
            "actions": list(names),
            "b": multi.b,
            "b_first": m.b,
            "b_other": m.b_other,
            "explained": infos["space_explained"],
            "F": {a: infos[a]["F"] for a in names},
            "cycles": {a: infos[a]["n_cycles"] for a in names},
        },
        "figures": figures,
        "actions": actions_rows,
        "transition": transition,
        "pace": pace_rows,
        "misfit": flag_rows,
    }


def n_steps(cfg: config.ActionsConfig, n_cells: int, n_slow: int, n_other: int) -> int:
    """The progress steps of `run`: one per tracked cell of each part (the pace part
    counts its two trackings of a cell as two)."""
    views_joints = len(cfg.eval.views) * len(cfg.eval.joint_sets)
    return (
        (len(cfg.data.walks) * 2 + len(cfg.data.runs)) * n_cells
        + views_joints
        + (1 + len(cfg.data.paces) + n_slow + 2 * bool(cfg.data.synthetic)) * n_cells * 2
        + (len(cfg.data.walks) + n_other) * views_joints
    )


def recognition_rows(cfg: config.ActionsConfig, walk, multi, tests: dict, label: dict, cells, bar) -> list:
    """Part 2: each held-out walk with both models and each held-out run with the model
    of several actions, in every cell.  -> rows: the errors (mm) and the accuracy
    against ``label`` (sequence -> action)."""
    names = multi.action_names
    rows = []
    for name, seq in tests.items():
        for view, js, variant in cells:
            row = {"sequence": name, "truth": label[name], "view": view, "joints": js, "tracker": variant}
            if name in cfg.data.walks:
                row["walk_mm"] = _track(cfg, walk, seq, variant, view, js).row["mean_mm"]
                bar.update()
            r = _track(cfg, multi, seq, variant, view, js)
            rec = recognition.recognise(r.result.outputs.action_posterior, names, label[name])
            row.update(multi_mm=r.row["mean_mm"], multi_std_mm=r.row["std_mm"], accuracy=rec.accuracy)
            rows.append(row)
            bar.update()
    return rows


def transition_cells(cfg: config.ActionsConfig, multi, before, after, label: dict, first: str, fps, out_dir, bar):
    """Part 3: ``before`` then ``after`` joined (`join`) and tracked with the model of
    several actions (PFT) in every view × joint set; the figure of the first cell.
    -> ({frame: where ``after`` begins, frames, cells: accuracy, mean_mm, delay_s}, the
    figure names)."""
    names = multi.action_names
    joined, k = join(before.joints, after.joints, int(multi.segments.length[0]), fps)
    trans_seq = _sequence(joined, f"{before.name}+{after.name}", fps)
    d = int(multi.d)
    truth = [label.get(before.name, first)] * (k - d) + [label.get(after.name, names[-1])] * (len(joined) - k)
    transition, figures = [], []
    for view, js in itertools.product(cfg.eval.views, cfg.eval.joint_sets):
        r = _track(cfg, multi, trans_seq, "pft", view, js)
        rec = recognition.recognise(r.result.outputs.action_posterior, names, truth)
        delay = recognition.switch_delay(rec.labels, names, truth[-1], k - d)
        transition.append(
            {
                "view": view,
                "joints": js,
                "accuracy": rec.accuracy,
                "mean_mm": r.row["mean_mm"],
                "delay_s": None if delay is None else delay / fps,
            }
        )
        if not figures:
            name = "actions_transition.png"
            plots_actions.action_posterior_figure(
                r.result.frames,
                rec.posterior,
                names,
                r.result.errors,
                Path(out_dir) / name,
                labels=rec.labels,
                title=f"{trans_seq.name}: {truth[0]} until frame {k - 1}, then {truth[-1]} (PFT, {view}/{js})",
            )
            figures.append(name)
        bar.update()
    return {"frame": int(k), "frames": int(len(joined)), "cells": transition}, figures


def pace_cells(cfg: config.ActionsConfig, walk, s1, slow: list, fps, kw: dict, cells, bar) -> list:
    """Part 4: the walking model on ``s1`` at its own pace and replayed at data.paces,
    on the ``slow`` walks and (data.synthetic) the synthetic walker, each cell with one
    rate and with tracker.rates.  -> rows with the errors (mm), the mean rate followed
    and the ratio to the base's error at one rate."""
    paced = (
        [("S1 at 1.0", s1, walk, "S1 at 1.0")]
        + [
            (f"S1 at {p:g}", _sequence(played_at(s1.joints, p), f"S1 at {p:g}", fps), walk, "S1 at 1.0")
            for p in cfg.data.paces
        ]
        + [(s.name, s, walk, "S1 at 1.0") for s in slow]
    )
    if cfg.data.synthetic:
        paced += synthetic_pace(cfg.model.b, cfg.model.d, kw)
    rows = []
    for name, seq, mdl, base_name in paced:
        for view, js, variant in cells:
            one = _track(cfg, mdl, seq, variant, view, js)
            many = _track(cfg, mdl, seq, variant, view, js, cfg.tracker.rates)
            rows.append(
                {
                    "sequence": name,
                    "base": base_name,
                    "view": view,
                    "joints": js,
                    "tracker": variant,
                    "one_rate_mm": one.row["mean_mm"],
                    "rates_mm": many.row["mean_mm"],
                    "rates_std_mm": many.row["std_mm"],
                    "mean_rate": float(np.mean(many.result.outputs.rate)),
                }
            )
            bar.update(2)
    base = {(r["sequence"], r["view"], r["joints"], r["tracker"]): r["one_rate_mm"] for r in rows}
    for r in rows:
        r["ratio"] = r["rates_mm"] / base[(r["base"], r["view"], r["joints"], r["tracker"])]
    return rows


def misfit_rows(cfg: config.ActionsConfig, walk, seqs: list, d: int, bar) -> list:
    """Part 5: the walking model on ``seqs`` (PFT, every view × joint set) and the share
    of frames `misfit.check` flags, its config of d = ``d``.  -> rows."""
    rows = []
    for seq in seqs:
        for view, js in itertools.product(cfg.eval.views, cfg.eval.joint_sets):
            r = _track(cfg, walk, seq, "pft", view, js)
            c, params = _config(cfg, "pft", d)
            fit = misfit.check(
                jax.random.PRNGKey(cfg.experiment.seed),
                walk,
                r.result,
                seq.fps,
                view,
                body.parse_joint_set(js),
                c,
                params,
            )
            rows.append(
                {
                    "sequence": seq.name,
                    "view": view,
                    "joints": js,
                    "mean_mm": r.row["mean_mm"],
                    "flagged": fit["misfit_frames"],
                    "reference_mm": fit["misfit_reference_mm"],
                }
            )
            bar.update()
    return rows


def markdown(results: dict) -> str:
    """The four tables: walks and runs, the transition, pace, the flags."""
    fmt = common.fmt
    mdl = results["model"]
    tr = results["transition"]
    trows = [
        [
            f"{c['view']}/{c['joints']}",
            fmt(c["mean_mm"]),
            f"{100 * c['accuracy']:.1f} %",
            "never" if c["delay_s"] is None else f"{c['delay_s']:.2f} s",
        ]
        for c in tr["cells"]
    ]
    prow = [
        [
            r["sequence"],
            f"{r['view']}/{r['joints']}",
            r["tracker"].upper(),
            fmt(r["one_rate_mm"]),
            f"{fmt(r['rates_mm'])} ± {fmt(r['rates_std_mm'])}",
            fmt(r["mean_rate"]),
            fmt(r["ratio"]),
        ]
        for r in results["pace"]
    ]
    frow = [
        [
            r["sequence"],
            f"{r['view']}/{r['joints']}",
            fmt(r["mean_mm"]),
            fmt(r["reference_mm"]),
            f"{100 * r['flagged']:.1f} %",
        ]
        for r in results["misfit"]
    ]
    return "\n".join(
        [
            f"Model of {', '.join(mdl['actions'])} in one nested aSpace: b = {mdl['b']} ({mdl['b_first']} of the "
            f"{mdl['actions'][0]}'s own PCA + {mdl['b_other']} per later action), "
            f"{100 * mdl['explained']:.1f} % of the union's variance; "
            + ", ".join(f"{a}: {mdl['cycles'][a]} cycles, F = {mdl['F'][a]}" for a in mdl["actions"])
            + f".  N = {results['particles']}, {results['runs']} runs per cell; errors in mm "
            f"(eq. 6.1), mean ± run std; "
            "accuracy = share of frames whose most probable action (mean over runs) is the catalogue's.",
            "",
            common.md_table(*actions_table(results)),
            "",
            f"Walk → run transition: {tr['frames']} frames, the run from frame {tr['frame']} (PFT; delay = from the "
            "switch until every later frame is labelled run).",
            "",
            common.md_table(trows, ["cell", "mean mm", "accuracy", "delay"]),
            "",
            *[f"![action posterior across the walk → run transition]({f})" for f in results.get("figures", [])],
            "",
            f"Pace: the walking model with one rate (1) and with rates {results['rates']}; ratio = error with rates / "
            "the error of the same person at the mean pace with one rate (S1 at its own pace; for the synthetic "
            "walker, a model of the synthetic walkers and the same walk replayed at the mean performance's pace).",
            "",
            common.md_table(prow, ["sequence", "cell", "tracker", "one rate", "rates", "mean rate", "ratio"]),
            "",
            "Not my action: the walking model, PFT; reference = the fit distance on the model's own mean performance "
            "in that cell, with the mean of the distances (`misfit.reference`); flagged = share of frames flagged in "
            "at least half of the runs.",
            "",
            common.md_table(frow, ["sequence", "cell", "mean mm", "reference mm", "flagged"]),
        ]
    )


def actions_table(results: dict) -> tuple:
    """The walks-and-runs table: per sequence and cell the walking model's and the model
    of several actions' errors per variant and the PFT's accuracy.  -> (rows, header)."""
    fmt = common.fmt
    acts = results["actions"]
    variants = list(dict.fromkeys(r["tracker"] for r in acts))
    head = (
        ["sequence", "cell"]
        + [f"{v.upper()} walk model" for v in variants]
        + [f"{v.upper()} {'+'.join(results['model']['actions'])}" for v in variants]
        + ["accuracy PFT"]
    )
    by = {(r["sequence"], r["view"], r["joints"], r["tracker"]): r for r in acts}
    rows = []
    for s, v, j in dict.fromkeys((r["sequence"], r["view"], r["joints"]) for r in acts):
        line = [s, f"{v}/{j}"]
        line += [fmt(by[(s, v, j, t)].get("walk_mm")) if "walk_mm" in by[(s, v, j, t)] else "–" for t in variants]
        line += [f"{fmt(by[(s, v, j, t)]['multi_mm'])} ± {fmt(by[(s, v, j, t)]['multi_std_mm'])}" for t in variants]
        acc = by.get((s, v, j, "pft"), by[(s, v, j, variants[0])])["accuracy"]
        line.append(f"{100 * acc:.1f} %")
        rows.append(line)
    return rows, head
