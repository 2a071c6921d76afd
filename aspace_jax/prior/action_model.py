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

Several actions in one model (`combine`): the actions share one aSpace and their
fields are laid end to end along the frame axis, Ψ̄ = [Ψ̄_walk; Ψ̄_run; …], with
`Segments` saying which frames belong to which action.  Every index rule above then
applies inside a frame's own action: t+1 wraps (cyclic) or stops (not cyclic) at the end
of that action's frames, never running into the next action's.  The tracker's match
(eq. 5.4-5.5) over all F frames is then a draw over the union of every action's
windows, and the dynamics and the posture filter of the drawn window are its action's.
"""

from __future__ import annotations

import time
import zipfile
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax.core import aspace as aspace_mod
from aspace_jax.core import body
from aspace_jax.core.aspace import ASpace
from aspace_jax.core.files import atomic_write
from aspace_jax.io.mocap import cycle_performances
from aspace_jax.prior import population, sync

FORMAT_VERSION = 1
# fields a model file may lack (files written before them load with None)
OPTIONAL_FIELDS = {"lengths": (12,), "fps": ()}
# the frame rate of joint arrays given without one (CMU's)
DEFAULT_FPS = 120.0
KIND = "action_model"


@jax.tree_util.register_static
class ActionNames(tuple):
    """The names of a model's actions: a tuple that is static in a pytree (part of its
    structure, not a leaf), so a model of several actions still passes through jit."""


class Segments(NamedTuple):
    """Which frames of a model of several actions belong to which action (pytree).

    action: (F,) int32, the action of each frame;  start: (A,) int32, the first frame of
    each action;  length: (A,) int32, its number of frames (F_a);  cyclic: (A,) bool,
    whether it wraps from its last frame to its first;  names: `ActionNames` (A,);
    dims: (A,) int32, the leading aSpace directions each action moves in (`free_dims`),
    or None (every action moves in all b).

    Why dims: in a nested aSpace (`aspace.fit_nested`) the first action's coordinates are
    those of its own aSpace and each later action only adds directions.  A particle of
    the walk that also diffused in the run's directions would carry the walk's small
    one-step errors there as unobserved noise: from the front with 3 joints that cost a
    person not trained on (S2) 1.8-2.3 mm against the walking model alone.  So an action
    moves in its own directions and those before it, and follows its mean performance in
    the later ones (`dynamics.propagate`): the walk of a walk+run model tracks like the
    walking model."""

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
    fps: () frame rate of the frames Ψ̄ is sampled at, or None (unknown); `resample_rate`
        brings a model to another rate
    segments: `Segments` of a model of several actions (`combine`), or None (one
        action: every frame is its, and ``cyclic`` says whether it wraps)
    person_cov: (36,36) prior covariance of a new person's static posture offset δ
        (`person`), or None: a model learnt with the training subjects named
        (`learn_from_motions(..., subjects=)`) has its aSpace fitted on offset-free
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


def frame_segments(model: ActionModel, i):
    """(start, length, cyclic) of the action each frame index i belongs to.  i (…,) int
    -> three arrays shaped like i (one action: 0, F and the model's ``cyclic``)."""
    F = model.mean.shape[-2]
    i = jnp.asarray(i)
    if model.segments is None:
        return jnp.zeros_like(i), jnp.full_like(i, F), jnp.broadcast_to(model.cyclic, i.shape)
    a = model.segments.action[i]
    return model.segments.start[a], model.segments.length[a], model.segments.cyclic[a]


def offset_frames(model: ActionModel, i, k):
    """Frame i moved by k (int) frames inside its own action: wrapped if that action is
    cyclic, else clamped at its first and last frames.  i, k broadcastable -> int."""
    i = jnp.asarray(i)
    s, L, c = frame_segments(model, i)
    loc = i - s + k
    return s + jnp.where(c, loc % L, jnp.clip(loc, 0, L - 1))


def successor(model: ActionModel, i):
    """Index of the posture after i in Ψ̄: (i+1) mod F if cyclic, else min(i+1, F−1)
    (inside i's own action for a model of several)."""
    F = model.mean.shape[-2]
    i = jnp.asarray(i)
    if model.segments is None:
        return jnp.where(model.cyclic, (i + 1) % F, jnp.minimum(i + 1, F - 1))
    return offset_frames(model, i, 1)


def predecessor(model: ActionModel, i):
    """Index of the posture before i in Ψ̄: (i−1) mod F if cyclic, else max(i−1, 0)
    (inside i's own action for a model of several)."""
    F = model.mean.shape[-2]
    i = jnp.asarray(i)
    if model.segments is None:
        return jnp.where(model.cyclic, (i - 1) % F, jnp.maximum(i - 1, 0))
    return offset_frames(model, i, -1)


def fractional_frames(model: ActionModel, i, offset):
    """Frame i moved by a real ``offset`` (a playback rate's step) inside its action:
    the two frames around the new position and the weight of the second.
    i (…,) int, offset broadcastable float -> (i0, i1, w): a field at the position is
    (1−w)·x[i0] + w·x[i1] (`at_position`).  Cyclic actions wrap, others clamp."""
    i = jnp.asarray(i)
    s, L, c = frame_segments(model, i)
    pos = (i - s).astype(jnp.result_type(offset, float)) + offset
    Lf = L.astype(pos.dtype)
    pos = jnp.where(c, jnp.mod(pos, Lf), jnp.clip(pos, 0.0, Lf - 1.0))
    lo = jnp.floor(pos)
    w = pos - lo
    lo = lo.astype(i.dtype)
    # a position a rounding error below 0 comes back from the mod as exactly L
    lo = jnp.where(c, lo % L, lo)
    hi = jnp.where(c, (lo + 1) % L, jnp.minimum(lo + 1, L - 1))
    return s + jnp.minimum(lo, L - 1), s + hi, w


def at_position(x, i0, i1, w):
    """(1−w)·x[i0] + w·x[i1] over a field's frame axis (the first).  i0, i1, w (…,)
    -> (…,) + x.shape[1:]."""
    w = w.reshape(w.shape + (1,) * (x.ndim - 1)).astype(x.dtype)
    return (1 - w) * x[i0] + w * x[i1]


def frame_action(model: ActionModel, i):
    """The action index of frame(s) i (0 for a model of one action).  -> int32 like i."""
    i = jnp.asarray(i)
    if model.segments is None:
        return jnp.zeros_like(i, dtype=jnp.int32)
    return model.segments.action[i].astype(jnp.int32)


def free_dims(model: ActionModel, i):
    """Which aSpace directions the action of frame(s) i moves in: the first
    ``segments.dims[a]`` (`Segments`); the others follow Ψ̄.  i (…,) int -> (…,b) bool,
    or None when every direction is free (one action, or no dims recorded)."""
    if model.segments is None or model.segments.dims is None:
        return None
    i = jnp.asarray(i)
    n = model.segments.dims[model.segments.action[i]]
    return jnp.arange(model.mean.shape[-1]) < n[..., None]


def _np_unit_steps(x):
    dx = np.diff(x, axis=-2)
    n = np.linalg.norm(dx, axis=-1, keepdims=True)
    return np.where(n > 0, dx / np.where(n > 0, n, 1.0), 0.0)


def _np_normalise(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > 0, v / np.where(n > 0, n, 1.0), 0.0)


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
        steps = _np_unit_steps(np.concatenate([mean[-1:], mean], axis=0))  # step arriving at j
        idx = (np.arange(F)[:, None] - np.arange(d)[None, :]) % F  # j = t, t−1, …, t−d+1
        return _np_normalise(steps[idx].mean(axis=1))
    steps = _np_unit_steps(mean)  # steps[j−1] is the step arriving at j, j = 1..F−1
    out = np.zeros_like(mean)
    for t in range(F):
        lo, hi = max(1, t - d + 1), max(1, t)
        out[t] = _np_normalise(steps[lo - 1 : hi].mean(axis=0))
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


def _offset_free(postures, lengths, owners, shrinkage: float):
    """Postures (M,36) of performances of ``lengths`` frames, freed of their subject's
    static offset (`population.subject_offsets`; owners: one subject per performance).
    -> (postures, {subject: offset (36,)}, prior covariance (36,36))."""

    per_perf = np.split(postures, np.cumsum(lengths)[:-1])
    offsets = population.subject_offsets(per_perf, owners)
    freed = postures - np.concatenate([np.broadcast_to(offsets[o], p.shape) for o, p in zip(owners, per_perf)])
    return freed, offsets, population.prior_cov(np.stack(list(offsets.values())), shrinkage)


def _performances(motions, cyclic: bool, subjects=None):
    """The performances of `learn_from_motions`: each motion's complete cycles
    (``cyclic`` and a `Motion`) or the motion whole.  -> (joints list, (name, start,
    stop) list, subject of each, None without ``subjects``)."""
    segments, names, owners = [], [], []
    for k, m in enumerate(motions):
        joints = np.asarray(getattr(m, "joints", m), float)
        name = getattr(m, "name", f"motion_{k}")
        owner = None if subjects is None else str(subjects[k])
        if cyclic and hasattr(m, "fps"):
            for seg, (a, s) in zip(*cycle_performances(m)):
                segments.append(np.asarray(seg))
                names.append((name, a, s))
                owners.append(owner)
        else:
            segments.append(joints)
            names.append((name, 0, joints.shape[0]))
            owners.append(owner)
    return segments, names, owners


def learn_from_motions(
    motions,
    b: int = 5,
    d: int = 10,
    cyclic: bool = True,
    max_disparity: int | None = None,
    mu: float | None = None,
    space: ASpace | None = None,
    F: int | None = None,
    subjects=None,
    person_shrinkage: float = 0.5,
    **learn_kw,
):
    """Train an action model from motions: directions → cycles → aSpace → project →
    resample to F → synchronise (§4.3) → learn (§4.4).

    motions: list of `Motion` (or of (T,15,3) joint arrays at 120 fps) or of pre-cut
    performances given as joint arrays; with ``cyclic`` each motion is cut into cycles
    (`mocap.cycles`), otherwise each motion is one performance.  b: aSpace dimensions
    (ignored when ``space`` is given); max_disparity, mu: DSI parameters (defaults of
    `sync.synchronise` when None); F: common length (default the longest).
    subjects: one subject id per motion, or None.  Given, every performance is first
    freed of its subject's static posture offset (`population.subject_offsets`: the
    subject's mean posture minus the mean over subjects), so the aSpace, Ψ̄, σ and Σ
    describe the motion and not who moves; the model keeps the offsets' spread as the
    prior of a new person's offset (``person_cov``, `population.prior_cov` with
    ``person_shrinkage``), which the tracker then estimates (`person.track`).
    -> (ActionModel, info dict with trials, cycles, F, b, explained, pattern, mean_sigma,
    sync (SyncResult), seconds; with subjects also person_offsets {subject: (36,)}).
    """

    t0 = time.perf_counter()
    if subjects is not None and len(subjects) != len(motions):
        raise ValueError(f"subjects: expected one subject id per motion ({len(motions)}), got {len(subjects)}")
    segments, names, owners = _performances(motions, cyclic, subjects)
    if not segments:
        raise ValueError("motions: no cycles found (need at least one complete cycle)")
    # one call on all postures (one compile), then split back into performances
    lengths = [len(j) for j in segments]
    postures = np.asarray(body.directions(np.concatenate(segments, axis=0)))
    person_offsets, person_cov = None, None
    if subjects is not None:
        postures, person_offsets, person_cov = _offset_free(postures, lengths, owners, person_shrinkage)
    if space is None:
        space = aspace_mod.fit(postures, b=b)
    proj = np.split(np.asarray(aspace_mod.project(space, postures)), np.cumsum(lengths)[:-1])
    X = sync.resample_all(proj, F)
    kw = {}
    if max_disparity is not None:
        kw["max_disparity"] = max_disparity
    if mu is not None:
        kw["mu"] = mu
    if X.shape[0] > 1:
        res = sync.synchronise(X, **kw)
    else:  # a single performance is its own pattern
        res = sync.SyncResult(0, X, jnp.zeros(X.shape[:2], jnp.int32), jnp.zeros((1, 1), X.dtype))
    model = learn(res.aligned, space, d=d, cyclic=cyclic, generic_from=proj, **learn_kw)
    # the training bodies' mean proportions: every performance counts once, whatever its length
    mean_lengths = np.mean([np.asarray(body.limb_lengths(j)) for j in segments], axis=0)
    # joint arrays come at DEFAULT_FPS; motions of several rates leave the rate unknown
    rates = {float(m.fps) for m in motions if hasattr(m, "fps")}
    rate = rates.pop() if len(rates) == 1 else (DEFAULT_FPS if not rates else None)
    model = model._replace(
        lengths=jnp.asarray(mean_lengths, model.mean.dtype),
        fps=None if rate is None else jnp.asarray(rate),
        person_cov=None if person_cov is None else jnp.asarray(person_cov, model.mean.dtype),
    )
    info = dict(
        trials=sorted({n for n, _, _ in names}),
        cycles=names,
        n_cycles=len(segments),
        F=int(model.mean.shape[0]),
        b=space.b,
        explained=float(space.explained),
        pattern=int(res.pattern),
        mean_sigma=float(jnp.mean(model.sigma)),
        sync=res,
        seconds=time.perf_counter() - t0,
    )
    if person_offsets is not None:
        info["person_offsets"] = person_offsets
    return model, info


def learn_actions(performances: dict, b=5, d: int = 10, cyclic=None, nested: bool = True, **learn_kw):
    """Train one model of several actions: one aSpace fitted to every action's postures,
    then each action's Γ in it (`learn_from_motions` with ``space=``), laid end to end
    (`combine`).

    performances: {action name: list of performances, (T_i,15,3) joint arrays (or
    `Motion`s, cut into cycles when the action is cyclic)}, in the order the actions
    take in the model; b: aSpace directions per action (an int or one per action) when
    ``nested`` (`aspace.fit_nested`: the first action's own PCA, then each later action's
    residual directions), else the b of one PCA of the union; cyclic: {name: bool}
    (default: every action cyclic); learn_kw:
    `learn_from_motions`'s other arguments (max_disparity, mu, ...).
    -> (ActionModel, {name: that action's info dict} plus "space_explained")."""

    names = list(performances)
    if not names:
        raise ValueError("performances: no action given")
    cyclic = {n: True for n in names} if cyclic is None else dict(cyclic)
    groups = []
    for n in names:
        if not performances[n]:
            raise ValueError(f"performances: action {n!r} has no performance")
        groups.append(
            np.concatenate(
                [np.asarray(body.directions(np.asarray(getattr(m, "joints", m), float))) for m in performances[n]],
                axis=0,
            )
        )
    dims = None
    if nested:
        per = [int(b)] * len(names) if np.ndim(b) == 0 else [int(v) for v in b]
        space = aspace_mod.fit_nested(groups, per)
        # each action moves in its own directions and the earlier actions' (Segments.dims)
        dims = np.cumsum(per).tolist()
    else:
        space = aspace_mod.fit(np.concatenate(groups, axis=0), b=int(b))
    models, infos = [], {}
    for n in names:
        m, info = learn_from_motions(performances[n], d=d, cyclic=bool(cyclic.get(n, True)), space=space, **learn_kw)
        models.append(m)
        infos[n] = info
    infos["space_explained"] = float(space.explained)
    return combine(models, names, dims), infos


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

    def interp(x):
        x = np.asarray(x, float)
        return (1 - w) * x[i0] + w * x[i1]

    mean = interp(model.mean)
    sigma = interp(model.sigma)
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


# ----------------------------------------------------------------------------- files


def save(model: ActionModel, path) -> None:
    """Write an ActionModel to ``path`` (.npz): kind, format_version, the model's arrays,
    and its aSpace's fields prefixed ``space_``."""
    arrays = {k: np.asarray(v) for k, v in model._asdict().items() if k not in ("space", "segments") and v is not None}
    arrays.update({"space_" + k: np.asarray(v) for k, v in model.space._asdict().items()})
    if model.segments is not None:
        seg = model.segments
        arrays.update(
            seg_action=np.asarray(seg.action),
            seg_start=np.asarray(seg.start),
            seg_length=np.asarray(seg.length),
            seg_cyclic=np.asarray(seg.cyclic),
            action_names=np.asarray(list(seg.names), dtype=str),
        )
        if seg.dims is not None:
            arrays["seg_dims"] = np.asarray(seg.dims)

    # an open file: numpy then writes exactly `path` (it appends .npz to a bare name)
    atomic_write(path, lambda fh: np.savez(fh, kind=np.array(KIND), format_version=np.array(FORMAT_VERSION), **arrays))


def from_arrays(arrays, source="arrays") -> ActionModel:
    """Build an ActionModel from a mapping of arrays (an opened .npz), checking every field."""
    space = aspace_mod.from_arrays(arrays, source=source, prefix="space_")
    fields = {}
    for name in ActionModel._fields:
        if name in ("space", "segments", "person_cov") or name in OPTIONAL_FIELDS:
            continue
        if name not in arrays:
            raise ValueError(f"{source}: missing field {name!r} (not an action-model file?)")
        fields[name] = np.asarray(arrays[name])
    if fields["mean"].ndim != 2:
        raise ValueError(f"{source}: field 'mean' has shape {fields['mean'].shape}, expected (F, b)")
    F, b = fields["mean"].shape
    if b != space.b:
        raise ValueError(f"{source}: field 'mean' has b={b} but field 'space_basis' has b={space.b}")
    expected = dict(
        sigma=(F, b), direction=(F, b), noise_cov=(F, b, b), noise_chol=(F, b, b), generic_cov=(b, b), cyclic=(), d=()
    )
    for name, shape in expected.items():
        if fields[name].shape != shape:
            raise ValueError(f"{source}: field {name!r} has shape {fields[name].shape}, expected {shape}")
    optional = {}
    for name, shape in OPTIONAL_FIELDS.items():
        if name in arrays:
            v = np.asarray(arrays[name])
            if (
                v.shape != shape
                or not np.issubdtype(v.dtype, np.floating)
                or not np.all(np.isfinite(v))
                or not np.all(v > 0)
            ):
                raise ValueError(
                    f"{source}: field {name!r} must be positive finite numbers of shape {shape}, got shape {v.shape}"
                )
            optional[name] = jnp.asarray(v)
    if "person_cov" in arrays:
        v = np.asarray(arrays["person_cov"])
        if (
            v.shape != (36, 36)
            or not np.issubdtype(v.dtype, np.floating)
            or not np.all(np.isfinite(v))
            or not np.allclose(v, v.T)
            or np.min(np.linalg.eigvalsh(v)) < 0
        ):
            raise ValueError(
                f"{source}: field 'person_cov' must be a symmetric positive semi-definite (36, 36) "
                f"matrix of finite numbers, got shape {v.shape}"
            )
        optional["person_cov"] = jnp.asarray(v)
    return ActionModel(
        **{k: jnp.asarray(v) for k, v in fields.items() if k not in ("cyclic", "d")},
        cyclic=jnp.asarray(bool(fields["cyclic"])),
        d=jnp.asarray(int(fields["d"])),
        space=space,
        segments=_segments_from_arrays(arrays, F, b, source),
        **optional,
    )


_SEGMENT_FIELDS = ("seg_action", "seg_start", "seg_length", "seg_cyclic", "action_names")


def _segments_from_arrays(arrays, F: int, b: int, source) -> Segments | None:
    """The `Segments` of a model file of several actions (None when it has none),
    each field checked: the actions must tile the F frames in order; ``seg_dims``
    (optional: files written before it load with every direction free) counts 1..b."""
    present = [k for k in _SEGMENT_FIELDS if k in arrays]
    if not present:
        return None
    missing = [k for k in _SEGMENT_FIELDS if k not in arrays]
    if missing:
        raise ValueError(
            f"{source}: a model of several actions needs fields {list(_SEGMENT_FIELDS)}, missing {missing}"
        )
    names = np.asarray(arrays["action_names"])
    if (
        names.ndim != 1
        or names.dtype.kind != "U"
        or len(names) < 1
        or len(set(names.tolist())) != len(names)
        or any(not n for n in names.tolist())
    ):
        raise ValueError(f"{source}: field 'action_names' must be distinct non-empty names, got {names!r}")
    A = len(names)
    out = {}
    for k, shape in (("seg_action", (F,)), ("seg_start", (A,)), ("seg_length", (A,)), ("seg_cyclic", (A,))):
        v = np.asarray(arrays[k])
        want_kind = "b" if k == "seg_cyclic" else "iu"
        if v.shape != shape or v.dtype.kind not in want_kind:
            raise ValueError(
                f"{source}: field {k!r} must be {'booleans' if k == 'seg_cyclic' else 'integers'} "
                f"of shape {shape}, got {v.dtype} {v.shape}"
            )
        out[k] = v
    start, length = out["seg_start"].astype(np.int64), out["seg_length"].astype(np.int64)
    ends = np.concatenate([[0], np.cumsum(length)])
    if (
        np.any(length < 3)
        or not np.array_equal(start, ends[:-1])
        or ends[-1] != F
        or not np.array_equal(out["seg_action"], np.repeat(np.arange(A), length))
    ):
        raise ValueError(
            f"{source}: fields 'seg_start'/'seg_length'/'seg_action' must lay the actions end to end "
            f"over the F={F} frames (each at least 3), got starts {start.tolist()}, "
            f"lengths {length.tolist()}"
        )
    dims = None
    if "seg_dims" in arrays:
        dims = np.asarray(arrays["seg_dims"])
        if dims.shape != (A,) or dims.dtype.kind not in "iu" or np.any(dims < 1) or np.any(dims > b):
            raise ValueError(
                f"{source}: field 'seg_dims' must be integers of shape ({A},) between 1 and b={b}, "
                f"got {dims.dtype} {dims.shape} {dims.tolist()}"
            )
    return make_segments(names.tolist(), length.tolist(), out["seg_cyclic"].tolist(), dims)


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


def combine(models, names, dims=None) -> ActionModel:
    """One model of several actions from models of one action each that share an aSpace
    (`learn_from_motions(..., space=)`): their fields laid end to end along the frame axis
    with `Segments` naming the actions.  models: list of ActionModel (same space, d and
    fps); names: their action names; dims: (A,) the leading directions each action moves
    in (`Segments.dims`), or None (all).  -> ActionModel with F = Σ F_a.

    The generic PF's covariance and the mean limb lengths are averaged over the actions
    (each action counts once)."""
    models, names = list(models), [str(n) for n in names]
    if len(models) != len(names) or not models:
        raise ValueError(f"combine: expected one name per model, got {len(models)} models and names {names}")
    if len(set(names)) != len(names) or any(not n for n in names):
        raise ValueError(f"combine: action names must be distinct and non-empty, got {names}")
    first = models[0]
    for n, m in zip(names, models):
        if m.segments is not None:
            raise ValueError(f"combine: model {n!r} already holds several actions; combine models of one action")
        if m.b != first.b or not np.allclose(np.asarray(m.space.basis), np.asarray(first.space.basis)):
            raise ValueError(
                f"combine: model {n!r} lives in another aSpace; train every action in one shared "
                f"aSpace (learn_from_motions(..., space=...))"
            )
        if int(m.d) != int(first.d):
            raise ValueError(f"combine: model {n!r} has d={int(m.d)}, the first has d={int(first.d)}")
        if (m.fps is None) != (first.fps is None) or (m.fps is not None and float(m.fps) != float(first.fps)):
            raise ValueError(f"combine: model {n!r} has another frame rate than the first")
    if dims is not None:
        dims = [int(v) for v in np.asarray(dims).ravel()]
        if len(dims) != len(models) or any(not 1 <= v <= first.b for v in dims):
            raise ValueError(
                f"combine: dims must give each of the {len(models)} actions 1 to b={first.b} directions, got {dims}"
            )
    cat = lambda f: jnp.concatenate([getattr(m, f) for m in models], axis=0)
    lengths = [m.lengths for m in models if m.lengths is not None]
    return ActionModel(
        mean=cat("mean"),
        sigma=cat("sigma"),
        direction=cat("direction"),
        noise_cov=cat("noise_cov"),
        noise_chol=cat("noise_chol"),
        generic_cov=jnp.mean(jnp.stack([m.generic_cov for m in models]), axis=0),
        cyclic=jnp.asarray(any(bool(m.cyclic) for m in models)),
        d=first.d,
        space=first.space,
        lengths=jnp.mean(jnp.stack(lengths), axis=0) if len(lengths) == len(models) else None,
        fps=first.fps,
        segments=make_segments(names, [m.F for m in models], [bool(m.cyclic) for m in models], dims),
    )


def split(model: ActionModel) -> list:
    """The models of one action each that `combine` laid end to end (a model of one
    action: [model]).  Their generic covariance and limb lengths are the combined
    model's.  -> list of ActionModel, in the model's action order."""
    if model.segments is None:
        return [model]
    seg = model.segments
    out = []
    for a in range(len(seg.names)):
        s, L = int(seg.start[a]), int(seg.length[a])
        out.append(
            model._replace(
                mean=model.mean[s : s + L],
                sigma=model.sigma[s : s + L],
                direction=model.direction[s : s + L],
                noise_cov=model.noise_cov[s : s + L],
                noise_chol=model.noise_chol[s : s + L],
                cyclic=jnp.asarray(bool(seg.cyclic[a])),
                segments=None,
            )
        )
    return out


def select(model: ActionModel, action: str) -> ActionModel:
    """The model of one named action of a model of several.  ValueError naming the
    actions there are when ``action`` is not one of them."""
    names = model.action_names
    if action not in names:
        raise ValueError(f"action: the model has actions {list(names)}, got {action!r}")
    return split(model)[names.index(action)]


def load(path) -> ActionModel:
    """Read an ActionModel written by `save`; ValueError naming the file (and the field)
    if it is not one: not a file, not an .npz archive (checked by its first bytes before
    anything is parsed; pickled data is never loaded), truncated or corrupt, another
    kind or format version."""

    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a directory, not an aspace_jax model file")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such model file")
    with open(path, "rb") as fh:
        magic = fh.read(4)
    if magic != b"PK\x03\x04":  # every .npz is a zip archive
        raise ValueError(f"not an aspace_jax model file: {path} (expected an .npz written by 'aspace-jax train')")
    try:
        z = np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
        raise ValueError(f"not an aspace_jax model file: {path} (truncated or corrupt: {exc})") from None
    try:
        return _from_npz(z, path)
    except (zipfile.BadZipFile, OSError, EOFError, KeyError) as exc:
        raise ValueError(f"not an aspace_jax model file: {path} (truncated or corrupt: {exc})") from None
    finally:
        z.close()


def _from_npz(z, path) -> ActionModel:
    """The model of an opened .npz, its kind and format version checked first."""
    kind = str(z["kind"]) if "kind" in z else None
    if kind != KIND:
        raise ValueError(f"{path}: field 'kind' is {kind!r}, expected {KIND!r} (not an aspace_jax model file)")
    version = int(z["format_version"]) if "format_version" in z else None
    if version != FORMAT_VERSION:
        raise ValueError(f"{path}: field 'format_version' is {version}, expected {FORMAT_VERSION}")
    return from_arrays(z, source=str(path))
