"""The action model Γ = {Ψ̄, σ_t, v_t, Σ_t} learnt from synchronised performances
(thesis §4.4, eq. 4.25-4.30).

Decisions where the thesis leaves room:

- σ_t (eq. 4.26) is the population standard deviation across the P performances
  (ddof=0, the 1/P of the equation), taken around the unsmoothed mean.
- Σ_t (eq. 4.29) is an expectation, so also 1/P.  The mean-performance velocity of
  eq. 4.28 is the same for every performance, so it cancels in the covariance; what is
  left is the covariance of the performances' own one-step differences.
- With few performances Σ_t is rank-deficient (rank ≤ P−1).  It is regularised by
  shrinkage toward its diagonal plus a ridge:
  Σ_t ← (1−ρ) S_t + ρ diag(S_t) + ε I,  ε = ridge · mean_t(tr S_t / b) + 1e-12 · mean(λ),
  ρ = ``shrinkage`` (0.1), ridge = ``ridge`` (1e-3); the tiny absolute term keeps a
  model learnt from a single performance positive definite.  The generic covariance is
  regularised the same way.
- Cyclic actions: the successor of a performance's last posture is the first posture of
  the performance whose first posture is closest to it (Euclidean in the aSpace), as
  the thesis concatenates each cycle with "the most close performance"; the first and
  last ``junction`` postures of Ψ̄ are then replaced by a natural cubic spline through
  the postures on either side of the junction (periodic extension), to smooth the
  transition between cycles (thesis §4.4, around eq. 4.25).
- ``noise_cov[t]`` is the covariance of the error of the step arriving at t
  (t−1 → t), so the tracker's η(Σ_{i+1}) of eq. 5.6 reads ``noise_cov[i+1]``.  For a
  non-cyclic action, t = 0 has no arriving step and repeats t = 1.
- v_t (eq. 4.27): d unit steps ψ̄_j − ψ̄_{j−1}, j = t−d+1..t, wrapped for cyclic actions;
  for non-cyclic ones only the steps with j ≥ 1 are used (t = 0 uses the first step).
  A zero step counts as a zero vector (not a unit one).

Several actions in one model (`combined.combine`): the actions share one aSpace and their
fields are laid end to end along the frame axis, Ψ̄ = [Ψ̄_walk; Ψ̄_run; …], with
`Segments` saying which frames belong to which action.  Every index rule above then
applies inside a frame's own action: t+1 wraps (cyclic) or stops (not cyclic) at the end
of that action's frames, never running into the next action's.  The tracker's match
(eq. 5.4-5.5) over all F frames is then a draw over the union of every action's
windows, and the dynamics and the posture filter of the drawn window are its action's.

This module holds the model's types and its learning from synchronised performances;
the frame indices inside an action are `frame_index`, models of several actions `combined`,
another frame rate `frame_rate`, the .npz file `model_file`, and training from raw
motions `from_motions`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax.core import vectors
from aspace_jax.core.aspace import ASpace
from aspace_jax.prior import sync

# the frame rate of joint arrays given without one (CMU's)
DEFAULT_FPS = 120.0


@jax.tree_util.register_static
class ActionNames(tuple):
    """The names of a model's actions: a tuple that is static in a pytree (part of its
    structure, not a leaf), so a model of several actions still passes through jit."""


class Segments(NamedTuple):
    """Which frames of a model of several actions belong to which action (pytree).

    action: (F,) int32, the action of each frame;  start: (A,) int32, the first frame of
    each action;  length: (A,) int32, its number of frames (F_a);  cyclic: (A,) bool,
    whether it wraps from its last frame to its first;  names: `ActionNames` (A,);
    dims: (A,) int32, the leading aSpace directions each action moves in
    (`frame_index.free_dims`), or None (every action moves in all b).

    Why dims: in a nested aSpace (`aspace.fit_nested`) the first action's coordinates are
    those of its own aSpace and each later action only adds directions.  A particle of
    the walk that also diffused in the run's directions would carry the walk's small
    one-step errors there as unobserved noise, and track worse than the walking model
    alone.  So an action moves in its own directions and those before it, and follows
    its mean performance in the later ones (`dynamics.propagate`): the walk of a walk+run
    model tracks like the walking model."""

    action: jnp.ndarray
    start: jnp.ndarray
    length: jnp.ndarray
    cyclic: jnp.ndarray
    names: ActionNames
    dims: jnp.ndarray | None = None


class ActionModel(NamedTuple):
    """A learnt action model (pytree of arrays).

    mean: (F,b) mean synchronised performance Ψ̄ in aSpace coordinates (eq. 4.25)
    sigma: (F,b) per-dimension standard deviation across performances (eq. 4.26)
    direction: (F,b) unit mean motion direction v_t of the last d steps (eq. 4.27)
    noise_cov: (F,b,b) covariance Σ_t of the one-step errors arriving at t (eq. 4.28-4.29),
        regularised positive definite
    noise_chol: (F,b,b) lower Cholesky factor of noise_cov (for sampling η(Σ_t))
    generic_cov: (b,b) covariance of constant-velocity errors over all training
        performances (generic PF, §6.3.4)
    cyclic: () bool, whether t+1 wraps from F−1 to 0 (walk, run)
    d: () int, the history length used for v_t
    space: the ASpace the coordinates live in
    lengths: (12,) mean limb lengths of the training bodies (m), or None (a model built
        from aSpace sequences alone); the body of a tracker that has no ground truth
        (`world`), scaled to the person's height
    fps: () frame rate of the frames Ψ̄ is sampled at, or None (unknown);
        `frame_rate.resample_rate` brings a model to another rate
    segments: `Segments` of a model of several actions (`combined.combine`), or None (one
        action: every frame is its, and ``cyclic`` says whether it wraps)
    person_cov: (36,36) prior covariance of a new person's static posture offset δ
        (`person`), or None: a model learnt with the training subjects named
        (`from_motions.learn_from_motions(..., subjects=)`) has its aSpace fitted on offset-free
        postures and knows how much people differ
    """

    mean: jnp.ndarray
    sigma: jnp.ndarray
    direction: jnp.ndarray
    noise_cov: jnp.ndarray
    noise_chol: jnp.ndarray
    generic_cov: jnp.ndarray
    cyclic: jnp.ndarray
    d: jnp.ndarray
    space: ASpace
    lengths: jnp.ndarray | None = None
    fps: jnp.ndarray | None = None
    segments: Segments | None = None
    person_cov: jnp.ndarray | None = None

    @property
    def F(self) -> int:
        return int(self.mean.shape[-2])

    @property
    def b(self) -> int:
        return int(self.mean.shape[-1])

    @property
    def action_names(self) -> tuple:
        """The names of the model's actions (one model of one action: ``("",)``, its
        name is the file's business)."""
        return ("",) if self.segments is None else tuple(self.segments.names)

    @property
    def n_actions(self) -> int:
        return 1 if self.segments is None else len(self.segments.names)


