"""``aspace-jax train``: learn an action model Γ (§4.4) from the catalogue's training
trials and save it as .npz."""

from __future__ import annotations

from aspace_jax.cli._common import add_data_arg, print_json, table

CYCLIC_ACTIONS = ("walk", "run")


def register(sub) -> None:
    p = sub.add_parser("train", help="learn an action model (mean performance, σ_t, v_t, Σ_t) and save it")
    p.add_argument("--action", default="walk", choices=CYCLIC_ACTIONS)
    add_data_arg(p)
    p.add_argument("--b", type=int, default=5, help="aSpace dimensions (default 5)")
    p.add_argument("--d", type=int, default=10, help="history length for v_t (default 10)")
    p.add_argument("--max-disparity", type=int, default=None, help="DSI disparity range D (default: sync's)")
    p.add_argument("--mu", type=float, default=None, help="DSI smoothness weight µ (default: sync's)")
    p.add_argument("--synthetic", action="store_true", help="train on the synthetic walker instead of CMU data")
    p.add_argument("-o", "--output", required=True, metavar="NPZ", help="where to save the model (.npz)")
    p.add_argument("--plot", metavar="PNG", default=None,
                   help="save mean performance ±3σ (fig. 4.12) and direction vectors (fig. 4.13)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.set_defaults(func=run)


def train_report(action: str = "walk", data=None, b: int = 5, d: int = 10, output: str | None = None,
                 plot: str | None = None, max_disparity: int | None = None, mu: float | None = None,
                 synthetic: bool = False, synthetic_fallback: bool = False, as_json: bool = False):
    """Train, save, summarise.  -> (model, summary dict)."""
    from aspace_jax import action_model, datasets, synthetic as synth

    if b < 1 or d < 1:
        raise ValueError(f"--b and --d must be positive, got b={b}, d={d}")
    if synthetic:
        from aspace_jax.mocap import cycle_performances

        motions = synth.walker(seed=0, n_subjects=4, n_cycles=4, trials_per_subject=2)
        joints, trials = [], []
        for m in motions:
            for seg in cycle_performances(m)[0]:
                joints.append(seg)
                trials.append(m.name)
        source = "synthetic"
    else:
        cyc = datasets.action_cycles(action, data, split="train", synthetic_fallback=synthetic_fallback, min_cycles=2)
        joints, trials, source = cyc.joints, cyc.trial, cyc.source
    model, info = action_model.learn_from_motions(joints, b=b, d=d, cyclic=action in CYCLIC_ACTIONS,
                                                  max_disparity=max_disparity, mu=mu)
    if output:
        action_model.save(model, output)
    summary = dict(
        action=action, source=source, trials=sorted(set(trials)), cycles=info["n_cycles"],
        F=info["F"], b=info["b"], d=d, explained=info["explained"], pattern=info["pattern"],
        pattern_trial=trials[info["pattern"]], mean_sigma=info["mean_sigma"],
        seconds=info["seconds"], output=output,
    )
    if plot:
        from aspace_jax import plots_model

        plots_model.model_summary(model, plot, title=f"{action}: {summary['cycles']} cycles, b={b}")
        summary["plot"] = plot
    if not as_json:
        print(f"action model '{action}' from {source}")
        rows = [
            ["trials", f"{len(summary['trials'])} ({', '.join(summary['trials'])})"],
            ["cycles", summary["cycles"]],
            ["F (frames per cycle)", summary["F"]],
            ["b (aSpace dims)", summary["b"]],
            ["explained variance %", f"{100 * summary['explained']:.2f}"],
            ["pattern (cycle index)", f"{summary['pattern']} ({summary['pattern_trial']})"],
            ["mean σ", f"{summary['mean_sigma']:.4g}"],
            ["time s", f"{summary['seconds']:.2f}"],
        ]
        print(table(rows, ["", "value"]))
        if output:
            print(f"saved: {output}")
        if plot:
            print(f"plot: {plot}")
    return model, summary


def run(args) -> int:
    _, summary = train_report(args.action, args.data, args.b, args.d, args.output, args.plot,
                              args.max_disparity, args.mu, synthetic=args.synthetic, as_json=args.json)
    if args.json:
        print_json(summary)
    return 0
