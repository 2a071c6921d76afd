"""``aspace-jax track``: track a ground-truth sequence from projected 2D joints (§6.3.4)."""

from __future__ import annotations

import time

from aspace_jax.cli._common import add_data_arg, print_json, table


def register(sub) -> None:
    p = sub.add_parser("track", help="track a test sequence from 2D joints; error table over runs (Table 6.3)")
    p.add_argument("--model", required=True, help="action model (.npz) from 'aspace-jax train'")
    p.add_argument("--test", required=True,
                   help="test sequence: catalogue name (S1, S2), trial id (16_16), file (.amc/.bvh) or 'synthetic'")
    add_data_arg(p)
    p.add_argument("--cycles", type=int, default=None, help="complete cycles to track (default: 4 or the sequence's own)")
    p.add_argument("--view", choices=("lateral", "frontal"), default="lateral")
    p.add_argument("--joints", default="all", help="observed joints: all, 3 (head,l_wrist,l_heel) or a comma list")
    p.add_argument("--tracker", choices=("pft", "npft", "generic"), default="pft")
    p.add_argument("--particles", type=int, default=500)
    p.add_argument("--runs", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--params", default=None, help="tracker parameters (TOML from 'aspace-jax fit-params')")
    p.add_argument("--refine", type=int, default=0, metavar="STEPS",
                   help="gradient steps refining each frame's estimate on its log-posterior (default 0: off)")
    p.add_argument("--refine-lr", type=float, default=0.02, help="Adam step size of the refinement")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.add_argument("--plot", metavar="PNG", default=None, help="error per frame and stick figures")
    p.set_defaults(func=run)


def load_params(path):
    """TrackerParams from a TOML file with a [tracker] table (alpha, gamma, k, noise_scale)."""
    from aspace_jax.data import read_toml
    from aspace_jax.tracker import TrackerParams

    raw = read_toml(path, "parameter")
    tab = raw.get("tracker")
    if not isinstance(tab, dict):
        raise ValueError(f"{path}: missing table [tracker]")
    allowed = set(TrackerParams._fields)
    vals = {}
    for k, v in tab.items():
        if k not in allowed:
            raise ValueError(f"{path}: unknown key 'tracker.{k}'; expected {sorted(allowed)}")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"{path}: key 'tracker.{k}' must be a number, got {v!r}")
        if not v > 0:
            raise ValueError(f"{path}: key 'tracker.{k}' must be positive, got {v!r}")
        vals[k] = float(v)
    return TrackerParams.defaults(**vals)


def track_report(model, seq, view: str, joints: str, variant: str, particles: int, runs: int, seed: int,
                 params=None, timing: bool = True, refine_steps: int = 0, refine_lr: float = 0.02) -> tuple[dict, object]:
    """Run the tracking experiment; -> (summary dict with the --json keys, TrackResult).

    With ``refine_steps`` > 0 each frame's estimate is also refined by gradient steps on
    its log-posterior (`tracker.differentiable.run_refined`, a post-hoc smoothing of the
    output, not a change to the filter); the refined errors come as ``refined_*_mm``
    and the returned TrackResult is the refined one."""
    import jax
    import numpy as np

    from aspace_jax import body
    from aspace_jax.tracker import TrackerConfig, TrackerParams, track_sequence

    if particles < 1 or runs < 1:
        raise ValueError(f"--particles and --runs must be positive, got {particles} and {runs}")
    if refine_steps < 0 or not refine_lr > 0:
        raise ValueError(f"--refine must be >= 0 and --refine-lr positive, got {refine_steps} and {refine_lr}")
    joint_ids = body.parse_joint_set(joints)
    config = TrackerConfig.defaults(variant, n_particles=particles, d=int(model.d))
    params = params if params is not None else TrackerParams.defaults()
    key = jax.random.PRNGKey(seed)
    t0 = time.perf_counter()
    res = track_sequence(key, model, seq.joints, view, joint_ids, config, params, runs=runs)
    first = time.perf_counter() - t0
    steady = first
    if timing:
        t0 = time.perf_counter()
        res = track_sequence(key, model, seq.joints, view, joint_ids, config, params, runs=runs)
        steady = time.perf_counter() - t0
    refined = None
    if refine_steps > 0:
        from aspace_jax.tracker.differentiable import RefineConfig, run_refined

        _, refined = run_refined(key, model, seq.joints, view, joint_ids, config, params, runs=runs,
                                 refine=RefineConfig(steps=int(refine_steps), lr=float(refine_lr)))
    n_frames = int(len(res.frames))
    s = res.summary
    out = {
        "sequence": seq.name, "trial": seq.trial, "view": view, "joints": joints, "tracker": variant,
        "particles": particles, "runs": runs, "seed": seed,
        "mean_mm": s.mean, "max_mm": s.max, "min_mm": s.min, "std_mm": s.std,
        "estimate_std_mm": s.estimate_std,
        "acceptance": float(np.mean(res.outputs.predictions)),
        "bound_hits": float(np.mean(res.outputs.hit_bound)),
        "frames": n_frames,
        "ms_per_frame": 1000.0 * steady / max(n_frames, 1),
        "compile_s": max(first - steady, 0.0) if timing else float("nan"),
    }
    if refined is not None:
        r = refined.summary
        out.update(refine_steps=int(refine_steps), refined_mean_mm=r.mean, refined_max_mm=r.max,
                   refined_min_mm=r.min, refined_std_mm=r.std, refined_estimate_std_mm=r.estimate_std)
        return out, refined
    return out, res


def run(args) -> int:
    from aspace_jax import action_model, datasets

    model = action_model.load(args.model)
    seq = datasets.test_sequence(args.test, args.data, args.cycles)
    params = load_params(args.params) if args.params else None
    out, res = track_report(model, seq, args.view, args.joints, args.tracker, args.particles, args.runs,
                            args.seed, params, refine_steps=args.refine, refine_lr=args.refine_lr)
    if not args.json:
        print(f"tracking {seq.name} ({seq.trial}, frames {seq.frames[0]}-{seq.frames[1]}, {seq.cycles} cycles) "
              f"with {args.tracker.upper()}, N={args.particles}, {args.view} view, joints={args.joints}, {args.runs} runs")
        rows = [[out["mean_mm"], out["max_mm"], out["min_mm"], out["std_mm"], out["estimate_std_mm"]]]
        if "refined_mean_mm" in out:
            rows.append([out["refined_mean_mm"], out["refined_max_mm"], out["refined_min_mm"], out["refined_std_mm"],
                         out["refined_estimate_std_mm"]])
            rows = [["filter"] + rows[0], [f"refined ({args.refine} steps)"] + rows[1]]
            print(table(rows, ["estimate", "mean mm", "max mm", "min mm", "std mm", "std estimate mm"]))
        else:
            print(table(rows, ["mean mm", "max mm", "min mm", "std mm", "std estimate mm"]))
        print(f"predictions per accepted particle {out['acceptance']:.2f}, slots at the rejection bound "
              f"{100 * out['bound_hits']:.2f} %, {out['frames']} frames, {out['ms_per_frame']:.2f} ms/frame "
              f"for {args.runs} runs (compile {out['compile_s']:.1f} s)")
    if args.plot:
        from aspace_jax import plots

        plots.tracking_figure(res, seq.joints, args.plot, title=f"{seq.name} {args.tracker.upper()} {args.view} {args.joints}")
        if not args.json:
            print(f"plot: {args.plot}")
    if args.json:
        print_json(out)
    return 0