def make_segments(names, lengths, cyclic, dims=None) -> Segments:
    """`Segments` of actions laid end to end: names (A,), lengths (A,) F_a, cyclic (A,),
    dims (A,) the directions each action moves in, or None (all)."""
    lengths = np.asarray(lengths, np.int32)
    return Segments(
        action=jnp.asarray(np.repeat(np.arange(len(lengths), dtype=np.int32), lengths)),
        start=jnp.asarray(np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int32)),
        length=jnp.asarray(lengths),
        cyclic=jnp.asarray(np.asarray(cyclic, bool)),
        names=ActionNames(str(n) for n in names),
        dims=None if dims is None else jnp.asarray(np.asarray(dims, np.int32)),
    )


# ----------------------------------------------------------------------------- helpers


def unit_steps(x, axis: int = -2):
    """Unit step vectors between consecutive postures (zero where a step is zero).

    x (…,T,b) -> (…,T−1,b).  Written to stay finite (and differentiable) at zero steps.
    """
    x = jnp.asarray(x)
    dx = jnp.diff(x, axis=axis)
    n2 = jnp.sum(dx * dx, axis=-1, keepdims=True)
    safe = jnp.where(n2 > 0, n2, 1.0)
    return jnp.where(n2 > 0, dx / jnp.sqrt(safe), 0.0)


def normalise(v):
    """v / ‖v‖ over the last axis, zero where v is zero.  (…,b) -> (…,b)."""
    n2 = jnp.sum(v * v, axis=-1, keepdims=True)
    safe = jnp.where(n2 > 0, n2, 1.0)
    return jnp.where(n2 > 0, v / jnp.sqrt(safe), 0.0)


