"""Gait identification by probabilistic matching (thesis §6.2, Tables 6.1 and 6.2).

One action model per subject, all in ONE shared aSpace (b = 10) fitted on every
subject's cycles; identities are decided with the similarity of eq. 5.4.

(a) Full cycles (Table 6.1).  Leave one cycle out: the test cycle is removed from the
    training set, its subject's model is learnt from that subject's remaining cycles
    (the other subjects' models from all of theirs), and the test cycle, resampled to
    the common length F, is compared with each subject's mean performance.  The measure
    is eq. 5.4 applied to the two whole sequences (d = F):
    log S = −Σ_t D_M(x_t, ψ̄_t) + α · log(((v_x · v_Ψ̄) + 1) / 2),
    D_M the unsquared Mahalanobis distance in the aSpace, v the normalised mean of the
    unit steps of each whole sequence (eq. 4.27 over the cycle).  Cycles start at the
    same gait event (§4.1.2), so x_t and ψ̄_t are at the same phase.  The predicted
    subject maximises log S.
(b) Subsequences (Table 6.2).  For each subject one random test cycle is removed from
    its training set; every window of d = 10 consecutive postures of that cycle
    (resampled to F; F−d+1 windows) is matched with each subject's model by
    max_i log s_i (eq. 5.4, `matching.log_similarity`), and the best subject wins.
    Repeated ``repeats`` times with different random test cycles; the confusion matrix
    pools all windows of all repeats.

The aSpace is fitted once on every cycle (it is unsupervised and shared by all models,
as in the thesis); only the action models leave the test cycle out.  A subject needs at
least two cycles.  A model learnt from a single cycle is that cycle itself (σ = 0; Σ_t
then holds only its regularisation), which matching does not use.

Data (`identification_report`): every straight walk of the catalogue (configs/cmu.toml),
cut into complete cycles by `datasets.action_cycles`.  With the CMU folder of this
project that is 02_01, 02_02, 10_04, 16_15, 16_16, 16_21, 16_22, 16_31, 16_32 and 35_01:
S02 (3 cycles), S10 (2), S16 (10), S35 (2).  The thesis notes that S16 and S35 are the same actor.

Confusion matrices are in percent, rows the true subject, columns the predicted one;
accuracies are in percent: ``*_accuracy`` pools all tests, ``*_diag_mean`` is the mean
of the diagonal (the thesis's tables weigh subjects equally).
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax.core import aspace as aspace_mod
from aspace_jax.core import body
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.plots import model as plots_model
from aspace_jax.prior import action_model as am
from aspace_jax.prior import matching, sync

DEFAULT_B = 10
DEFAULT_D = 10


class GaitSet(NamedTuple):
    """Cycles of several subjects in one shared aSpace.

    space: the ASpace (b dims) fitted on all cycles' postures;
    raw: list of (T_c,b) projected cycles at their own length;
    X: (C,F,b) every cycle resampled to the common length F (the longest cycle);
    subject: (C,) int index into ``subjects``; subjects: tuple of subject names;
    names: tuple of "trial:start-stop" labels, one per cycle.
    """

    space: aspace_mod.ASpace
    raw: list
    X: np.ndarray
    subject: np.ndarray
    subjects: tuple
    names: tuple


class GaitResult(NamedTuple):
    """Outcome of `identify`.  Confusions (S,S) in percent, rows true subject."""

    subjects: tuple
    confusion_full: np.ndarray
    confusion_subseq: np.ndarray
    full_cycle_accuracy: float
    subsequence_accuracy: float
    full_cycle_diag_mean: float
    subsequence_diag_mean: float
    n_full_tests: int
    n_subseq_tests: int
    full_predictions: np.ndarray  # (C,) predicted subject of each held-out cycle


def prepare(
    cycles: Sequence[np.ndarray],
    subjects: Sequence[str],
    b: int = DEFAULT_B,
    names: Sequence[str] | None = None,
    F: int | None = None,
    min_cycles: int = 2,
) -> GaitSet:
    """Shared aSpace and resampled cycles.  cycles: list of joints (T_c,15,3); subjects:
    (C,) subject name of each cycle.  Subjects with fewer than ``min_cycles`` cycles are
    dropped (the thesis drops S55, which has one)."""

    if len(cycles) != len(subjects):
        raise ValueError(f"subjects: got {len(subjects)} names for {len(cycles)} cycles")
    names = list(names) if names is not None else [f"cycle_{k}" for k in range(len(cycles))]
    counts = {s: list(subjects).count(s) for s in subjects}
    keep = [k for k, s in enumerate(subjects) if counts[s] >= min_cycles]
    subj_names = tuple(sorted({subjects[k] for k in keep}))
    if len(subj_names) < 2:
        raise ValueError(
            f"gait identification needs at least 2 subjects with >= {min_cycles} cycles, "
            f"got {dict(sorted(counts.items()))}"
        )
    # one call on all postures (one compile), then split back into cycles
    lengths = [len(cycles[k]) for k in keep]
    allp = np.asarray(body.directions(np.concatenate([np.asarray(cycles[k], float) for k in keep])))
    space = aspace_mod.fit(allp, b=b)
    raw = np.split(np.asarray(aspace_mod.project(space, allp)), np.cumsum(lengths)[:-1])
    X = np.asarray(sync.resample_all(raw, F))
    return GaitSet(
        space=space,
        raw=raw,
        X=X,
        subject=np.array([subj_names.index(subjects[k]) for k in keep]),
        subjects=subj_names,
        names=tuple(names[k] for k in keep),
    )


def subject_model(
    gs: GaitSet,
    s: int,
    exclude: int | None = None,
    d: int = DEFAULT_D,
    max_disparity: int | None = None,
    mu: float | None = None,
    costs=None,
) -> am.ActionModel:
    """Model of subject ``s`` learnt from its cycles except cycle ``exclude`` (an index
    into the set): synchronise (§4.3), then learn Γ (§4.4).

    costs: optional (C,C) `sync.pairwise_costs` of all of ``gs.X`` (same max_disparity and
    mu).  D_{n,m} depends on the pair only, so the pattern of a subset is the argmin of
    the subset's block (eq. 4.23, first on a tie, as `sync.synchronise`), and each cycle
    is then warped onto it along its DSI path: the result of `sync.synchronise` on the
    subset, without compiling the all-pairs kernel once per subset size."""

    sel = [int(k) for k in np.flatnonzero(gs.subject == s) if k != exclude]
    if not sel:
        raise ValueError(f"subject {gs.subjects[s]}: no training cycle left")
    X = gs.X[sel]
    kw = {k: v for k, v in (("max_disparity", max_disparity), ("mu", mu)) if v is not None}
    if len(sel) > 1 and costs is None:
        X = np.asarray(sync.synchronise(jnp.asarray(X), **kw).aligned)
    elif len(sel) > 1:
        block = np.asarray(costs)[np.ix_(sel, sel)]
        n = sel[int(np.argmin(block.sum(axis=1)))]
        ref = jnp.asarray(gs.X[n])
        X = np.stack(
            [gs.X[m] if m == n else np.asarray(sync.warp(gs.X[m], sync.dsi(ref, gs.X[m], **kw).disparity)) for m in sel]
        )
    return am.learn(X, gs.space, d=d, cyclic=True, generic_from=[gs.raw[k] for k in sel])


def _stack(models):
    return jax.tree.map(lambda *a: jnp.stack(a), *models)


def _whole_direction(x):
    # eq. 4.27 over a whole sequence: normalised mean of its unit steps
    return am.normalise(jnp.mean(am.unit_steps(x), axis=-2))


@jax.jit
def full_cycle_scores(models, test, alpha=matching.DEFAULT_ALPHA):
    """log S (eq. 5.4 with d = F) of a whole test cycle against each model's mean
    performance.  models: stacked ActionModels (S,…); test: (F,b).  -> (S,)."""

    def one(model):
        dm = jnp.sum(aspace_mod.mahalanobis(model.space, model.mean, test), axis=-1)
        cos = jnp.dot(_whole_direction(model.mean), _whole_direction(test))
        return -dm + matching.log_cos_term(cos, alpha)

    return jax.vmap(one)(models)


@jax.jit
def subsequence_scores(models, windows, alpha=matching.DEFAULT_ALPHA):
    """max_i log s_i (eq. 5.4) of each window against each model.
    models: stacked (S,…); windows: (W,d,b).  -> (W,S)."""

    def per_model(model):
        return jax.vmap(lambda h: jnp.max(matching.log_similarity(model, h, alpha)))(windows)

    return jax.vmap(per_model, out_axes=1)(models)


def windows_of(x, d: int):
    """All F−d+1 windows of d consecutive postures.  x (F,b) -> (F−d+1,d,b)."""
    x = jnp.asarray(x)
    idx = jnp.arange(x.shape[0] - d + 1)[:, None] + jnp.arange(d)[None, :]
    return x[idx]


def confusion(true, pred, n: int):
    """Confusion matrix in percent of each row (true class).  -> (n,n)."""
    C = np.zeros((n, n))
    np.add.at(C, (np.asarray(true), np.asarray(pred)), 1.0)
    rows = C.sum(axis=1, keepdims=True)
    return 100.0 * C / np.where(rows > 0, rows, 1.0)


def identify(
    gs: GaitSet,
    d: int = DEFAULT_D,
    repeats: int = 10,
    key=None,
    alpha: float = 30.0,
    max_disparity: int | None = None,
    mu: float | None = None,
    full: bool = True,
    progress=None,
) -> GaitResult:
    """Both experiments of §6.2 on a `GaitSet`: (a) leave-one-cycle-out full cycles
    (Table 6.1), (b) ``repeats`` rounds of one random test cycle per subject, every
    d-window matched (Table 6.2).  key: jax PRNG key for the random test cycles
    (default PRNGKey(0)).  full=False skips (a).  progress: optional callable(str)."""

    key = jax.random.PRNGKey(0) if key is None else key
    S = len(gs.subjects)
    cache: dict = {}
    kw = {k: v for k, v in (("max_disparity", max_disparity), ("mu", mu)) if v is not None}
    costs = np.asarray(sync.pairwise_costs(jnp.asarray(gs.X), **kw))

    def model(s, exclude):
        # a model only depends on its own subject's excluded cycle
        k = (s, exclude if exclude is not None and gs.subject[exclude] == s else None)
        if k not in cache:
            cache[k] = subject_model(gs, s, k[1], d=d, max_disparity=max_disparity, mu=mu, costs=costs)
        return cache[k]

    def models_without(excluded: dict):
        return _stack([model(s, excluded.get(s)) for s in range(S)])

    dtype = gs.space.eigvals.dtype
    alpha = jnp.asarray(alpha, dtype)
    full_true, full_pred = [], []
    if full:
        for c in range(len(gs.X)):
            s = int(gs.subject[c])
            scores = full_cycle_scores(models_without({s: c}), jnp.asarray(gs.X[c]), alpha)
            full_true.append(s)
            full_pred.append(int(jnp.argmax(scores)))
            if progress:
                progress(f"full cycle {c + 1}/{len(gs.X)}: {gs.names[c]} -> {gs.subjects[full_pred[-1]]}")
    sub_true, sub_pred = [], []
    for r in range(repeats):
        key, sk = jax.random.split(key)
        picks = {}
        for s, ks in enumerate(jax.random.split(sk, S)):
            own = np.flatnonzero(gs.subject == s)
            picks[s] = int(own[int(jax.random.randint(ks, (), 0, len(own)))])
        models = models_without(picks)
        for s, c in picks.items():
            scores = np.asarray(subsequence_scores(models, windows_of(gs.X[c], d), alpha))
            sub_true.extend([s] * len(scores))
            sub_pred.extend(np.argmax(scores, axis=1).tolist())
        if progress:
            progress(f"subsequences: repeat {r + 1}/{repeats}")

    cf = confusion(full_true, full_pred, S) if full else np.full((S, S), np.nan)
    cs = confusion(sub_true, sub_pred, S) if repeats else np.full((S, S), np.nan)
    acc = lambda t, p: 100.0 * float(np.mean(np.asarray(t) == np.asarray(p))) if len(t) else float("nan")  # noqa: E731
    return GaitResult(
        subjects=gs.subjects,
        confusion_full=cf,
        confusion_subseq=cs,
        full_cycle_accuracy=acc(full_true, full_pred),
        subsequence_accuracy=acc(sub_true, sub_pred),
        full_cycle_diag_mean=float(np.mean(np.diag(cf))),
        subsequence_diag_mean=float(np.mean(np.diag(cs))),
        n_full_tests=len(full_true),
        n_subseq_tests=len(sub_true),
        full_predictions=np.asarray(full_pred, dtype=int),
    )


def identification_report(
    data=None,
    b: int = DEFAULT_B,
    d: int = DEFAULT_D,
    repeats: int = 10,
    seed: int = 0,
    alpha: float = 30.0,
    straight: bool = True,
    synthetic: bool = False,
    synthetic_fallback: bool = False,
    plot: str | None = None,
    progress=None,
) -> tuple[dict, GaitResult]:
    """Both experiments of §6.2 (`identify`) on the catalogue's walks (straight ones unless
    ``straight`` is False) or, with ``synthetic`` (or ``synthetic_fallback`` and no data
    folder), on the synthetic walkers of `datasets.synthetic_cycles`.

    -> (JSON-ready dict: source, trials, subjects, cycles_per_subject, F, b, d, repeats,
    alpha, the accuracies and diagonal means (percent), n_full_tests, n_subseq_tests, the
    (S,S) confusion matrices (percent, two decimals) and ``plot`` when one was saved;
    the `GaitResult` at full precision).  progress: optional callable(str) for each step."""

    for name, value, ok, want in (
        ("b", b, b >= 1, ">= 1"),
        ("d", d, d >= 2, ">= 2"),
        ("repeats", repeats, repeats >= 1, ">= 1"),
        ("alpha", alpha, alpha >= 0, ">= 0"),
    ):
        if not ok:
            raise ValueError(f"{name}: must be {want}, got {value}")
    if synthetic:
        cyc = datasets.synthetic_cycles()
    else:
        cyc = datasets.action_cycles(
            "walk", data, split=None, straight=True if straight else None, synthetic_fallback=synthetic_fallback
        )
    gs = prepare(cyc.joints, cyc.subject, b=b, names=cyc.names())
    if d > gs.X.shape[1]:
        raise ValueError(f"d: {d} frames is longer than a cycle (F={gs.X.shape[1]})")
    res = identify(gs, d=d, repeats=repeats, key=jax.random.PRNGKey(seed), alpha=alpha, progress=progress)
    out = dict(
        source=cyc.source,
        trials=cyc.read,
        subjects=list(gs.subjects),
        cycles_per_subject={s: int((gs.subject == k).sum()) for k, s in enumerate(gs.subjects)},
        F=int(gs.X.shape[1]),
        b=gs.space.b,
        d=d,
        repeats=repeats,
        alpha=alpha,
        full_cycle_accuracy=res.full_cycle_accuracy,
        subsequence_accuracy=res.subsequence_accuracy,
        full_cycle_diag_mean=res.full_cycle_diag_mean,
        subsequence_diag_mean=res.subsequence_diag_mean,
        n_full_tests=res.n_full_tests,
        n_subseq_tests=res.n_subseq_tests,
        confusion_full=res.confusion_full.round(2).tolist(),
        confusion_subseq=res.confusion_subseq.round(2).tolist(),
    )
    if plot:
        plots_model.gait_confusions(res, plot)
        out["plot"] = plot
    return out, res
