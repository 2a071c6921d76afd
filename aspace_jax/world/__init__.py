"""Tracking in the world without ground truth: root, heading, body size and limb
proportions estimated from 2D keypoints and a calibrated camera.

The thesis's experiment (`tracker.track_sequence`) takes the root position, the
heading, the limb lengths and the first d postures from the ground truth; here none of
them is given:

- the world (`geometry`): metres, Y up, the floor y = 0, the camera calibrated in that
  frame (X_c = R X + t); the body: first the model's mean limb lengths times a scale s,
  given by the person's height or found by the start search, then its proportions
  estimated as the track goes (`proportions`);
- the global pose of each particle (`dynamics`): pelvis ground position (x, z), heading
  θ, turn rate ω and speed v, moved by a constant-velocity unicycle model;
- floor contact resolves monocular depth: the lower heel of each posture stands on the
  floor, which sets the pelvis height, so a body placed too near or too far lands its
  feet at the wrong image rows;
- the likelihood (`keypoint_likelihood`): eq. 5.10 with the keypoints' confidences as
  weights, −γ · (z_pelvis / f) · Σ_j c_j ‖x_j − x̂_j‖ / Σ_j c_j (the mean by default,
  the sum on request);
- the start (`search`): every phase of Ψ̄ × heading × depth (× scale) scored on the
  first frames, the best hypothesis giving the first d postures and the particles'
  global pose;
- the output (`pipeline`): the model resampled to the input's frame rate, the posture
  tracker's proposal at ``config.rates``' playback paces, frame t read ``lag_s``
  seconds later from each particle's remembered path (fixed-lag smoothing);
- files (`files`): a keypoint record and camera spec in, JSON and CSV out, the JSON read
  back (`read_json`);
- the fit (`fit`): each frame's implied fit distance and the frames where the skeleton
  has left the person (`keypoint_fit`);
- the person (`person_offset`, `proportions`): the person's static posture offset and
  limb proportions estimated online from the keypoints (`track(..., person=,
  proportions=)`: the proportions by default, the offset when asked);
- the results (`results`): `WorldResult` (`track`) and `WorldTrack` (`track_arrays`);
- the image fit (`image_fit`): a track's joints, pelvis path, body scale and limb
  proportions fitted, after the filter, to the keypoints across the line of sight
  (`image_fit.fit`; by default in `track_keypoints` and ``track --keypoints``, not in
  `track`).
"""

from aspace_jax.world import image_fit, person_offset, proportions
from aspace_jax.world.dynamics import (
    GLOBAL_KEYS,
    LAG_KEYS,
    advance_global_pose,
    lag_frames,
    lagged_estimate,
    proposal,
)
from aspace_jax.world.files import json_floats, read_json, result_dict, track_keypoints, write_csv, write_json
from aspace_jax.world.fit import Fit, flagged_runs, keypoint_fit
from aspace_jax.world.geometry import body_height, heading_matrix, world_joints
from aspace_jax.world.image_fit import ImageFitConfig, fit_joints
from aspace_jax.world.keypoint_likelihood import REDUCTION, likelihood, weighted_log_lik
from aspace_jax.world.pipeline import track, track_arrays
from aspace_jax.world.proportions import ProportionsConfig
from aspace_jax.world.results import WorldResult, WorldTrack
from aspace_jax.world.search import Search, edge_notes, hypotheses, initial_search
from aspace_jax.world.state import WorldObservation, WorldParams

__all__ = [
    "GLOBAL_KEYS",
    "LAG_KEYS",
    "advance_global_pose",
    "lag_frames",
    "lagged_estimate",
    "proposal",
    "json_floats",
    "read_json",
    "result_dict",
    "track_keypoints",
    "write_csv",
    "write_json",
    "Fit",
    "flagged_runs",
    "keypoint_fit",
    "body_height",
    "heading_matrix",
    "world_joints",
    "ImageFitConfig",
    "fit_joints",
    "image_fit",
    "REDUCTION",
    "likelihood",
    "weighted_log_lik",
    "WorldResult",
    "WorldTrack",
    "track",
    "track_arrays",
    "Search",
    "edge_notes",
    "hypotheses",
    "initial_search",
    "WorldObservation",
    "WorldParams",
    "person_offset",
    "proportions",
    "ProportionsConfig",
]