def smooth_junction(mean, k: int):
    """Replace the first and last k postures of a cyclic mean performance by a natural
    cubic spline through the k postures on either side of them (periodic extension), so
    Ψ̄ passes smoothly from ψ̄_{F−1} to ψ̄_0 (thesis §4.4).  mean (F,b) -> (F,b).

    Needs F ≥ 4k; k = 0 returns the input unchanged."""
    mean = np.asarray(mean, float)
    F = mean.shape[0]
    if k <= 0:
        return mean.copy()
    if F < 4 * k:
        raise ValueError(f"junction: need F >= 4*junction, got F={F}, junction={k}")
    # periodic time axis: frames F−2k..F−k−1 (anchors), F−k..F+k−1 (replaced), F+k..F+2k−1
    left = np.arange(F - 2 * k, F - k)
    right = np.arange(F + k, F + 2 * k)
    tk = np.concatenate([left, right]).astype(float)
    yk = mean[np.concatenate([left, right]) % F]
    te = np.arange(F - k, F + k)
    out = mean.copy()
    # learn works in float64 NumPy whatever the JAX default; keep the spline in float64 too
    with jax.enable_x64(True):
        out[te % F] = np.asarray(sync.natural_cubic_spline(tk, yk, te.astype(float)))
    return out


def directions(mean, d: int, cyclic: bool):
    """Mean motion direction v_t of the d steps ending at t (eq. 4.27).  mean (F,b) -> (F,b).

    Cyclic: steps wrap around F.  Non-cyclic: only the steps j ≥ 1 inside the window are
    averaged (t = 0 uses the first step ψ̄_1 − ψ̄_0)."""
    mean = np.asarray(mean, float)
    F = mean.shape[0]
    if cyclic:
        steps = vectors.unit(np.diff(np.concatenate([mean[-1:], mean], axis=0), axis=-2))  # step arriving at j
        idx = (np.arange(F)[:, None] - np.arange(d)[None, :]) % F  # j = t, t−1, …, t−d+1
        return vectors.unit(steps[idx].mean(axis=1))
    steps = vectors.unit(np.diff(mean, axis=-2))  # steps[j−1] is the step arriving at j, j = 1..F−1
    out = np.zeros_like(mean)
    for t in range(F):
        lo, hi = max(1, t - d + 1), max(1, t)
        out[t] = vectors.unit(steps[lo - 1 : hi].mean(axis=0))
    return out


def regularise_cov(S, shrinkage: float = 0.1, ridge: float = 1e-3, floor: float = 0.0):
    """Make covariance(s) positive definite: (1−ρ)S + ρ diag(S) + εI,
    ε = ridge · mean(tr S / b) + floor.  S (…,b,b) -> (…,b,b)."""
    S = np.asarray(S, float)
    b = S.shape[-1]
    diag = np.einsum("...ii->...i", S)
    eps = ridge * float(np.mean(diag)) + floor
    eye = np.eye(b)
    out = (1.0 - shrinkage) * S + shrinkage * diag[..., None, :] * eye + eps * eye
    return 0.5 * (out + np.swapaxes(out, -1, -2))


def one_step_errors(performances, cyclic: bool):
    """Signed one-step differences ψ̂_t − ψ̂_{t−1} of each performance for the step arriving
    at t (eq. 4.28 without the mean velocity, which cancels in eq. 4.29).

    performances (P,F,b) -> (P,F,b); for cyclic actions the step arriving at 0 comes from
    the last posture of each performance to the closest first posture of any performance;
    for non-cyclic ones entry 0 repeats entry 1."""
    X = np.asarray(performances, float)
    prev = np.empty_like(X)
    prev[:, 1:] = X[:, :-1]
    nxt = np.empty_like(X)
    nxt[:, :-1] = X[:, 1:]
    if cyclic:
        last, first = X[:, -1], X[:, 0]
        j = np.argmin(((last[:, None, :] - first[None, :, :]) ** 2).sum(-1), axis=1)
        # performance p ends, performance j[p] starts: that step arrives at t = 0
        err = np.empty_like(X)
        err[:, 1:] = X[:, 1:] - X[:, :-1]
        err[:, 0] = first[j] - last
        return err
    err = np.empty_like(X)
    err[:, 1:] = X[:, 1:] - X[:, :-1]
    err[:, 0] = err[:, 1]
    return err


