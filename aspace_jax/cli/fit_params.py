"""``aspace-jax fit-params``: learn the tracker's α, γ, k and noise scale by gradient
descent through the differentiable filter, on 2D observations of the catalogue's
walking training trials (never the test sequences).

Default: the 2D reprojection objective moving only α and the noise scale
(``--learn alpha,noise_scale``; γ and k keep the thesis values).  Why: fitting all four
on 2D pushes γ and k up without bound (sharper weights and a looser posture filter
always fit the observed points better), and on a held-out test sequence no learning
option beat the thesis defaults, learning α and s alone coming closest.  It is the
least harmful default, not a gain: for tracking, the thesis values remain the better
choice.
"""

from __future__ import annotations

import sys
import time

import jax
import matplotlib
import matplotlib.pyplot as plt
import optax

from aspace_jax.cli._common import (
    add_shared_args,
    particle_warning,
    print_json,
    progress,
    table,
    warn,
)
from aspace_jax.core.files import atomic_write
from aspace_jax.prior import model_file
from aspace_jax.tracker import TrackerConfig, TrackerParams
from aspace_jax.tracker.differentiable import GradConfig
from aspace_jax.tuning import fit as learn
from aspace_jax.tuning import holdout as holdout_mod


def register(sub) -> None:
    p = sub.add_parser("fit-params", help="learn tracker parameters (alpha, gamma, k, noise_scale) with optax")
    p.add_argument("--model", required=True, help="action model (.npz) from 'aspace-jax train'")
    p.add_argument("--action", default="walk", help="catalogue action whose training trials are used")
    p.add_argument("--steps", type=int, default=40)
    p.add_argument("--particles", type=int, default=100)
    p.add_argument("--frames", type=int, default=100, help="frames per training window (after the d initial ones)")
    p.add_argument("--windows", type=int, default=12, help="training windows (round-robin over trials)")
    p.add_argument("--keys", type=int, default=1, help="fixed filter keys per step (common random numbers)")
    p.add_argument("--lr", type=float, default=0.05, help="Adam learning rate on the log-parameters")
    p.add_argument(
        "--objective",
        choices=("reprojection", "heldout_joints", "marginal_likelihood"),
        default="reprojection",
        help="reprojection: 2D error on the observed joints; heldout_joints: 2D error on the joints "
        "NOT given to the tracker (needs a partial joint set); marginal_likelihood: -log p(I)",
    )
    p.add_argument(
        "--learn",
        default="alpha,noise_scale",
        help="comma list of the parameters that move (the others keep the thesis defaults); "
        "default alpha,noise_scale: with a 2D objective gamma and k overfit (see module doc)",
    )
    p.add_argument("--use-3d", action="store_true", help="objective on 3D ground-truth joints instead of 2D")
    p.add_argument("--views", default="lateral,frontal", help="comma list of training views")
    p.add_argument(
        "--joint-sets", default=None, help="comma list of training joint sets (default all,3; 3 for heldout_joints)"
    )
    p.add_argument(
        "--filter",
        choices=("sigmoid", "hard"),
        default="sigmoid",
        help="posture filter in training (k learns only with sigmoid)",
    )
    p.add_argument("--temperature", type=float, default=0.25, help="sigmoid filter temperature (std units)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--holdout",
        default="auto",
        metavar="SUBJECT",
        help="a training subject whose trials the fit never sees and which then judges it: the learnt "
        "parameters are written only if they track that person better than the thesis defaults "
        "(3D error, the training views and joint sets), else the defaults are (default auto: the "
        "subject with the fewest training trials; none: no selection)",
    )
    p.add_argument("--holdout-runs", type=int, default=4, help="runs per cell of the held-out comparison")
    add_shared_args(
        p, plot="objective over steps", output=("TOML", "TOML with a [tracker] table (for 'track --params')")
    )
    p.set_defaults(func=run)


def run(args) -> int:
    views, jsets, learn_names = check_args(args)
    if (msg := particle_warning(args.particles)) is not None:
        warn(args, msg)
    print(
        f"fit-params: learning {', '.join(learn_names)} for {args.model} on the '{args.action}' training trials "
        f"({args.objective}{', 3D' if args.use_3d else ''}, N={args.particles}, {args.steps} steps, Adam lr "
        f"{args.lr}, views {', '.join(views)}, joint sets {', '.join(jsets)}) -> {args.output}",
        file=sys.stderr,
        flush=True,
    )
    model = model_file.load(args.model)
    try:
        holdout = holdout_mod.holdout_subject(args.holdout, args.action)
    except ValueError as exc:
        raise ValueError(f"--holdout: {exc}") from None
    params, hist, trials, t0 = fit_with_progress(args, model, holdout, views, jsets, learn_names)
    obj_name = "3d_joint_error" if args.use_3d else args.objective
    comment = (
        f"learnt by aspace-jax fit-params: objective {obj_name}, learn {','.join(learn_names)}, "
        f"{args.steps} steps, windows {args.windows}x{args.frames} frames, joint sets {','.join(jsets)}, "
        f"N={args.particles}, trials {', '.join(trials)}\n"
        f"objective {hist['objective'][0]:.4f} -> {hist['objective'][-1]:.4f}"
    )
    params, judged, comment = select_on_holdout(
        model, holdout, params, TrackerParams.defaults(), views, jsets, args, comment
    )
    text = params.to_toml(comment)

    atomic_write(args.output, lambda fh: fh.write(text), binary=False)
    out = {f: float(getattr(params, f)) for f in TrackerParams._fields}
    out.update(
        objective=args.objective,
        initial=float(hist["objective"][0]),
        final=float(hist["objective"][-1]),
        steps=args.steps,
        output=args.output,
        seconds=time.perf_counter() - t0,
        holdout=holdout,
        judged=judged,
    )
    if args.plot:
        save_objective_plot(args.plot, hist["objective"], args.objective)
        out["plot"] = args.plot
    if args.json:
        print_json(out)
    else:
        print(report_text(args, out, holdout, judged))
    return 0


