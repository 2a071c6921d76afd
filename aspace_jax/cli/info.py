"""``aspace-jax info FILE…``: frames, fps, duration, walking cycles and limb lengths of
motion files (.amc with its ASF, .bvh, .trc, .c3d), or of catalogued trial ids such as
16_15; for BVH the detected naming convention, for marker files the marker set, and
for every file the units, up axis and the joints found and missing.  For action model
files (.npz): what the model holds (`model_file.describe`)."""

from __future__ import annotations

import numpy as np

from aspace_jax.cli._common import (
    add_motion_args,
    add_shared_args,
    check_skeleton,
    motion_options,
    print_json,
)
from aspace_jax.core import body
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.io import mocap
from aspace_jax.prior import model_file


def register(subparsers):
    p = subparsers.add_parser(
        "info",
        help="summarise motion-capture files (frames, fps, cycles, limb lengths, "
        "convention or marker set, units, joints found)",
    )
    p.add_argument(
        "files",
        nargs="+",
        metavar="FILE",
        help=".amc, .bvh, .trc or .c3d file, a CMU trial id (16_15), or an action model .npz",
    )
    add_motion_args(p)
    add_shared_args(p)
    p.set_defaults(func=run)


def summary(path, skeleton=None, **options) -> dict:
    """What one motion file holds: file, name, frames, fps, duration_s, cycles and their
    cycle_frames, limb_lengths_mm (per limb; None for a limb with a missing joint),
    format, convention, markerset, units, units_inferred, up, up_inferred,
    joints_found, joints_missing, methods (marker files), static."""

    pr = mocap.probe(path, skeleton, **options)
    try:
        m = pr.motion._replace(joints=mocap.to_performance_frame(pr.motion.joints))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    cyc = mocap.cycles(m)
    v = np.asarray(m.joints)[:, body.LIMB_END] - np.asarray(m.joints)[:, body.LIMB_START]
    n = np.linalg.norm(v, axis=-1)
    lengths = {}
    for i, limb in enumerate(body.LIMB_NAMES):
        ok = np.isfinite(n[:, i])
        lengths[limb] = round(float(n[ok, i].mean()) * 1000.0, 2) if ok.any() else None
    return {
        "file": str(path),
        "name": m.name,
        "frames": int(m.joints.shape[0]),
        "fps": float(m.fps),
        "duration_s": float(m.joints.shape[0] / m.fps),
        "cycles": len(cyc),
        "cycle_frames": [list(c) for c in cyc],
        "limb_lengths_mm": lengths,
        "format": pr.format,
        "convention": pr.convention,
        "markerset": pr.markerset,
        "units": pr.units,
        "units_inferred": pr.units_inferred,
        "up": pr.up,
        "up_inferred": pr.up_inferred,
        "joints_found": list(pr.found),
        "joints_missing": list(pr.missing),
        "methods": pr.methods,
        "static": pr.static,
    }


def run_models(args) -> int:
    """``info MODEL.npz …``: what each action model holds (`model_file.describe`)."""
    if not all(str(f).lower().endswith(".npz") for f in args.files):
        raise ValueError("files: give either model files (.npz) or motion files, not both")
    described = []
    for f in args.files:
        d = {"file": str(f), **model_file.describe(model_file.load(f))}
        described.append(d)
        acts = ", ".join(f"{a['name'] or '(one action)'} F={a['frames']} dims={a['dims']}" for a in d["actions"])
        fps = "unknown" if d["fps"] is None else f"{d['fps']:g}"
        print(f"{f}\n  action model: {acts}")
        print(
            f"  b {d['b']}  F {d['F']}  d {d['d']}  fps {fps}  aSpace keeps {100 * d['explained']:.1f} % of the "
            f"variance  person prior {'yes' if d['person_prior'] else 'no'}"
        )
        if d["limb_lengths_mm"]:
            print(
                "  limb lengths mm (fraction of the leg): "
                + ", ".join(
                    f"{n} {d['limb_lengths_mm'][n]:.0f} ({d['limb_proportions'][n]:.2f})" for n in body.LIMB_NAMES
                )
            )
    if args.json:
        print_json({"models": described})
    return 0


def run(args) -> int:

    if any(str(f).lower().endswith(".npz") for f in args.files):
        return run_models(args)
    paths = [datasets.motion_path(f, args.data) for f in args.files]
    check_skeleton(args, paths)
    options = motion_options(args, paths)
    summaries = [summary(path, **datasets.load_options(path, options)) for path in paths]
    for s in summaries:
        print(f"{s['file']}")
        print(f"  frames {s['frames']}  fps {s['fps']:g}  duration {s['duration_s']:.2f} s  cycles {s['cycles']}")
        inferred = {True: " (inferred)", False: ""}
        what = (f"convention {s['convention']}  " if s["convention"] else "") + (
            f"marker set {s['markerset']}  " if s["markerset"] else ""
        )
        print(
            f"  {s['format']}  {what}units {s['units']}{inferred[s['units_inferred']]}  "
            f"up {s['up']}{inferred[s['up_inferred']]}"
        )
        print(f"  joints found {len(s['joints_found'])}: {', '.join(s['joints_found'])}")
        print(f"  joints missing {len(s['joints_missing'])}: {', '.join(s['joints_missing']) or '-'}")
        if s["static"]:
            print(f"  static trial {s['static']}")
        for joint, how in s["methods"].items():
            print(f"    {joint}: {how}")
    print()
    width = max(len(s["name"]) for s in summaries) + 2
    print("limb lengths (mm)")
    print("limb".ljust(10) + "".join(s["name"].rjust(width) for s in summaries))
    for limb in body.LIMB_NAMES:
        cells = [s["limb_lengths_mm"][limb] for s in summaries]
        print(limb.ljust(10) + "".join("-".rjust(width) if c is None else f"{c:{width}.1f}" for c in cells))
    if args.json:
        print_json({"files": summaries})
    return 0
