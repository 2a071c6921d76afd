"""An action model at another frame rate (thesis §4.4's fields re-sampled in time): the
tracker follows a sequence at its own rate with a model learnt at another.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from aspace_jax.core import vectors
from aspace_jax.prior.action_model import ActionModel, directions
from aspace_jax.prior.combined import combine, split


def resample_rate(model: ActionModel, fps: float, d: int | None = None) -> ActionModel:
    """The model at another frame rate: Ψ̄ and σ_t re-sampled in time, v_t and Σ_t for
    the new step.

    fps: the new rate (the model's own is ``model.fps``; a model without one is refused);
    d: the new history length in frames (default: the same duration, d·fps/model.fps
    rounded, at least 3).  -> ActionModel with F′ = round(F·fps/model.fps) frames.

    Ψ̄ and σ_t are interpolated linearly (cyclically for a cyclic model) at F′ equally
    spaced phases of the same performance; v_t is eq. 4.27 on the new mean; one step at
    the new rate spans r = model.fps/fps old steps, and the one-step errors of eq.
    4.28 are treated as independent from step to step, so Σ′_t = r Σ_t (and the generic
    PF's constant-velocity errors, second differences, r³ as for integrated noise).
    The aSpace is unchanged.  A model at the asked rate is returned as is.
    """
    if model.fps is None:
        raise ValueError(
            "model: its frame rate is unknown (a model trained before frame rates were "
            "recorded); retrain it to track at another rate"
        )
    if model.segments is not None:
        parts = [resample_rate(m, fps, d) for m in split(model)]
        return combine(parts, model.action_names, model.segments.dims)._replace(
            generic_cov=parts[0].generic_cov, lengths=model.lengths
        )
    fps = float(fps)
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps: expected a positive frame rate, got {fps}")
    old = float(model.fps)
    d_old = int(model.d)
    if d is None:
        d = max(3, int(round(d_old * fps / old)))
    if abs(fps - old) < 1e-9 and d == d_old:
        return model
    F = model.F
    cyclic = bool(model.cyclic)
    F_new = max(2, int(round(F * fps / old)))
    # the new frames' phases in old-frame units: the whole cycle (cyclic) or both ends kept
    t = np.arange(F_new) * (F / F_new if cyclic else (F - 1) / max(F_new - 1, 1))
    i0 = np.floor(t).astype(int)
    w = (t - i0)[:, None]
    i1 = (i0 + 1) % F if cyclic else np.minimum(i0 + 1, F - 1)
    i0 = i0 % F if cyclic else np.minimum(i0, F - 1)

    mean = vectors.lerp(model.mean, i0, i1, w)
    sigma = vectors.lerp(model.sigma, i0, i1, w)
    r = old / fps
    cov = np.asarray(model.noise_cov, float)
    wc = w[:, :, None]
    noise_cov = r * ((1 - wc) * cov[i0] + wc * cov[i1])
    noise_cov = 0.5 * (noise_cov + np.swapaxes(noise_cov, -1, -2))
    dtype = model.mean.dtype
    return model._replace(
        mean=jnp.asarray(mean, dtype),
        sigma=jnp.asarray(sigma, dtype),
        direction=jnp.asarray(directions(mean, d, cyclic), dtype),
        noise_cov=jnp.asarray(noise_cov, dtype),
        noise_chol=jnp.asarray(np.linalg.cholesky(noise_cov), dtype),
        generic_cov=jnp.asarray(r**3 * np.asarray(model.generic_cov, float), dtype),
        d=jnp.asarray(int(d)),
        fps=jnp.asarray(fps),
    )