def split_list(text: str) -> tuple:
    """A comma list option -> its non-empty items, stripped."""
    return tuple(v.strip() for v in text.split(",") if v.strip())


def check_args(args) -> tuple:
    """Refuse bad options before any work (ValueError naming the option).  -> (views,
    joint sets, names of the parameters learnt)."""
    for name in ("steps", "particles", "frames", "windows", "keys"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name} must be positive, got {getattr(args, name)}")
    if not args.lr > 0:
        raise ValueError(f"--lr must be positive, got {args.lr}")
    if args.use_3d and args.objective != "reprojection":
        raise ValueError("--use-3d replaces the reprojection objective; leave --objective at its default")
    jsets = split_list(args.joint_sets or ("3" if args.objective == "heldout_joints" else "all,3"))
    if args.objective == "heldout_joints" and "all" in jsets:
        raise ValueError("--joint-sets: heldout_joints needs joints hidden from the tracker; drop 'all'")
    return split_list(args.views), jsets, split_list(args.learn)


def fit_with_progress(args, model, holdout, views, jsets, learn_names) -> tuple:
    """The training windows (less the held-out subject's trials) and the fit from the
    thesis defaults (`fit.fit_tracker_params`, Adam, PFT), a progress line per step.
    -> (learnt params, history, training trial ids, `time.perf_counter` at the fit's
    start)."""
    seqs, trials = learn.load_train_sequences(
        model,
        args.data,
        args.action,
        args.frames,
        views,
        jsets,
        args.windows,
        exclude_subjects=() if holdout is None else (holdout,),
    )
    print(
        f"fit-params: {seqs.joints.shape[0]} windows x {seqs.joints.shape[1]} frames of {', '.join(trials)}",
        file=sys.stderr,
        flush=True,
    )
    t0 = time.perf_counter()
    bar = progress(args.steps, "fit-params")
    bar.note("compiling the first step")

    def step_done(s, val, p):
        bar.update(
            what=f"objective {val:.4f}  alpha {float(p.alpha):.3f}  gamma {float(p.gamma):.3f}  "
            f"k {float(p.k):.3f}  noise_scale {float(p.noise_scale):.3f}"
        )

    try:
        params, hist = learn.fit_tracker_params(
            model,
            seqs,
            TrackerParams.defaults(),
            optax.adam(args.lr),
            args.steps,
            jax.random.PRNGKey(args.seed),
            config=TrackerConfig.defaults("pft", n_particles=args.particles, d=int(model.d)),
            grad=GradConfig(filter=args.filter, temperature=args.temperature),
            objective=args.objective,
            use_3d=args.use_3d,
            n_keys=args.keys,
            learn=learn_names,
            callback=step_done,
        )
    finally:
        bar.close()
    return params, hist, trials, t0


def save_objective_plot(path, objective, name: str) -> None:
    """The objective over the fit's steps as a PNG at ``path``."""
    matplotlib.use("Agg")

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(objective, marker=".")
    ax.set_xlabel("step")
    ax.set_ylabel("reprojection error (mm)" if name == "reprojection" else "−log p̂(I) per frame")
    ax.set_title("fit-params")
    fig.tight_layout()
    atomic_write(path, lambda fh: fig.savefig(fh, dpi=120, format="png"))
    plt.close(fig)


def report_text(args, out, holdout, judged) -> str:
    """The text form of the fit (without --json): the parameters written, the objective,
    the held-out judgement."""
    lines = [
        table([[out[f] for f in TrackerParams._fields]], list(TrackerParams._fields), floatfmt=".4f"),
        f"objective {out['initial']:.4f} -> {out['final']:.4f}; saved: {args.output}",
    ]
    if judged is not None:
        lines.append(
            f"held-out subject {holdout}: learnt {judged['learnt_mm']:.2f} mm, defaults "
            f"{judged['defaults_mm']:.2f} mm; written: the {judged['selected']}"
        )
    if args.plot:
        lines.append(f"plot: {args.plot}")
    return "\n".join(lines)


def select_on_holdout(model, holdout, learnt, defaults, views, joint_sets, args, comment: str):
    """The parameters to write: the learnt ones, or the defaults when they track the
    held-out subject at least as well (`holdout.judge_on_holdout`, said on stderr and in
    the file's comment).  -> (params, judgement or None, comment)."""
    if holdout is None:
        return learnt, None, comment
    bar = progress(None, "fit-params")
    bar.note(f"judging learnt against default parameters on held-out subject {holdout}")
    try:
        judged = holdout_mod.judge_on_holdout(
            model,
            holdout,
            learnt,
            defaults,
            views,
            joint_sets,
            action=args.action,
            data=args.data,
            runs=args.holdout_runs,
            particles=args.particles,
            seed=args.seed,
        )
    finally:
        bar.close()
    comment += (
        f"\nheld-out subject {holdout}: learnt {judged['learnt_mm']:.2f} mm, defaults "
        f"{judged['defaults_mm']:.2f} mm -> {judged['selected']}"
    )
    if judged["selected"] == "learnt":
        return learnt, judged, comment
    warn(
        args,
        f"the learnt parameters track held-out subject {holdout} worse than the defaults "
        f"({judged['learnt_mm']:.2f} vs {judged['defaults_mm']:.2f} mm): writing the defaults",
    )
    return defaults, judged, comment
