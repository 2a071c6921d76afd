"""Frames where the motion prior does not fit what is observed ("this is not my action").

A tracker always returns an estimate, also when the person does something the model
was never trained on (a walking model on a jump or a run): the particles follow the
evidence as far as the prior lets them and the numbers look plausible.  Two signs in
the tracker's own per-frame output (`tracker.StepOutput`) say when that happens:

- the fit: the likelihood of eq. 5.10 is exp(−γ · the distances in metres summed over
  the P observed points), so D_t = −log_lik_t / (γ P) is the distance per point in
  metres that the particles' average fit implies.  It depends on the view and on the
  observed joints, so it is compared with D_ref, the same quantity when the tracker
  follows the model's own mean performance(s) in the same view, joints and settings
  (`reference`): a frame is flagged when its trailing mean over ``window_s`` exceeds
  ``ratio`` · D_ref;
- the posture filter (PFT): the share of slots still rejected at the redraw bound
  (`StepOutput.hit_bound`), trailing mean above ``hit``: the evidence pulls every
  particle out of the learnt band.

D_ref is measured with the mean of the distances in place of their sum, whatever the
tracker uses.  The sum, P times sharper, fits the noise-free mean performance to within
the particles' spread, the more so the more points are seen, while a real person's fit
is held up by its own distance from the aSpace: a ratio to that D_ref grew with the
number of points and no single ratio separated walks from jumps.  With the mean the
reference moves with the view and the joints as the walks do.

The defaults (`RATIO`, `HIT`, `WINDOW_S`) were set on CMU walks of people in and out of
the training set (straight, veering and slow walks) against jumps and runs, in both
views and with 3 and 15 joints.  A walk that veers without a model of the veer is
flagged too: there the prior does not fit either.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax.core import aspace as aspace_mod
from aspace_jax.core import body
from aspace_jax.io import mocap
from aspace_jax.prior import action_model, combined
from aspace_jax.tracker import TrackerConfig, TrackerParams, track_sequence

RATIO = 13.0
HIT = 0.05
WINDOW_S = 0.25


class MisfitConfig(NamedTuple):
    """Thresholds of `flags`: ratio (× D_ref), hit (share of slots at the bound),
    window_s (seconds of the trailing mean)."""

    ratio: float = RATIO
    hit: float = HIT
    window_s: float = WINDOW_S


class Reference(NamedTuple):
    """distance: () D_ref in metres, the median implied fit distance when the tracker
    follows the model's own mean performance(s) (`reference`)."""

    distance: float


def implied_distance(log_lik, gamma, points=1):
    """D = −log_lik / (γ · points): the fit distance per point in metres implied by
    eq. 5.10 summed over ``points`` observed points (1 for the mean).  (…,T) -> (…,T)."""
    return -jnp.asarray(log_lik) / (jnp.asarray(gamma) * points)


def points_of(config, joint_ids=None) -> int:
    """The P of `implied_distance` for a tracker config and observed joint set: the
    number of joints when the likelihood sums over them, else 1."""
    if config is not None and getattr(config, "reduction", "sum") == "mean":
        return 1
    return body.N_JOINTS if joint_ids is None else len(joint_ids)


def trailing_mean(x, n: int):
    """Mean of the last min(t+1, n) values along the last axis.  (…,T) -> (…,T)."""
    x = jnp.asarray(x, jnp.result_type(float))
    n = max(1, int(n))
    c = jnp.cumsum(x, axis=-1)
    pad = jnp.concatenate([jnp.zeros(x.shape[:-1] + (1,), x.dtype), c], axis=-1)  # pad[t] = Σ_{<t}
    T = x.shape[-1]
    t = jnp.arange(T)
    lo = jnp.maximum(t + 1 - n, 0)
    return (c - jnp.take(pad, lo, axis=-1)) / (t + 1 - lo).astype(x.dtype)