def constant_velocity_errors(sequences):
    """Errors of the constant-velocity prediction ψ_{t+1} − (2ψ_t − ψ_{t−1}) over all
    sequences (generic PF, §6.3.4).  list of (T_i,b) or (P,F,b) -> (M,b)."""
    errs = []
    for x in sequences:
        x = np.asarray(x, float)
        if x.shape[0] >= 3:
            errs.append(x[2:] - 2.0 * x[1:-1] + x[:-2])
    if not errs:
        raise ValueError("generic_from: need at least one sequence of 3 or more postures")
    return np.concatenate(errs, axis=0)


def _cov(e, axis: int = 0):
    """Covariance E[(e−Ee)(e−Ee)ᵀ] with 1/M over ``axis`` (eq. 4.29)."""
    e = np.moveaxis(np.asarray(e, float), axis, 0)
    c = e - e.mean(axis=0)
    return np.einsum("m...i,m...j->...ij", c, c) / e.shape[0]


# ----------------------------------------------------------------------------- learning


def learn(
    performances,
    space: ASpace,
    d: int = 10,
    cyclic: bool = True,
    *,
    shrinkage: float = 0.1,
    ridge: float = 1e-3,
    junction: int | None = None,
    generic_from=None,
) -> ActionModel:
    """Learn Γ = {Ψ̄, σ_t, v_t, Σ_t} from synchronised performances (eq. 4.25-4.30).

    performances: (P,F,b) synchronised aSpace sequences (SyncResult.aligned);
    space: the ASpace they live in (b must match); d: window of eq. 4.27;
    cyclic: wrap t+1 at F and smooth the junction (walk, run);
    shrinkage, ridge: regularisation of Σ_t and generic_cov (module docstring);
    junction: postures smoothed on each side of the cyclic junction
    (default max(2, round(0.03 F)); 0 disables; ignored if not cyclic);
    generic_from: sequences (list of (T_i,b)) for generic_cov, e.g. the unsynchronised
    training cycles at their own frame rate; default the performances themselves.
    """
    X = np.asarray(performances, dtype=np.float64)
    if X.ndim != 3:
        raise ValueError(f"performances: expected shape (P, F, b), got {X.shape}")
    P, F, b = X.shape
    if b != space.b:
        raise ValueError(f"performances: have b={b} dimensions but the aSpace has b={space.b}")
    if P < 1 or F < 3:
        raise ValueError(f"performances: need P >= 1 and F >= 3, got P={P}, F={F}")
    if not np.all(np.isfinite(X)):
        raise ValueError("performances: contains NaN or inf")
    d = int(d)
    if not 1 <= d <= F:
        raise ValueError(f"d: expected 1 <= d <= F={F}, got {d}")
    cyclic = bool(cyclic)

    raw_mean = X.mean(axis=0)  # eq. 4.25
    sigma = np.sqrt(np.mean((X - raw_mean) ** 2, axis=0))  # eq. 4.26, ddof = 0
    if cyclic:
        k = max(2, int(round(0.03 * F))) if junction is None else int(junction)
        k = min(k, F // 4)
        mean = smooth_junction(raw_mean, k)
    else:
        mean = raw_mean
    direction = directions(mean, d, cyclic)  # eq. 4.27

    # tiny absolute floor from the aSpace scale: keeps P = 1 models positive definite
    floor = 1e-12 * float(np.mean(np.asarray(space.eigvals, float)))
    S = _cov(one_step_errors(X, cyclic), axis=0)  # (F,b,b), eq. 4.28-4.29
    noise_cov = regularise_cov(S, shrinkage, ridge, floor)
    gen = constant_velocity_errors(X if generic_from is None else generic_from)
    if gen.shape[-1] != b:
        raise ValueError(f"generic_from: sequences have {gen.shape[-1]} dimensions, expected {b}")
    generic_cov = regularise_cov(_cov(gen, axis=0), shrinkage, ridge, floor)
    noise_chol = np.linalg.cholesky(noise_cov)

    return ActionModel(
        mean=jnp.asarray(mean),
        sigma=jnp.asarray(sigma),
        direction=jnp.asarray(direction),
        noise_cov=jnp.asarray(noise_cov),
        noise_chol=jnp.asarray(noise_chol),
        generic_cov=jnp.asarray(generic_cov),
        cyclic=jnp.asarray(cyclic),
        d=jnp.asarray(d),
        space=space,
    )
