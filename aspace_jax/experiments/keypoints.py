"""Tracking from 2D keypoint files in the world (`world.track`), scored against the
motion capture the keypoints were made from: the evaluation harness of keypoint tracking.

For each sequence of [data] (a catalogue test sequence: its catalogued frames of its
trial; a trial id: the whole trial), in the capture's world frame (Y up, floor y = 0)
at 120 fps, and each view of [eval], tracked with the model of the [data] training
split, or with [data] leave_subject_out with the model of every other subject's
straight cycles (`left_out_models`: people never trained on):

1. **The camera** (`camera.look_at`, f and image size of [camera], principal point at
   the image centre) stands ``camera.distance`` m from the pelvis path and
   ``camera.above_pelvis`` m above the sequence's mean pelvis height, and looks at the
   path's middle at the mean pelvis height.  The walking direction u is the ground direction from the
   first to the last pelvis position; the path's middle is the centre of the path's
   bounding box in the (u, u⊥) frame.  *lateral*: on the walker's right of u, at the
   middle; *frontal*: on the line through the middle along u, ``distance`` m beyond the
   path's last point along u (the walker comes towards it).
2. **The inputs**, written into ``inputs/`` of the out folder for a user to inspect: the
   camera (``<sequence>_<view>.camera.toml``, `camera.save_toml`) and the keypoints
   (`keypoints.project_sequence` at eval.fps from 120 fps, eval.noise_px pixel noise,
   eval.drop of the keypoints dropped) as CSV (``.csv``) and COCO results JSON
   (``.json``).  The key of a cell is ``PRNGKey(experiment.seed)`` folded with a CRC of
   "<sequence>/<view>", so a cell's inputs do not depend on which other cells run.
3. **Tracking**: the files are read back (`keypoints.read`, `camera.load_toml`) and the
   CSV tracked with `world.track` (model resampled to eval.fps, N = tracker.particles,
   no height given, playback rates tracker.rates, the limb proportions estimated unless
   tracker.proportions is false, the person's offset with [person] estimate), eval.runs
   runs with keys split from the cell's key.
4. **Scores** against the truth resampled to eval.fps (what `project_sequence` returns),
   every frame (the first d from the initial search included): root-relative MPJPE
   (pelvis aligned, mean over all 15 joints, mm); mean pelvis position error (3D, mm);
   two mean heading errors (deg), each against its like: the *body* heading, the yaw of
   the hip line's perpendicular (forward x′ = y × (r_hip − l_hip) on the ground,
   x′ = (cos θ, 0, −sin θ), as in `world`) of the estimated joints against the truth's;
   and the *path* heading, the tracker's heading state (where the model's performance
   frame faces: it carries no pelvic swing) against the truth's hip-line heading
   averaged over eval.turn_smooth_s s (one stride: the pelvis swings its hip line by
   several degrees each step; what is left is the walking direction); for each, the
   largest error over the *turn frames*, where that smoothed truth heading turns faster
   than eval.turn_deg_s (a sequence without such frames has no turn score).  The
   targets apply to the body heading: a 1 s average flattens a pivot's onset and end,
   so the path heading is kept in the results as information, not scored; the body
   scale found vs the truth's, body_height(limb_lengths(truth)) /
   body_height(model.lengths).
5. **The ground-truth-root baseline**: `tracker.track_sequence` on the same 30 fps
   truth in its performance frame (`mocap.to_performance_frame`) with the model
   resampled to eval.fps, the same noise, all joints, eval.runs runs, the one rate 1
   and the likelihood's own default ``reduction`` (the sum of Table 6.3, whatever [tracker]
   sets for the keypoint tracker: the baseline is the shipped tracker); its camera is the
   keypoint camera carried into that frame (eval.baseline_camera = "same": the same
   view exactly) or `camera.viewpoint` of the frame at the same distance and height
   ("named").  Its root-relative MPJPE (frames d..T−1, against its own ground truth)
   and the ratio keypoint / GT-root.
6. **COCO vs CSV**: the COCO file and the CSV of what it holds (``.coco.csv``: the
   COCO mapping re-derives pelvis and neck from hips and shoulders, keeping them only
   when both are present, so the COCO file holds slightly less than the first CSV)
   tracked with run 0's key; the largest over frames of the mean joint distance between
   the two results (mm).  Its MPJPE beside the CSV's says what the re-derived joints
   cost.

Wall times go to timing.json (`timing_markdown`): the first call of run 0 (compiles),
a second call on the same input (eval.timing_pass; compile excluded) and the real-time
factor, seconds of video over seconds of that second call.

The pieces: `keypoints_scene` (the truth and the cameras, steps 1 and 5),
`keypoints_metrics` (the scores and targets, step 4), `keypoints_cell` (one cell,
steps 1-6); here the experiment, its figure and its Markdown.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aspace_jax.datasets import catalogue
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.experiments import common, config
from aspace_jax.experiments.keypoints_cell import track_cell
from aspace_jax.experiments.keypoints_metrics import GAIT_TARGETS, TARGETS
from aspace_jax.experiments.keypoints_scene import FPS_IN, load_truth
from aspace_jax.plots import figures as plots
from aspace_jax.prior import from_motions


def run(cfg: config.KeypointsConfig, out_dir, progress, data=None) -> dict:
    """Every sequence × view × variant.  -> results (rows, the model's summary, the
    settings); wall times under 'timing'."""

    out_dir = Path(out_dir)
    # every sequence loads before any work: a bad name fails at once
    seqs = []
    for name in cfg.data.sequences:
        try:
            seqs.append(load_truth(name, data, cfg.data.action))
        except (ValueError, FileNotFoundError) as exc:
            raise ValueError(f"key 'data.sequences': {name!r}: {exc}") from None
    if cfg.data.leave_subject_out:
        models, train = left_out_models(cfg, [s["trial"] for s in seqs], data)
    elif cfg.person.estimate:
        raise ValueError("key 'person.estimate': the person prior needs the training subjects, data.leave_subject_out")
    else:
        model, train = common.train_model(cfg, data)
        models = {s["trial"]: model for s in seqs}
    if any(m.lengths is None for m in models.values()):
        raise ValueError("the trained model has no body proportions (ActionModel.lengths)")
    grid = [(s, v, t) for s in seqs for v in cfg.eval.views for t in cfg.tracker.variants]
    bar = progress(len(grid), cfg.experiment.name)
    rows, timing, curves = [], [], {}
    for seq, view, variant in grid:
        row, tim, cur = track_cell(cfg, models[seq["trial"]], seq, view, variant, out_dir)
        rows.append(row)
        timing.append(tim)
        curves[(seq["name"], view, variant)] = cur
        bar.update()
    bar.close()
    figures = [figure(curves, rows, float(cfg.eval.fps), out_dir / "keypoints.png")]
    return {
        "train": train,
        "cells": rows,
        "targets": TARGETS,
        "gait_targets": GAIT_TARGETS,
        "figures": figures,
        "sequences": [
            {
                "name": s["name"],
                "trial": s["trial"],
                "frames": list(s["frames"]),
                "n_frames_capture": int(len(s["joints"])),
            }
            for s in seqs
        ],
        "camera": {
            "distance_m": cfg.camera.distance,
            "above_pelvis_m": cfg.camera.above_pelvis,
            "f_px": cfg.camera.f,
            "image": [cfg.camera.width, cfg.camera.height],
        },
        "eval": {
            "runs": cfg.eval.runs,
            "fps": cfg.eval.fps,
            "fps_in": FPS_IN,
            "noise_px": cfg.eval.noise_px,
            "drop": cfg.eval.drop,
            "turn_deg_s": cfg.eval.turn_deg_s,
            "turn_smooth_s": cfg.eval.turn_smooth_s,
            "baseline_camera": cfg.eval.baseline_camera,
        },
        "tracker": {
            "particles": cfg.tracker.particles,
            "variants": list(cfg.tracker.variants),
            "b_filt": cfg.tracker.b_filt,
            "rates": list(cfg.tracker.rates),
            "proportions": bool(cfg.tracker.proportions),
            "image_fit": bool(cfg.tracker.image_fit),
        },
        "timing": {"cells": timing, "timing_pass": cfg.eval.timing_pass},
    }


def left_out_models(cfg: config.KeypointsConfig, trials, data=None) -> tuple[dict, dict]:
    """[data] leave_subject_out: for each trial's subject, the model of the straight
    cycles of every other subject (the training set of a leave-one-subject-out fold);
    with [person] estimate, offset-free at person.b_observed dimensions with the person
    prior (`learn_from_motions(..., subjects=)`), else the plain model at model.b.
    -> ({trial: ActionModel}, summary: the cycles each subject's model trained on)."""

    cyc = datasets.action_cycles(cfg.data.action, data, split=None, straight=True)
    m, p = cfg.model, cfg.person
    kw = dict(d=m.d, max_disparity=common.sync_disparity(m.max_disparity), mu=m.mu)
    if p.estimate:
        kw.update(b=p.b_observed, person_shrinkage=float(p.shrinkage), person_target=p.prior_target)
    else:
        kw.update(b=m.b)
    by_subject, cycles = {}, {}
    for trial in trials:
        s = catalogue.trial_subject(trial, "key 'data.sequences'")
        if s not in by_subject:
            keep = [i for i, sub in enumerate(cyc.subject) if sub != s]
            owners = dict(subjects=[cyc.subject[i] for i in keep]) if p.estimate else {}
            by_subject[s] = from_motions.learn_from_motions([cyc.joints[i] for i in keep], **kw, **owners)[0]
            cycles[s] = len(keep)
    models = {t: by_subject[catalogue.trial_subject(t)] for t in trials}
    return models, {"leave_subject_out": True, "source": common.source_label(cyc.source), "cycles": cycles}


def figure(curves: dict, rows: list, fps: float, path) -> str:
    """Truth vs estimated (run 0) pelvis path from above and heading over time, one row
    per turning sequence (the first sequence when none turns).  curves: (sequence,
    view, variant) -> `track_cell`'s curves; fps: their rate.  -> the file name."""

    plt = plots.plt
    turning = list(dict.fromkeys(r["sequence"] for r in rows if r["turn_frames"] > 0))
    names = turning or [rows[0]["sequence"]]
    fig, axes = plt.subplots(len(names), 2, figsize=(11, 4.2 * len(names)), squeeze=False)
    colours = {"lateral": "tab:blue", "frontal": "tab:orange"}
    for (ax_p, ax_h), name in zip(axes, names):
        cells = [(k, c) for k, c in curves.items() if k[0] == name]
        truth = cells[0][1]
        ax_p.plot(truth["truth_root"][:, 0], truth["truth_root"][:, 2], "k-", lw=2, label="truth")
        t = np.arange(len(truth["truth_heading"])) / fps
        ax_h.plot(t, np.degrees(truth["truth_heading"]), "k-", lw=2, label="truth, body (hip line)")
        ax_h.plot(t, np.degrees(truth["truth_path_heading"]), "k:", lw=1.5, label="truth, path (over a stride)")
        if truth["turn"].any():
            ax_h.fill_between(
                t, 0, 1, where=truth["turn"], transform=ax_h.get_xaxis_transform(), color="0.85", label="turn frames"
            )
        for (_, view, variant), c in cells:
            lab = view + ("" if variant == "pft" else f" {variant.upper()}")
            col = colours.get(view)
            ax_p.plot(c["root"][:, 0], c["root"][:, 2], "--", color=col, label=f"estimate, {lab} camera")
            ax_p.plot(c["camera"][0], c["camera"][2], "^", color=col, ms=9)
            # the estimate's headings unwrapped next to the truth's
            for key, style, what in (("heading", "--", "body"), ("path_heading", ":", "path")):
                h = np.unwrap(c[key])
                h += 2 * np.pi * np.round((truth["truth_heading"][0] - h[0]) / (2 * np.pi))
                ax_h.plot(t, np.degrees(h), style, color=col, label=f"estimate, {lab}, {what}")
        ax_p.set_aspect("equal", adjustable="datalim")
        ax_p.set_xlabel("world x (m)")
        ax_p.set_ylabel("world z (m)")
        ax_p.set_title(f"{name}: pelvis path from above (▲ cameras)")
        ax_p.legend(fontsize=8)
        ax_h.set_xlabel("time (s)")
        ax_h.set_ylabel("heading θ (deg)")
        ax_h.set_title(f"{name}: heading")
        ax_h.legend(fontsize=8)
    plots.save_figure(fig, path)
    return path.name


def _mark(value, ok, spec: str = ".1f") -> str:
    """A number (or already formatted text) with ✓ / ✗ for its target (ok None: none)."""
    s = value if isinstance(value, str) else common.fmt(value, spec)
    return s if ok is None or s == "–" else s + (" ✓" if ok else " ✗")


def markdown(results: dict) -> str:
    """The table per sequence × view (× variant) with each number marked against its
    target, the targets, and the figure."""
    rows = results["cells"]
    T = results["targets"]
    ev, cam, trk = results["eval"], results["camera"], results["tracker"]
    variants = trk["variants"]
    s1 = ", ".join(f"≤ {v:g} mm on {k}" for k, v in T["mpjpe_mm"].items())
    failed = [f"{r['sequence']}/{r['view']}: {k}" for r in rows for k, ok in r["meets"].items() if not ok]
    n_checks = sum(len(r["meets"]) for r in rows)
    first = rows[0]
    return "\n".join(
        [
            f"Tracking from 2D keypoint files in the world (`world.track`: root, heading, body size, "
            f"{'limb proportions ' if trk.get('proportions') else ''}and first postures estimated; no ground truth "
            f"given{'; the joints then fitted to the keypoints, `world.image_fit`' if trk.get('image_fit') else ''}), "
            f"{'/'.join(v.upper() for v in variants)}, N = {trk['particles']}, "
            f"{ev['runs']} runs per cell (mean ± run std).  Inputs: CMU motion capture projected at {ev['fps']:g} fps "
            f"(from {ev['fps_in']:g}), {ev['noise_px']:g} px noise, {100 * ev['drop']:g} % of keypoints "
            f"dropped, written as CSV and COCO JSON with the camera TOML (`inputs/`); f = {cam['f_px']:g} px, "
            f"{cam['image'][0]}×{cam['image'][1]}, camera {cam['distance_m']:g} m from the path, "
            f"{cam['above_pelvis_m']:g} m above the mean pelvis height (≈ {first['camera_height_m']:.2f} m for "
            f"{first['sequence']}).",
        ]
        + left_out_note(results.get("train", {}))
        + [
            "",
            common.md_table(*cells_table(rows, len(variants) > 1)),
            "",
            scores_note(rows, ev),
            "",
            f"Targets: MPJPE ≤ {T['mpjpe_ratio']:g}× GT-root and {s1}; pelvis ≤ {T['pelvis_mm']:g} mm; heading ≤ "
            f"{T['heading_deg']:g}° mean, ≤ {T['heading_turn_max_deg']:g}° through a turn; COCO−CSV ≤ "
            f"{T['coco_csv_mm']:g} mm; real-time factor ≥ {T['realtime']:g} (timing table).  Met: "
            f"{n_checks - len(failed)} of {n_checks}" + (f"; missed: {', '.join(failed)}." if failed else "."),
            "",
            gait_markdown(rows, results.get("gait_targets", GAIT_TARGETS)),
            "",
            f"![truth vs estimate: pelvis path and heading]({results['figures'][0]})",
        ]
    )


def left_out_note(train: dict) -> list:
    """The line that says each sequence's model left its subject out ([data]
    leave_subject_out), with the cycles each trained on; [] for the one model."""
    if not train.get("leave_subject_out"):
        return []
    per = ", ".join(f"{s}: {n}" for s, n in train["cycles"].items())
    return [
        "",
        "Each sequence is tracked with the model of every other subject's straight cycles (its own subject "
        f"left out; cycles trained on, by the subject left out: {per}).",
    ]


def gait_markdown(rows: list, targets: dict) -> str:
    """The gait parameters of the tracked walks against the truth's
    (`keypoints_metrics.gait_errors`), one line per cell that has them, with the cells
    too short for them named."""
    have = [r for r in rows if r.get("gait")]
    short = [f"{r['sequence']}/{r['view']}" for r in rows if not r.get("gait")]
    head = ["sequence", "view", "runs", "speed (%)", "cadence (%)", "stride (%)", "knee RMSE (°)", "hip RMSE (°)"]
    head.append("truth")
    body = []
    for r in have:
        g, m = r["gait"], r["gait"]["meets"]
        t = g["truth"]
        body.append(
            [r["sequence"], r["view"], f"{g['runs']} of {len(r['runs'])}"]
            + [_mark(f"{g[k]:+.1f}", m[k]) for k in ("speed_pct", "cadence_pct", "stride_pct")]
            + [_mark(g[k], m[k]) for k in ("knee_rmse_deg", "hip_rmse_deg")]
            + [f"{t['speed']:.2f} m/s, {t['cadence']:.0f} steps/min, {t['stride_length']:.2f} m"]
        )
    lines = [
        "Gait parameters from the keypoints (`evaluation.gait_parameters` of the tracked joints and of the truth, "
        "each with its own events; mean of the runs whose tracked heels give two strides per foot): speed, "
        "cadence and stride length as signed % of the truth's, and the RMSE over the normalised cycle between "
        "the mean sagittal knee and hip angle curves "
        f"(mean of the two sides).  Targets: |speed| ≤ {targets['speed_pct']:g} %, |cadence| ≤ "
        f"{targets['cadence_pct']:g} %, |stride| ≤ {targets['stride_pct']:g} %, knee ≤ {targets['knee_rmse_deg']:g}°, "
        f"hip ≤ {targets['hip_rmse_deg']:g}°.",
        "",
    ]
    if body:
        lines.append(common.md_table(body, head))
    if short:
        lines.append(("\n" if body else "") + f"Too few strides of each foot for the parameters: {', '.join(short)}.")
    return "\n".join(lines)


def cells_table(rows: list, by_tracker: bool) -> tuple:
    """The rows of the cells' table, each number marked against its target (`_mark`),
    and its header; a tracker column when ``by_tracker``.  -> (rows, header)."""
    head = (
        ["sequence", "view"]
        + (["tracker"] if by_tracker else [])
        + [
            "frames",
            "MPJPE (mm)",
            "GT-root (mm)",
            "ratio",
            "pelvis (mm)",
            "heading (°)",
            "turn max (°)",
            "scale found / true",
            "COCO−CSV max (mm) (seeds)",
        ]
    )
    body = []
    for r in rows:
        m = r["meets"]
        body.append(
            [r["sequence"], r["view"]]
            + ([r["tracker"].upper()] if by_tracker else [])
            + [
                str(r["n_frames"]),
                _mark(
                    f"{common.fmt(r['mpjpe_mm'], '.1f')} ± {common.fmt(r['mpjpe_std_mm'], '.1f')}", m.get("mpjpe_mm")
                ),
                f"{common.fmt(r['gt_root_mpjpe_mm'], '.1f')} ± {common.fmt(r['gt_root_mpjpe_std_mm'], '.1f')}",
                _mark(r["ratio"], m["mpjpe_ratio"], ".2f"),
                _mark(r["pelvis_mm"], m["pelvis_mm"], ".0f"),
                _mark(r["heading_deg"], m["heading_deg"]),
                _mark(r["heading_turn_max_deg"], m.get("heading_turn_max_deg")),
                f"{r['scale']:.3f} / {r['scale_true']:.3f} ({r['scale_error_pct']:+.1f} %)",
                _mark(r["coco_csv_max_mm"], m["coco_csv_mm"]) + f" ({common.fmt(r['seeds_max_mm'], '.0f')})",
            ]
        )
    return body, head


def scores_note(rows: list, ev: dict) -> str:
    """The paragraph under the table saying what each score is, with the turns of each
    sequence and the MPJPE from the COCO files."""
    turns = "; ".join(
        f"{r['sequence']}: {r['turn_frames']} turn frames (truth turns {r['truth_turn_deg']:+.0f}°, "
        f"at most {r['max_turn_rate_deg_s']:.0f}°/s)"
        for r in rows
        if r["view"] == rows[0]["view"] and r["tracker"] == rows[0]["tracker"]
    )
    coco = ", ".join(f"{r['sequence']}/{r['view']} {r['coco_mpjpe_mm']:.1f} mm" for r in rows)
    return (
        f"MPJPE: root-relative (pelvis aligned), all 15 joints, every frame, from the CSV.  GT-root: "
        f"`tracker.track_sequence` (root, limb lengths and first d postures from the truth) on the same "
        f"{ev['fps']:g} fps sequence, noise and joints, camera '{ev['baseline_camera']}', frames d..T−1.  Pelvis: "
        f"mean 3D error.  Heading: mean |θ − θ_true| between the hip lines' perpendiculars of the "
        f"estimated and the true joints (both swing with the pelvis at each step).  Turn max: the largest "
        f"over the frames whose truth heading, smoothed over {ev['turn_smooth_s']:g} s, turns faster than "
        f"{ev['turn_deg_s']:g}°/s ({turns}).  Scale: the body scale found (mean of runs) / the truth's body height "
        f"over the model body's.  COCO−CSV: the COCO file and the CSV of its content, both tracked with run 0's "
        f"key, largest per-frame mean joint distance (every frame, the initial search's d included); in brackets "
        f"the same distance "
        f"between the CSV's runs 0 and 1 (two seeds, '–' with one run): the tracker's own spread.  MPJPE from the "
        f"COCO file: {coco}."
    )


def timing_markdown(timing: dict) -> str:
    """Wall time of tracking per cell and the real-time factor (this machine)."""
    cells = timing.get("cells", [])
    if not cells:
        return ""
    rows = [
        [
            t["sequence"],
            t["view"],
            t["tracker"].upper(),
            common.fmt(t["video_s"], ".2f"),
            common.fmt(t["first_call_s"], ".1f"),
            common.fmt(t["second_call_s"], ".2f"),
            _mark(t["realtime"], None if t["realtime"] is None else t["realtime"] >= TARGETS["realtime"], ".2f"),
            common.fmt(t["gt_root_s"], ".1f"),
        ]
        for t in cells
    ]
    return "\n".join(
        [
            "Wall time of `world.track` on run 0's input: the first call (compiles) and a "
            "second call on the same input "
            "(compile excluded); real-time factor = seconds of video / seconds of the second call.  GT-root: the "
            "baseline's call, all runs at once, compile included.",
            "",
            common.md_table(
                rows,
                [
                    "sequence",
                    "view",
                    "tracker",
                    "video (s)",
                    "first call (s)",
                    "second call (s)",
                    f"real-time factor (≥ {TARGETS['realtime']:g})",
                    "GT-root (s)",
                ],
            ),
        ]
    )
