"""``aspace-jax track``: track a ground-truth sequence from projected 2D joints (§6.3.4)."""

from __future__ import annotations

import sys

from aspace_jax.cli import track_keypoints
from aspace_jax.cli._common import HEARTBEAT_S, add_shared_args, particle_warning, print_json, progress, table, warn


def register(sub) -> None:
    p = sub.add_parser("track", help="track a test sequence from 2D joints (error table over runs, Table 6.3), "
                                     "or a 2D keypoint file with no ground truth (--keypoints)")
    p.add_argument("--model", required=True, help="action model (.npz) from 'aspace-jax train'")
    p.add_argument("--test", default=None,
                   help="test sequence: catalogue name (S1, S2), trial id (16_16), file (.amc/.bvh) or 'synthetic' "
                        "(or --keypoints)")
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
    p.add_argument("--adapt", type=int, default=0, metavar="STEPS",
                   help="learn the subject's posture offset online: Adam steps after every --adapt-chunk "
                        "frames (default 0: off; see aspace_jax.calibration)")
    p.add_argument("--adapt-chunk", type=int, default=20, help="frames between two calibration updates")
    p.add_argument("--adapt-prior", type=float, default=0.1,
                   help="prior std of each offset coordinate (direction cosines; default 0.1)")
    p.add_argument("--adapt-symmetric", action="store_true", help="keep the learnt offset left-right symmetric")
    add_shared_args(p, plot="error per frame and stick figures (--keypoints: the 2D fit and the path)")
    track_keypoints.add_args(p)
    p.set_defaults(func=run)


def load_params(path):
    """TrackerParams from a TOML file with a [tracker] table (`TrackerParams.from_toml`)."""
    from aspace_jax.tracker import TrackerParams

    return TrackerParams.from_toml(path)


def track_report(model, seq, view: str, joints: str, variant: str, particles: int, runs: int, seed: int,
                 params=None, refine_steps: int = 0, refine_lr: float = 0.02, adapt=None) -> tuple[dict, object]:
    """The command's options -> `tracking.track_test_sequence` (default config of
    ``variant``, thesis parameters unless ``params``) -> (the --json dict, TrackResult):
    the run's row plus trial, seed, ms_per_frame and compile_s."""
    from aspace_jax.tracker import TrackerConfig, TrackerParams
    from aspace_jax.refine import RefineConfig
    from aspace_jax.tracking import track_test_sequence

    if particles < 1 or runs < 1:
        raise ValueError(f"--particles and --runs must be positive, got {particles} and {runs}")
    if refine_steps < 0 or not refine_lr > 0:
        raise ValueError(f"--refine must be >= 0 and --refine-lr positive, got {refine_steps} and {refine_lr}")
    config = TrackerConfig.defaults(variant, n_particles=particles, d=int(model.d))
    run = track_test_sequence(model, seq, view, joints, config, params if params is not None else TrackerParams.defaults(),
                              seed=seed, runs=runs, refine=RefineConfig(steps=int(refine_steps), lr=float(refine_lr)),
                              adapt=adapt)
    t = run.timing
    out = dict(run.row, trial=seq.trial, seed=seed, ms_per_frame=t["ms_per_frame"],
               compile_s=t["compile_s"] if t["compile_s"] is not None else 0.0)
    return out, run.result


