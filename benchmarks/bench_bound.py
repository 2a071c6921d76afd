"""What a PFT step costs when the prior does not fit the person: the rejection redraws are
bounded (`TrackerConfig.max_rounds`), and the slots left rejected take the nearest
admissible posture (`TrackerConfig.fallback`).

The reference is S1 tracked with the default walking model (Table 6.3's training set).
The inputs the prior fits worst are the leave-one-subject-out folds (each subject's
first straight walk, tracked with the model of the other subjects) and a gait-lab walk
(OpenSim's Rajagopal 2016 walk, tracked with the default model).  Each cell runs the tracker
twice with the same settings and times the second call (steady state), and prints its
ms per frame and run, the ratio to S1's in the same view and joint set, the share of
frames where some slot hit the bound and of slots that did, and the joint error; with
``--compare`` also under the thesis's "redraw until accepted" (max_rounds 100, the last
rejected prediction kept).

    python benchmarks/bench_bound.py [--particles 500] [--runs 3] [--subjects 07,08] [--compare]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from aspace_jax import tracker  # noqa: E402
from aspace_jax.core import body  # noqa: E402
from aspace_jax.datasets import catalogued  # noqa: E402
from aspace_jax.experiments import common, loso  # noqa: E402
from aspace_jax.experiments import config as xconfig  # noqa: E402
from aspace_jax.tracker import TrackerConfig  # noqa: E402

#: the gait-lab walk of the last row (OpenSim's Rajagopal 2016 walk, TRC at 100 Hz)
LAB_WALK = "other/opensim/rajagopal_motion_capture_walk.trc"
CELLS = (("lateral", "3"), ("frontal", "3"), ("lateral", "all"), ("frontal", "all"))


def timed(model, joints, view, joint_set, cfg, runs):
    """The cell's second call: (ms per frame and run, TrackResult)."""
    gt = jnp.asarray(joints)
    ids = None if joint_set == "all" else body.parse_joint_set(joint_set)
    for rep in range(2):
        t0 = time.perf_counter()
        res = tracker.track_sequence(jax.random.key(rep), model, gt, view, ids, cfg, runs=runs)
        jax.block_until_ready(res.errors)
        dt = time.perf_counter() - t0
    return 1e3 * dt / res.errors.size, res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=500)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--subjects", default="", help="comma list of LOSO subjects (default: all nine)")
    ap.add_argument("--compare", action="store_true", help="also run max_rounds 100 with the rejected kept")
    args = ap.parse_args()
    jax.config.update("jax_enable_x64", True)  # the experiments' dtype
    warnings.simplefilter("ignore")  # the readers' notes on trimmed frames
    settings = {"default": TrackerConfig.defaults("pft", n_particles=args.particles)}
    if args.compare:
        settings["thesis"] = settings["default"].replace(max_rounds=100, fallback="keep")

    default_model = common.train_model(xconfig.load(REPO / "configs" / "table_6_3.toml"), None)[0]
    s1 = catalogued.test_sequence("S1").joints
    lab = catalogued.test_sequence(str(catalogued.data_dir() / LAB_WALK)).joints
    cfg = xconfig.load(REPO / "configs" / "loso.toml")
    folds, _ = loso.folds(cfg)
    wanted = [s for s in args.subjects.split(",") if s]
    inputs = [("S1", default_model, s1)]
    for s, train, trials, owners in folds:
        if wanted and s not in wanted:
            continue
        model = loso.fold_models(cfg, train, owners)[0]["plain"]
        inputs.append((f"{s} (LOSO)", model, catalogued.test_sequence(trials[0]).joints))
    inputs.append(("gait lab", default_model, lab))

    print(f"PFT, N = {args.particles}, {args.runs} runs, frames of each input's complete cycles")
    print("| input | view | joints | setting | ms/frame/run | × S1 | frames hit | slots hit | error mm |")
    print("|---|---|---|---|---|---|---|---|---|")
    ref, worst = {}, {}
    for name, model, joints in inputs:
        for view, js in CELLS:
            for sname, tc in settings.items():
                ms, res = timed(model, joints, view, js, tc, args.runs)
                if name == "S1":
                    ref[(view, js, sname)] = ms
                ratio = ms / ref[(view, js, sname)]
                hit = np.asarray(res.outputs.hit_bound)
                print(
                    f"| {name} | {view} | {js} | {sname} | {ms:.2f} | {ratio:.2f} | {100 * np.mean(hit > 0):.1f} % "
                    f"| {100 * hit.mean():.2f} % | {float(np.mean(res.errors)):.1f} |",
                    flush=True,
                )
                worst[sname] = max(worst.get(sname, 0.0), ratio)
    for sname, r in worst.items():
        print(f"largest cost against S1's, {sname}: {r:.2f}x")


if __name__ == "__main__":
    main()