def flags(outputs, reference: Reference, gamma, fps: float, config: MisfitConfig = MisfitConfig(), points=1):
    """Per-frame "the prior does not fit" flags of a tracker's outputs.

    outputs: StepOutput with leaves (…,T) (log_lik, hit_bound); reference: `Reference`
    of the same view, joints and settings; gamma: the likelihood's γ (1/m); fps: the
    frame rate (the trailing window is window_s·fps frames); points: the observed points
    the likelihood sums over (`points_of`).  -> (…,T) bool.
    Frames with nothing observed (log_lik 0) count as fitting."""
    n = int(round(float(config.window_s) * float(fps)))
    D = trailing_mean(implied_distance(outputs.log_lik, gamma, points), n)
    H = trailing_mean(outputs.hit_bound, n)
    ref = max(float(reference.distance), 1e-6)
    return (D > float(config.ratio) * ref) | (H > float(config.hit))


def flagged_frames(outputs, reference: Reference, gamma, fps: float, config: MisfitConfig = MisfitConfig(), points=1):
    """The frames of several runs that at least half the runs flag (`flags`).
    outputs: StepOutput with leaves (R,T) (or (T,) for one run).  -> (T,) bool."""
    fl = np.asarray(flags(outputs, reference, gamma, fps, config, points))
    return fl.reshape(-1, fl.shape[-1]).mean(axis=0) >= 0.5


def mean_performances(model, cycles: int = 3, speed: float = 1.3) -> list:
    """The model's mean performance of each action as a joint sequence: Ψ̄ reconstructed
    (§5.4), ``cycles`` times over for a cyclic action, with the model's limb lengths and
    the pelvis moving at ``speed`` m/s, in its performance frame.  -> list of (T,15,3)."""

    if model.lengths is None:
        raise ValueError("model: has no limb lengths (trained before they were stored); retrain it")
    fps = float(model.fps) if model.fps is not None else action_model.DEFAULT_FPS
    out = []
    for m in combined.split(model):
        x = np.asarray(m.mean)
        if bool(m.cyclic):
            x = np.tile(x, (int(cycles), 1))
        psi = np.asarray(aspace_mod.reconstruct(model.space, jnp.asarray(x)))
        t = np.arange(len(psi)) / fps
        roots = np.stack([speed * t, np.zeros_like(t), np.zeros_like(t)], -1)
        out.append(mocap.to_performance_frame(np.asarray(body.forward(psi, np.asarray(model.lengths), roots))))
    return out


def reference(key, model, camera="lateral", joint_ids=None, config=None, params=None, runs: int = 3) -> Reference:
    """D_ref: track the model's mean performance of every action (`mean_performances`)
    with the same camera kind, joints and parameters as the sequence to check, and the
    same config but for the likelihood's ``reduction``, which is the mean of the
    distances (module docstring), and take the median of D over all frames and runs.
    -> Reference."""

    config = (config or TrackerConfig.defaults()).replace(reduction="mean")
    params = params or TrackerParams.defaults()
    ds = []
    for k, joints in zip(jax.random.split(key, model.n_actions), mean_performances(model)):
        res = track_sequence(k, model, joints, camera, joint_ids, config, params, runs=runs)
        ds.append(np.asarray(implied_distance(res.outputs.log_lik, params.gamma, points_of(config, joint_ids))).ravel())
    return Reference(distance=float(np.median(np.concatenate(ds))))


def check(
    key, model, result, fps: float, camera="lateral", joint_ids=None, config=None, params=None, runs: int = 3
) -> dict:
    """Where the prior does not fit a tracked sequence: D_ref (`reference`, ``runs``
    runs with the same camera kind, joints, config and parameters) and the frames that
    at least half of the result's runs flag (`flagged_frames`).  result: a
    `tracker.TrackResult`.  -> {misfit_frames: share of the tracked frames flagged,
    misfit_reference_mm: D_ref in mm, flagged: (K,) indices into the sequence}."""

    params = params if params is not None else TrackerParams.defaults()
    ref = reference(key, model, camera, joint_ids, config, params, runs=runs)
    flagged = flagged_frames(result.outputs, ref, params.gamma, fps=float(fps), points=points_of(config, joint_ids))
    return {
        "misfit_frames": float(flagged.mean()) if flagged.size else 0.0,
        "misfit_reference_mm": 1000.0 * float(ref.distance),
        "flagged": np.asarray(result.frames)[flagged],
    }
