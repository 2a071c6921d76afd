"""``aspace-jax detect VIDEO -o KEYPOINTS.json``: 2D keypoints from a video by MediaPipe
Pose (`io.keypoints.detect`), written as the COCO file ``track --keypoints`` reads, with
the video's size and rate.  MediaPipe runs in a Python of its own (``--python``, or
``$ASPACE_JAX_DETECT_PYTHON``; ``make video-env`` makes one)."""

from __future__ import annotations

import numpy as np

from aspace_jax.cli._common import add_shared_args, emit, table, warn
from aspace_jax.io.keypoints import detect


def register(sub) -> None:
    p = sub.add_parser(
        "detect",
        help="2D keypoints from a video (MediaPipe Pose), as the COCO file 'track --keypoints' reads",
    )
    p.add_argument("video", metavar="VIDEO", help="a video file OpenCV reads (.avi, .mp4, ...)")
    add_shared_args(p, output=("KEYPOINTS.json", "the COCO keypoint file to write"))
    p.add_argument(
        "--python",
        metavar="PATH",
        default=None,
        help=f"the Python that has mediapipe 0.10.21 (default: ${detect.ENV}, else this one if it has it)",
    )
    p.add_argument(
        "--landmarks", metavar="JSON", default=None, help="also write the detector's 33 landmarks, image and world"
    )
    p.add_argument(
        "--min-visibility", type=float, default=0.0, help="keypoints below this visibility are missing (default 0)"
    )
    p.add_argument(
        "--min-confidence", type=float, default=0.5, help="MediaPipe's detection and tracking confidence (default 0.5)"
    )
    p.set_defaults(func=run)


def run(args) -> int:
    if not 0.0 <= args.min_visibility <= 1.0:
        raise ValueError(f"--min-visibility: expected a number in [0, 1], got {args.min_visibility}")
    if not 0.0 < args.min_confidence <= 1.0:
        raise ValueError(f"--min-confidence: expected a number in (0, 1], got {args.min_confidence}")
    det = detect.run_detector(args.video, args.python, min_confidence=args.min_confidence)
    detect.write_keypoints(args.output, det, args.min_visibility)
    if args.landmarks:
        detect.write_detection(args.landmarks, det)
    found = np.isfinite(det.image[:, 0, 0])
    if not found.all():
        idx = np.flatnonzero(found)
        warn(args, f"no person in {int((~found).sum())} of {found.size} frames (found in frames {idx[0]}-{idx[-1]})")
    vis = det.image[found][..., 2]
    summary = {
        "video": det.source,
        "output": str(args.output),
        "frames": int(found.size),
        "frames_with_person": int(found.sum()),
        "fps": det.fps,
        "image_size": list(det.image_size),
        "mean_visibility": float(vis.mean()),
        "detector": det.detector,
    }
    rows = [[k, v if not isinstance(v, list) else "x".join(f"{x:g}" for x in v)] for k, v in summary.items()]
    emit(args, summary, table(rows, ["", ""], floatfmt=".3g"))
    return 0
