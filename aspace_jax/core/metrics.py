"""Tracking error (eq. 6.1) and summaries of repeated runs (Table 6.3)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax.core import body


@jax.jit
def joint_error_mm(est, gt):
    """Mean over the joints of the 3D Euclidean distance, in mm (eq. 6.1).

    est, gt: (…,15,3) in metres, broadcastable -> (…,) mm.  (The thesis calls it an
    'average squared distance' but writes the plain norm; the norm is used.)  Only the
    joints whose ground truth is finite count (a marker set without head markers has no
    head to score against): the mean is over those; a frame with none is NaN.  An
    estimate that is NaN where the ground truth is finite still gives NaN, so a tracker
    that fails is never hidden.  With complete ground truth this is the plain mean over
    the 15 joints, to the bit.
    """
    gt = jnp.asarray(gt)
    scored = jnp.all(jnp.isfinite(gt), axis=-1)  # (…,15)
    d = jnp.linalg.norm(jnp.asarray(est) - jnp.where(scored[..., None], gt, 0.0), axis=-1)
    d, scored = jnp.broadcast_arrays(d, scored)
    # the mean over all joints with the unscored ones zeroed, rescaled by J / (scored
    # joints): that factor is exactly 1 for complete data, so the value is jnp.mean's to
    # the bit (a division by the count itself rounds differently from XLA's division by a
    # constant)
    count = jnp.sum(scored, axis=-1).astype(d.dtype)
    return 1000.0 * (jnp.mean(jnp.where(scored, d, 0.0), axis=-1) * (d.shape[-1] / count))


def joint_error_mm_f64(est, gt) -> np.ndarray:
    """`joint_error_mm` in float64 whatever JAX's x64 setting, as a NumPy array: for
    scores computed on the host from float64 joints.  est, gt (…,15,3) m -> (…,) mm."""
    with jax.enable_x64(True):
        return np.asarray(joint_error_mm(np.asarray(est, float), np.asarray(gt, float)))


def root_relative(joints) -> np.ndarray:
    """Joints (…,15,3) moved so that the pelvis is at the origin, float64 on the host:
    the pose without its place (root-relative MPJPE)."""
    j = np.asarray(joints, float)
    return j - j[..., body.PELVIS : body.PELVIS + 1, :]


def scored_joints(gt) -> np.ndarray:
    """Which joints eq. 6.1 can score in a ground truth: gt (T,15,3) -> (15,) bool, True
    for a joint finite in at least one frame (`joint_error_mm` scores it there)."""
    return np.isfinite(np.asarray(gt)).all(axis=-1).any(axis=0)


class RunSummary(NamedTuple):
    """Table 6.3 for one experiment, in mm.

    mean/max/min/std: of the per-run mean errors over the R runs; estimate_std: the
    spread of the estimated postures across runs (see `estimate_std_mm`); runs: R.
    """

    mean: float
    max: float
    min: float
    std: float
    estimate_std: float
    runs: int

    def as_dict(self) -> dict:
        return {k: (int(v) if k == "runs" else float(v)) for k, v in self._asdict().items()}


def estimate_std_mm(joints) -> float:
    """Spread of the estimates across runs (Table 6.3, 'STD Estimate'), in mm.

    joints: (R,T,15,3) estimated joints of R runs of the same sequence.  For each frame,
    the eq. 6.1 distance between the estimates of every pair of runs (r < s); its
    standard deviation over the pairs; the mean of that over the frames.  0 for R < 2.
    """
    X = np.asarray(joints, dtype=np.float64)
    R = X.shape[0]
    if R < 2:
        return 0.0
    r, s = np.triu_indices(R, k=1)
    d = 1000.0 * np.linalg.norm(X[r] - X[s], axis=-1).mean(axis=-1)  # (pairs, T)
    return float(np.std(d, axis=0).mean())


def summarise_runs(errors, joints=None) -> RunSummary:
    """Table 6.3 summary of R runs.  errors (R,T) mm per run and frame; joints
    (R,T,15,3) the runs' estimates (for estimate_std; omitted -> NaN).

    The std is the population std (ddof=0) of the per-run mean errors.
    """
    e = np.asarray(errors, dtype=np.float64)
    if e.ndim == 1:
        e = e[None]
    per_run = e.mean(axis=1)
    return RunSummary(
        mean=float(per_run.mean()),
        max=float(per_run.max()),
        min=float(per_run.min()),
        std=float(per_run.std()),
        estimate_std=float("nan") if joints is None else estimate_std_mm(joints),
        runs=int(e.shape[0]),
    )
