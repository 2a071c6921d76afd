"""Run MediaPipe Pose on a video: the script `detect` starts in the detector's Python.

MediaPipe 0.10.21 pins numpy below 2, which the JAX this package uses cannot share an
environment with, so the detector runs in an interpreter of its own (`detect`): this
file is run there as a script, by path, and imports nothing of ``aspace_jax``; only the
standard library, numpy, OpenCV and MediaPipe.

    python mediapipe_pose.py VIDEO OUT.json [--complexity 1] [--min-confidence 0.5]

It reads the video frame by frame (OpenCV) and runs the legacy
``mediapipe.solutions.pose.Pose`` in video mode (``static_image_mode=False``: the
person found once is tracked from frame to frame), ``model_complexity=1``, whose model
ships inside the wheel (0 and 2 are downloaded at first use, which fails offline).
OUT.json holds the video's size, rate and frame count, and per frame either null (no
person) or the 33 BlazePose landmarks as [x, y, visibility] in pixels (x right, y
down) and as world [x, y, z] in metres (origin between the hips, y down, MediaPipe's
own 3D estimate).
"""

from __future__ import annotations

import argparse
import json
import sys


def detect(video: str, complexity: int = 1, min_confidence: float = 0.5) -> dict:
    """The landmarks of every frame of ``video`` (module docstring for the layout)."""
    # optional dependencies, present only in the detector's environment
    import cv2
    import mediapipe as mp

    cap = cv2.VideoCapture(video)
    if not cap.isOpened():
        raise ValueError(f"{video}: OpenCV cannot open the video")
    fps = float(cap.get(cv2.CAP_PROP_FPS))
    width, height = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    if not (fps > 0 and width > 0 and height > 0):
        raise ValueError(f"{video}: OpenCV gives no frame rate or size ({fps:g} fps, {width}x{height})")
    image, world = [], []
    with mp.solutions.pose.Pose(
        static_image_mode=False,
        model_complexity=complexity,
        min_detection_confidence=min_confidence,
        min_tracking_confidence=min_confidence,
    ) as pose:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            res = pose.process(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
            if res.pose_landmarks is None:
                image.append(None)
                world.append(None)
                continue
            image.append([[lm.x * width, lm.y * height, lm.visibility] for lm in res.pose_landmarks.landmark])
            world.append([[lm.x, lm.y, lm.z] for lm in res.pose_world_landmarks.landmark])
    cap.release()
    if not image:
        raise ValueError(f"{video}: no frame could be read")
    return {
        "video": video,
        "fps": fps,
        "width": width,
        "height": height,
        "frames": len(image),
        "detector": f"mediapipe {mp.__version__} pose, model_complexity={complexity}",
        "image": image,
        "world": world,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("video")
    ap.add_argument("out")
    ap.add_argument("--complexity", type=int, default=1)
    ap.add_argument("--min-confidence", type=float, default=0.5)
    args = ap.parse_args(argv)
    try:
        out = detect(args.video, args.complexity, args.min_confidence)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    with open(args.out, "w") as fh:
        json.dump(out, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
