"""``aspace-jax info FILE…``: frames, fps, duration, walking cycles and limb lengths of
motion files (.amc with its ASF, .bvh), or of catalogued trial ids such as 16_15."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def register(subparsers):
    p = subparsers.add_parser("info", help="summarise motion-capture files (frames, fps, cycles, limb lengths)")
    p.add_argument("files", nargs="+", metavar="FILE", help=".amc or .bvh file, or a CMU trial id (16_15)")
    p.add_argument("--skeleton", help="ASF skeleton for .amc files (default: <subject>.asf beside the file)")
    p.add_argument("--data", help="data folder for trial ids (default: $ASPACE_DATA or ../shared/data)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.set_defaults(func=run)


def _resolve(name: str, data: str | None) -> Path:
    from ..data import data_dir
    from ..mocap import catalogue

    p = Path(name)
    if p.suffix or p.exists():
        return p
    return catalogue.trial_path(data_dir(data), name)  # raises on a malformed trial id


def summarise(path, skeleton=None) -> dict:
    """Summary of one motion file: frames, fps, duration_s, cycles, limb lengths (mm)."""
    from .. import body, mocap

    m = mocap.load(path, skeleton)
    cyc = mocap.cycles(m)
    lengths = np.asarray(body.limb_lengths(m.joints)) * 1000.0
    return {
        "file": str(path),
        "name": m.name,
        "frames": int(m.joints.shape[0]),
        "fps": float(m.fps),
        "duration_s": float(m.joints.shape[0] / m.fps),
        "cycles": len(cyc),
        "cycle_frames": [list(c) for c in cyc],
        "limb_lengths_mm": {n: round(float(v), 2) for n, v in zip(body.LIMB_NAMES, lengths)},
    }


def run(args) -> int:
    from .. import body

    summaries = [summarise(_resolve(f, args.data), args.skeleton) for f in args.files]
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
        print(json.dumps({"files": summaries}))
    return 0
