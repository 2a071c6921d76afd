"""Thesis-tuned vs gradient-learnt tracker parameters on held-out test sequences.

The learnt parameters are fitted inside the experiment (so it is self-contained and
reproducible from its config): `fit.fit_tracker_params` with optax Adam on 2D
observations of the catalogue's walking training trials (never the test sequences),
objective ``fit.objective`` moving only ``fit.params`` (default α and the noise
scale: with a 2D objective γ and k overfit, see `aspace_jax.cli.fit_params`).  Both
parameter sets then track every Table 6.3 cell of the config with the same N, runs and
key (`fit.compare_params`) and the same `TrackerConfig` per variant as every other
experiment (`common.tracker_setup`: [tracker] N, b_filt, max_rounds, resampling), with and
without the post-hoc gradient refinement of the estimates (`refine.run_refined`,
``fit.refine_steps`` Adam steps).  The fit itself tracks with PFT as configured in
[tracker], at ``fit.particles`` particles.
"""

from __future__ import annotations

import dataclasses
import itertools

from aspace_jax.experiments import common, config
from aspace_jax.plots import figures as plots
from aspace_jax.tracker import TrackerParams
from aspace_jax.tuning import fit as learn
from aspace_jax.tuning.refine import RefineConfig


def run(cfg: config.LearnConfig, out_dir, progress, data=None) -> dict:

    L, t, e = cfg.learn, cfg.tracker, cfg.eval
    model, msum = common.train_model(cfg, data)
    thesis = TrackerParams.defaults(alpha=t.alpha, gamma=t.gamma, k=t.k, noise_scale=t.noise_scale)
    seqs, trials = learn.load_train_sequences(
        model, data, cfg.data.action, L.train_frames, e.views, e.joint_sets, L.windows
    )
    configs = {v: common.tracker_setup(cfg, v, model.d)[0] for v in t.variants}
    seed = cfg.experiment.seed
    cells = list(itertools.product(t.variants, e.views, e.joint_sets))
    tests = common.test_sequences(cfg, data)
    bar = progress(1 + len(tests), cfg.experiment.name)
    learnt, hist = common.fit_learnt(cfg, model, seqs, thesis, seed)
    bar.update()
    refine = RefineConfig(steps=L.refine_steps, lr=L.refine_lr) if L.refine_steps > 0 else None
    comparisons = {}
    for seq in tests:
        comparisons[seq.name] = learn.compare_params(
            model, seq, thesis, learnt, cells, runs=e.runs, seed=seed, refine=refine, configs=configs
        )
        bar.update()
    bar.close()

    plots.lines_vs(
        list(range(len(hist["objective"]))),
        {f"{L.objective} objective": list(hist["objective"])},
        out_dir / "objective.png",
        "optax step",
        "training objective",
        title=f"fit on {len(trials)} training trials, N = {L.particles}",
    )
    as_dict = lambda p: {f: float(getattr(p, f)) for f in TrackerParams._fields}  # noqa: E731
    return {
        "model": msum,
        "training_trials": list(trials),
        "learn": dataclasses.asdict(L),
        "thesis_params": as_dict(thesis),
        "learnt_params": as_dict(learnt),
        "objective": [float(v) for v in hist["objective"]],
        "sequences": [common.sequence_info(s) for s in tests],
        "comparisons": comparisons,
        "figures": ["objective.png"],
    }


def markdown(results: dict) -> str:
    """The comparison table: thesis vs learnt (and refined) mean error per cell, mm."""
    tp, lp = results["thesis_params"], results["learnt_params"]
    head = (
        f"Tracker parameters learnt by optax on {len(results['training_trials'])} training trials "
        f"({results['learn']['objective']} objective, moving {', '.join(results['learn']['params'])}; "
        f"{results['learn']['steps']} steps, N = {results['learn']['particles']}): "
        + ", ".join(f"{k} {tp[k]:.3g} → {lp[k]:.3g}" for k in tp)
        + f". Training objective {results['objective'][0]:.3f} → {results['objective'][-1]:.3f}."
    )
    refined = any("thesis_refined_mm" in row for rows in results["comparisons"].values() for row in rows.values())
    headers = ["sequence", "cell", "thesis mm", "learnt mm"] + (
        ["thesis refined mm", "learnt refined mm"] if refined else []
    )
    rows = []
    for seq, cells in results["comparisons"].items():
        for cell, r in cells.items():
            row = [
                seq,
                cell,
                f"{r['thesis_mm']:.2f} ± {r['thesis_std_mm']:.2f}",
                f"{r['learnt_mm']:.2f} ± {r['learnt_std_mm']:.2f}",
            ]
            if refined:
                row += [common.fmt(r.get("thesis_refined_mm")), common.fmt(r.get("learnt_refined_mm"))]
            rows.append(row)
    return "\n\n".join([head, common.md_table(rows, headers), "![objective.png](objective.png)"])
