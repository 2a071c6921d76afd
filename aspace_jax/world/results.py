"""What a world track returns: `WorldResult` (`track`, NumPy) and `WorldTrack`
(`track_arrays`, arrays that map under jit and vmap)."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from aspace_jax.tracker.person import PersonState
from aspace_jax.world.search import Search


class WorldResult(NamedTuple):
    """`track`'s output, every leading axis T the input frames.

    joints: (T,15,3) world metres; root: (T,3) pelvis; heading: (T,) rad; estimate:
    (T,b) aSpace posture; log_lik: (T,) log mean weight; ess: (T,) (both NaN on a
    frame with no keypoint, which is no evidence); rate: (T,) the particles' weighted
    mean playback rate (`TrackerConfig.rates`; 1 with the one rate); scale: () body
    scale; lengths: (12,) limb lengths (m); fps: () the rate tracked at; search: the
    `Search`; d: () frames taken by the initial search (their outputs come from it;
    log_lik, ess and rate NaN there); root_std: (T,2) the particles' spread (weighted
    standard deviation, m) of the pelvis ground position along the camera's horizontal
    line of sight (depth) and across it (`root_spread`; NaN on the search's frames);
    person: the final belief about the person's posture offset (`PersonState`: mean
    (36,), covariance (36,36)) when it was estimated, else None; proportions: the final
    belief about the log limb-length ratios (`proportions`) when they were estimated
    (``lengths`` are then those of its final mean, while frames 0..d−1 keep the search's
    body), else None."""

    joints: np.ndarray
    root: np.ndarray
    heading: np.ndarray
    estimate: np.ndarray
    log_lik: np.ndarray
    ess: np.ndarray
    rate: np.ndarray
    scale: float
    lengths: np.ndarray
    fps: float
    search: Search
    d: int
    root_std: np.ndarray | None = None
    person: PersonState | None = None
    proportions: PersonState | None = None


class WorldTrack(NamedTuple):
    """`track_arrays`'s output (arrays only, so it maps under jit / vmap), every leading
    axis T the input frames (a vmap adds its own in front).

    joints: (T,15,3) world metres; root: (T,3) pelvis; heading: (T,) rad; estimate:
    (T,b) aSpace posture; log_lik: (T,) log mean weight (NaN on frames 0..d−1 and on
    frames with no keypoint); ess: (T,) (NaN likewise); rate: (T,) the particles' weighted mean playback rate (NaN
    likewise); scale: () body scale; lengths: (12,) limb lengths (m); search: the
    `Search` (frames 0..d−1 come from it); root_cov: (T,2,2) the particles' weighted
    covariance of the pelvis ground position (x, z) about the estimate, m² (NaN on
    frames 0..d−1); person: the final belief about the person's offset (`PersonState`)
    when it was estimated, else None; proportions: likewise for the log limb-length
    ratios (`proportions`; ``lengths`` are then those of its mean)."""

    joints: jnp.ndarray
    root: jnp.ndarray
    heading: jnp.ndarray
    estimate: jnp.ndarray
    log_lik: jnp.ndarray
    ess: jnp.ndarray
    rate: jnp.ndarray
    scale: jnp.ndarray
    lengths: jnp.ndarray
    search: Search
    root_cov: jnp.ndarray | None = None
    person: PersonState | None = None
    proportions: PersonState | None = None
