"""The thesis's tracking experiment on one ground-truth sequence (§6.3.4): `protocol`
checks the sequence and derives what is tracked (observations of the projected ground
truth, its root and limb lengths, its first d postures), `track_sequence` tracks it with
the default tracker (`batch.batch_outputs`) and `track_result` scores the runs.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax.core import aspace as aspace_mod
from aspace_jax.core import body
from aspace_jax.core import camera as camera_mod
from aspace_jax.core.metrics import RunSummary, joint_error_mm, summarise_runs
from aspace_jax.prior.action_model import ActionModel
from aspace_jax.tracker import batch
from aspace_jax.tracker import observations as observations_mod
from aspace_jax.tracker.filter import build
from aspace_jax.tracker.state import Context, Observation, StepOutput, TrackerConfig, TrackerParams


class TrackResult(NamedTuple):
    """Output of `track_sequence` (NumPy arrays).

    frames: (T′,) indices into the ground truth of the tracked frames (d..T−1);
    estimates: (R,T′,b); joints: (R,T′,15,3) m; errors: (R,T′) mm (eq. 6.1);
    outputs: the full StepOutput (R,T′,…); summary: Table 6.3 row (RunSummary);
    camera: the Camera used.
    """

    frames: np.ndarray
    estimates: np.ndarray
    joints: np.ndarray
    errors: np.ndarray
    outputs: StepOutput
    summary: RunSummary
    camera: camera_mod.Camera


class ProtocolInputs(NamedTuple):
    """The inputs of the thesis's tracking experiment on one ground-truth sequence
    (§6.3.4), as `protocol` derives them.

    gt: (T,15,3) the ground truth (the model's dtype; a missing joint NaN); camera: the Camera;
    initial_postures: (d,b) its first d postures in the aSpace; observations /
    contexts: frames d..T−1 (leading T−d axis); keys: (R,) one key per run."""

    gt: jnp.ndarray
    camera: camera_mod.Camera
    initial_postures: jnp.ndarray
    observations: Observation
    contexts: Context
    keys: jnp.ndarray


def person_lengths(joints_gt, model_lengths=None) -> np.ndarray:
    """The tracked person's limb lengths from a ground truth that may miss joints.

    joints_gt (T,15,3) m, a missing joint NaN; model_lengths: (12,) the model's mean
    training proportions (`ActionModel.lengths`).  Each limb is the mean of its length
    over the frames where both its joints are present.  A limb missing in every frame
    (neck→head when no marker gives the head) is the model's length scaled to the
    person: model_lengths[l] · Σ_known person / Σ_known model, over the limbs the ground
    truth does give (the person is taken to have the training bodies' proportions, at
    their own size).  Only what the tracker draws depends on such a limb (its joints
    are never observed nor scored).  -> (12,) float64.  ValueError when a limb is
    missing and the model has no lengths, or when no limb is present at all."""
    g = np.asarray(joints_gt, np.float64)
    n = np.linalg.norm(g[:, body.LIMB_END] - g[:, body.LIMB_START], axis=-1)  # (T,12)
    ok = np.isfinite(n)
    have = ok.any(axis=0)
    if not have.any():
        raise ValueError("joints_gt: no limb has both its joints in any frame (no limb length to track with)")
    lengths = np.where(have, np.where(ok, n, 0.0).sum(axis=0) / np.maximum(ok.sum(axis=0), 1), np.nan)
    if have.all():
        return lengths
    lost = [body.LIMB_NAMES[i] for i in np.flatnonzero(~have)]
    if model_lengths is None:
        raise ValueError(
            f"joints_gt: limb(s) {', '.join(lost)} missing in every frame and the model has no "
            "limb lengths to take them from (trained before they were stored); retrain it"
        )
    ref = np.asarray(model_lengths, np.float64)
    scale = lengths[have].sum() / ref[have].sum()
    return np.where(have, lengths, scale * ref)


def partial_project(space, psi):
    """Postures into the aSpace when some direction cosines are missing (NaN): for
    each posture, the least-squares coordinates x of its present components,
    argmin ‖U_k x − (ψ_k − ψ̄_k)‖ over the rows k it has (eq. 4.8 restricted to them;
    with every component present it is eq. 4.8, as U is orthonormal).
    space: ASpace; psi (M,36) -> (M,b) float64."""
    psi = np.asarray(psi, np.float64)
    mean, basis = np.asarray(space.mean, np.float64), np.asarray(space.basis, np.float64)
    out = np.empty((psi.shape[0], basis.shape[1]))
    for i, row in enumerate(psi):
        k = np.isfinite(row)
        out[i] = np.linalg.lstsq(basis[k], row[k] - mean[k], rcond=None)[0]
    return out


def check_ground_truth(g: np.ndarray, d: int):
    """Check a ground-truth sequence g for `protocol`: shape (T,15,3) with T > d, and
    missing joints (if any) NaN in all three coordinates, the pelvis present in every
    frame.  -> None when every joint is present, else present (T,15) bool.
    ValueError naming joints_gt."""
    if g.ndim != 3 or g.shape[1:] != (body.N_JOINTS, 3):
        raise ValueError(f"joints_gt: expected shape (T, {body.N_JOINTS}, 3), got {tuple(g.shape)}")
    if g.shape[0] <= d:
        raise ValueError(f"joints_gt: need more than d={d} frames to track, got {g.shape[0]}")
    if np.all(np.isfinite(g)):
        return None
    if np.isinf(g).any():
        raise ValueError("joints_gt: contains inf (a missing joint is NaN; inf is no position)")
    present = np.isfinite(g).all(axis=-1)  # (T,15)
    # a joint is missing as a whole: a NaN in one coordinate only is damage, not absence
    partial = np.isnan(g).any(axis=-1) & ~np.isnan(g).all(axis=-1)
    if partial.any():
        t, j = np.argwhere(partial)[0]
        raise ValueError(
            f"joints_gt: joint {body.JOINTS[j]} of frame {t} has a NaN coordinate beside finite "
            "ones (a missing joint is NaN in all three)"
        )
    if not present[:, body.PELVIS].all():
        frames = np.flatnonzero(~present[:, body.PELVIS])
        raise ValueError(
            f"joints_gt: the pelvis is missing in {len(frames)} frame(s) (first {frames[0]}); "
            "the protocol takes the root and the camera from it"
        )
    return present


def protocol(
    key,
    model: ActionModel,
    joints_gt,
    camera="lateral",
    joint_ids=None,
    config: TrackerConfig | None = None,
    params: TrackerParams | None = None,
    runs: int = 30,
    noise_px: float = 0.0,
) -> ProtocolInputs:
    """Check a ground-truth sequence and derive what the thesis's experiment tracks
    (arguments as `track_sequence`): 2D observations are the projected ground truth (+
    optional pixel noise), root and limb lengths come from the ground truth, the first d
    postures (projected into the aSpace) initialise the tracker.  -> ProtocolInputs.

    Missing joints (NaN in joints_gt: a marker set without head markers) are never
    observed (their mask is False), the limb lengths are `person_lengths`, the first
    postures `partial_project`ions of the limbs present, and the error counts only the
    joints present (`metrics.joint_error_mm`).  The pelvis gives the root and the
    camera, so it must be present in every frame (`check_ground_truth`).  Complete
    ground truth takes exactly the thesis's path."""
    config = config or TrackerConfig.defaults()
    params = params or TrackerParams.defaults()
    gt = jnp.asarray(joints_gt)
    d = int(config.d)
    g = np.asarray(gt)
    present = check_ground_truth(g, d)
    build(model, config, params)  # checks the config against the model
    for name in ("alpha", "gamma", "k", "noise_scale"):
        v = np.asarray(getattr(params, name))
        if not np.all(v > 0):
            raise ValueError(f"params.{name}: expected a positive value, got {v}")
    dtype = model.mean.dtype
    gt = gt.astype(dtype)
    roots = gt[:, body.PELVIS]
    if isinstance(camera, str):
        camera = camera_mod.viewpoint(camera, np.asarray(roots))
    camera = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), camera)
    k_obs, k_runs = jax.random.split(key)
    observations = observations_mod.observe(camera, gt[d:], joint_ids, bool(config.unlabeled), noise_px, k_obs)
    if present is None:
        initial = aspace_mod.project(model.space, body.directions(gt[:d]))
        lengths = body.limb_lengths(gt)
    else:
        # a missing joint is never observed: its mask is False (its projection is NaN
        # too, which `likelihood.valid_mask` would drop as well; the mask says it)
        seen = jnp.asarray(present[d:])
        if bool(config.unlabeled):
            ids = tuple(range(body.N_JOINTS)) if joint_ids is None else tuple(int(j) for j in joint_ids)
            seen = seen[:, jnp.asarray(ids)]
        observations = observations._replace(mask=observations.mask & seen)
        initial = jnp.asarray(partial_project(model.space, np.asarray(body.directions(gt[:d]))), dtype)
        lengths = jnp.asarray(person_lengths(g, model.lengths), dtype)
    return ProtocolInputs(
        gt=gt,
        camera=camera,
        initial_postures=initial,
        observations=observations,
        contexts=observations_mod.make_contexts(camera, roots[d:], lengths),
        keys=jax.random.split(k_runs, int(runs)),
    )


