"""Training an action model from raw motions (thesis §4.2-4.4): a motion's joints →
posture directions → cycles → aSpace → projection → resampling to F frames →
synchronisation (§4.3) → `action_model.learn` (§4.4); and one model of several actions
trained that way in one shared aSpace.
"""

from __future__ import annotations

import time

import jax.numpy as jnp
import numpy as np

from aspace_jax.core import aspace as aspace_mod
from aspace_jax.core import body
from aspace_jax.core.aspace import ASpace
from aspace_jax.io.mocap import cycle_performances
from aspace_jax.prior import population, sync
from aspace_jax.prior.action_model import DEFAULT_FPS, learn
from aspace_jax.prior.combined import combine


def _offset_free(postures, lengths, owners, shrinkage: float, target: str):
    """Postures (M,36) of performances of ``lengths`` frames, freed of their subject's
    static offset (`population.subject_offsets`; owners: one subject per performance).
    -> (postures, {subject: offset (36,)}, prior covariance (36,36))."""

    per_perf = np.split(postures, np.cumsum(lengths)[:-1])
    offsets = population.subject_offsets(per_perf, owners)
    freed = postures - np.concatenate([np.broadcast_to(offsets[o], p.shape) for o, p in zip(owners, per_perf)])
    return freed, offsets, population.prior_cov(np.stack(list(offsets.values())), shrinkage, target)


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


def _synchronised(X, max_disparity: int | None, mu: float | None) -> sync.SyncResult:
    """The synchronisation (§4.3) of performances resampled to one length, X (P,F,b):
    `sync.synchronise`, with its defaults for a max_disparity or mu of None; a single
    performance is its own pattern."""
    kw = {}
    if max_disparity is not None:
        kw["max_disparity"] = max_disparity
    if mu is not None:
        kw["mu"] = mu
    if X.shape[0] > 1:
        return sync.synchronise(X, **kw)
    return sync.SyncResult(0, X, jnp.zeros(X.shape[:2], jnp.int32), jnp.zeros((1, 1), X.dtype))


def _motions_rate(motions) -> float | None:
    """The frame rate of a model learnt from ``motions``: their common ``fps``;
    `action_model.DEFAULT_FPS` when none has one (joint arrays); None (unknown) for
    motions of several rates."""
    rates = {float(m.fps) for m in motions if hasattr(m, "fps")}
    return rates.pop() if len(rates) == 1 else (DEFAULT_FPS if not rates else None)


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
    person_target: str = "identity",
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
    ``person_shrinkage`` towards ``person_target``), which the tracker then estimates (`person.track`).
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
        postures, person_offsets, person_cov = _offset_free(postures, lengths, owners, person_shrinkage, person_target)
    if space is None:
        space = aspace_mod.fit(postures, b=b)
    proj = np.split(np.asarray(aspace_mod.project(space, postures)), np.cumsum(lengths)[:-1])
    res = _synchronised(sync.resample_all(proj, F), max_disparity, mu)
    model = learn(res.aligned, space, d=d, cyclic=cyclic, generic_from=proj, **learn_kw)
    # the training bodies' mean proportions: every performance counts once, whatever its length
    mean_lengths = np.mean([np.asarray(body.limb_lengths(j)) for j in segments], axis=0)
    rate = _motions_rate(motions)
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
    (`combined.combine`).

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
