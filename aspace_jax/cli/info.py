"""``aspace-jax info FILE…``: frames, fps, duration, walking cycles and limb lengths of
motion files (.amc with its ASF, .bvh), or of catalogued trial ids such as 16_15."""

from __future__ import annotations

from pathlib import Path

from aspace_jax.cli._common import add_shared_args, print_json, warn


def register(subparsers):
    p = subparsers.add_parser("info", help="summarise motion-capture files (frames, fps, cycles, limb lengths)")
    p.add_argument("files", nargs="+", metavar="FILE", help=".amc or .bvh file, or a CMU trial id (16_15)")
    p.add_argument("--skeleton", help="ASF skeleton for .amc files (default: <subject>.asf beside the file)")
    add_shared_args(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from aspace_jax import body, datasets
    from aspace_jax.mocap import asf_amc

    paths = [datasets.motion_path(f, args.data) for f in args.files]
    if args.skeleton:  # checked before a warning about whose skeleton it is
        skel = Path(args.skeleton)
        if skel.is_dir():
            raise ValueError(f"--skeleton {skel}: is a directory, not an ASF skeleton file")
        if not skel.is_file():
            raise FileNotFoundError(f"--skeleton {skel}: no such ASF skeleton file")
        for path in paths:
            if (msg := asf_amc.subject_mismatch(path, args.skeleton)) is not None:
                warn(args, msg)
    summaries = [datasets.motion_summary(path, args.skeleton) for path in paths]
    for s in summaries:
        print(f"{s['file']}")
        print(f"  frames {s['frames']}  fps {s['fps']:g}  duration {s['duration_s']:.2f} s  cycles {s['cycles']}")
    print()
    width = max(len(s["name"]) for s in summaries) + 2
    print("limb lengths (mm)")
    print("limb".ljust(10) + "".join(s["name"].rjust(width) for s in summaries))
    for limb in body.LIMB_NAMES:
        print(limb.ljust(10) + "".join(f"{s['limb_lengths_mm'][limb]:{width}.1f}" for s in summaries))
    if args.json:
        print_json({"files": summaries})
    return 0