def track_result(p: ProtocolInputs, outputs: StepOutput) -> TrackResult:
    """The TrackResult of the runs' outputs (R,T−d,…) on a `protocol`'s sequence."""
    d = p.gt.shape[0] - p.observations.mask.shape[0]
    errors = np.asarray(joint_error_mm(outputs.joints, p.gt[d:][None]))
    outs = jax.tree_util.tree_map(np.asarray, outputs)
    return TrackResult(
        frames=np.arange(d, p.gt.shape[0]),
        estimates=outs.estimate,
        joints=outs.joints,
        errors=errors,
        outputs=outs,
        summary=summarise_runs(errors, outs.joints),
        camera=p.camera,
    )


def track_sequence(
    key,
    model: ActionModel,
    joints_gt,
    camera="lateral",
    joint_ids=None,
    config: TrackerConfig | None = None,
    params: TrackerParams | None = None,
    runs: int = 30,
    noise_px: float = 0.0,
    devices=None,
) -> TrackResult:
    """The thesis's tracking experiment on one ground-truth sequence (§6.3.4).

    joints_gt: (T,15,3) in the performance frame (a joint no marker gives NaN, see
    `protocol`); camera: a Camera or 'lateral' /
    'frontal' (centred on the sequence's pelvis trajectory); joint_ids: the observed
    joints (default all; `body.JOINT_SETS['3']` for head, L wrist, L heel).
    The inputs are `protocol`'s; frames d..T−1 are tracked.  All `runs` runs go
    through one vmapped `run_batch` call, split over ``devices`` (`sharding.devices`;
    default the process-wide choice, else all devices) when there are several.
    """
    config = config or TrackerConfig.defaults()
    params = params or TrackerParams.defaults()
    p = protocol(key, model, joints_gt, camera, joint_ids, config, params, runs, noise_px)
    T = p.observations.mask.shape[0]
    obs, ctxs = observations_mod.pad_frames(p.observations, p.contexts)
    outs = batch.batch_outputs(p.keys, model, params, p.initial_postures, obs, ctxs, config, devices=devices)
    return track_result(p, _real_frames(outs, T))


@partial(jax.jit, static_argnums=1)
def _real_frames(outs, T: int):
    """The first T frames of each (R,T',…) output, in one program (slicing each leaf
    eagerly compiles one program per leaf and shape)."""
    return jax.tree_util.tree_map(lambda a: a[:, :T], outs)