def run(args) -> int:
    from aspace_jax import action_model, datasets
    from aspace_jax.tracking import unobserved_frames

    if args.particles < 1 or args.runs < 1:  # checked before the model and the data are read
        raise ValueError(f"--particles and --runs must be positive, got {args.particles} and {args.runs}")
    if args.keypoints:
        if (msg := particle_warning(args.particles)) is not None:
            warn(args, msg)
        return track_keypoints.run(args)
    if not args.test:
        raise ValueError("--test: give the test sequence to track (or --keypoints FILE)")
    for value, option in ((args.output, "-o"), (args.csv, "--csv"), (args.bvh, "--bvh"), (args.camera, "--camera")):
        if value:
            raise ValueError(f"{option}: goes with --keypoints, not with --test")
    if args.adapt and (args.adapt < 0 or args.adapt_chunk < 1 or not args.adapt_prior > 0):
        raise ValueError(f"--adapt must be >= 0, --adapt-chunk >= 1 and --adapt-prior positive, got "
                         f"{args.adapt}, {args.adapt_chunk}, {args.adapt_prior}")
    if (msg := particle_warning(args.particles)) is not None:
        warn(args, msg)
    print(f"track: {args.test} with model {args.model}, {args.tracker.upper()}, N={args.particles}, "
          f"{args.view} view, joints={args.joints}, {args.runs} runs, seed {args.seed}"
          + (f", refine {args.refine} steps" if args.refine else "")
          + (f", adapt {args.adapt} steps" if args.adapt else ""),
          file=sys.stderr, flush=True)
    adapt = None
    if args.adapt:
        from aspace_jax.calibration import AdaptConfig

        adapt = AdaptConfig(chunk=args.adapt_chunk, steps=args.adapt, prior_std=args.adapt_prior,
                            symmetric=args.adapt_symmetric)
    # the tracking is one compiled call: a heartbeat keeps the display alive while it runs
    with progress(4 if args.plot else 3, "track", every=0.0, heartbeat=HEARTBEAT_S, eta=False) as bar:
        bar.note("reading the model")
        model = action_model.load(args.model)
        bar.update(what=f"model read (b={int(model.b)}, d={int(model.d)})")
        seq = datasets.test_sequence(args.test, args.data, args.cycles)
        params = load_params(args.params) if args.params else None
        bar.update(what=f"sequence {seq.name} read ({len(seq.joints)} frames)")
        bar.note(f"compiling and tracking {args.runs} runs")
        out, res = track_report(model, seq, args.view, args.joints, args.tracker, args.particles, args.runs,
                                args.seed, params, refine_steps=args.refine, refine_lr=args.refine_lr, adapt=adapt)
        bar.update(what=f"tracked: {out['ms_per_frame']:.2f} ms/frame, compile {out['compile_s']:.1f} s")
        if args.plot:
            from aspace_jax import plots

            plots.tracking_figure(res, seq.joints, args.plot,
                                  title=f"{seq.name} {args.tracker.upper()} {args.view} {args.joints}")
            bar.update(what=f"plot saved ({args.plot})")
    missing = unobserved_frames(res)
    if len(missing):
        shown = ", ".join(str(int(f)) for f in missing[:8]) + (", ..." if len(missing) > 8 else "")
        warn(args, f"{len(missing)} of {len(res.frames)} tracked frames had no valid observation (frames {shown}): "
                   "their estimates are the motion prior's prediction alone")
    if not args.json:
        print(f"tracking {seq.name} ({seq.trial}, frames {seq.frames[0]}-{seq.frames[1]}, {seq.cycles} cycles) "
              f"with {args.tracker.upper()}, N={args.particles}, {args.view} view, joints={args.joints}, {args.runs} runs")
        head = ["mean mm", "max mm", "min mm", "std mm", "std estimate mm"]
        rows = [[out["mean_mm"], out["max_mm"], out["min_mm"], out["std_mm"], out["estimate_std_mm"]]]
        if "refined_mean_mm" in out:
            rows = [["filter"] + rows[0],
                    [f"refined ({args.refine} steps)", out["refined_mean_mm"], out["refined_max_mm"],
                     out["refined_min_mm"], out["refined_std_mm"], out["refined_estimate_std_mm"]]]
            head = ["estimate"] + head
        print(table(rows, head))
        if "offset_norm" in out:
            print(f"subject calibration: {out['adapt_steps']} steps every {args.adapt_chunk} frames, "
                  f"final offset norm {out['offset_norm']:.3f}")
        print(f"predictions per accepted particle {out['acceptance']:.2f}, slots at the rejection bound "
              f"{100 * out['bound_hits']:.2f} %, {out['frames']} frames, {out['ms_per_frame']:.2f} ms/frame "
              f"for {args.runs} runs (compile {out['compile_s']:.1f} s)")
        if args.plot:
            print(f"plot: {args.plot}")
    else:
        print_json(out)
    return 0
