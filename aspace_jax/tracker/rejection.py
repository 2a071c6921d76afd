"""The posture filter's redraws (Algorithm 5.1 step 4, eq. 5.7), vectorised.

A rejected slot redoes steps 1-3 with a new parent, match and noise until one is
accepted, the frame drawing at most max_rounds·N predictions.  The first round covers
all N slots (`filter.first_round`); then stages with static budgets D (`redraw_budgets`:
ceil(round_fraction·N), halving, then a `lax.while_loop` at the last budget until no slot
is pending, each pass of it several such stages drawn at once, `redraw_stages`) each draw
D i.i.d. predictions, and the j-th accepted one fills the j-th pending slot.  Every
redraw is an i.i.d. draw from the same proposal, so each rejected slot ends with a draw
from the proposal restricted to the band, and the number of predictions drawn (counted
up to the one that filled the last slot) has the distribution of the thesis's
slot-by-slot redraw.  A slot still rejected when the
frame's total is spent keeps its rejected prediction; the share of such slots is
reported (`StepOutput.hit_bound`).

Redrawn parents are always multinomial (the thesis's "a new particle is stochastically
selected"); systematic resampling applies to the first round only.

The slots of a frame: (φ′ (N,b), aux, parent (N,), redrawn (N,)); a stage's carry:
(slots, accepted (N,), predictions drawn so far (), key).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from aspace_jax.tracker import resampling
from aspace_jax.tracker.state import TrackerConfig

#: the most predictions one pass of the last redraw loop draws when it runs several of its
#: stages at once (`redraw_stages`): below a few thousand a draw costs little more than
#: the pass's own fixed work, above it the draws dominate and a pass that overshoots
#: wastes them (benchmarks/README.md)
PASS_PREDICTIONS = 4096


def redraw_budgets(config: TrackerConfig):
    """Static draw budgets of the rejection stages after the first round.

    The first stage draws D₁ = ceil(round_fraction·N) predictions, each later one half
    as many, down to a floor of min(D₁, 32), for at most `round_stages` stages; the last
    budget is also that of the fallback `lax.while_loop` that runs until every slot is
    accepted or at the bound.  -> tuple of ints."""
    N = int(config.n_particles)
    D = max(1, min(N, math.ceil(float(config.round_fraction) * N)))
    floor_ = min(D, 32)
    out = [D]
    while len(out) < int(config.round_stages) and D > floor_:
        D = max(floor_, math.ceil(D / 2))
        out.append(D)
    return tuple(out)


def max_total(config: TrackerConfig) -> int:
    """The most predictions one frame draws, max_rounds·N (an int32 count)."""
    return min(int(config.max_rounds) * int(config.n_particles), 2**31 - 1)


def fill(filled, idx, new, old):
    """Slot n takes new[idx[n]] where filled[n] (every leaf of a pytree)."""
    return jax.tree_util.tree_map(
        lambda a, b: jnp.where(filled.reshape(filled.shape + (1,) * (a.ndim - 1)), a[idx], b), new, old
    )


def redraw_stage(carry, D: int, sample, res_cdf, max_total: int, track_parents: bool, budget=None):
    """One rejection stage with a static budget of D predictions.

    carry: (slots, ok (N,), predictions drawn so far (), key) with slots = (φ′ (N,b),
    aux, parent (N,), redrawn (N,)).  The stage draws D i.i.d. predictions (new parent,
    then ``sample(key, parents (D,)) -> (φ′, accepted, aux)``); the j-th accepted one goes
    to the j-th pending slot (lowest-numbered first).  It counts the predictions up to
    the one that filled the last pending slot (the rest were never needed), else all of
    them, and never draws past the frame's total of max_total.  track_parents: also
    record each filled slot's new parent and mark it redrawn (the gradient mode's
    resampling factors need them).  budget (traced int ≤ D, default D): only the first
    ``budget`` of the D predictions take part, which is the stage of budget ``budget``
    exactly (`redraw_until_accepted`).  Nothing changes when no slot is pending."""
    slots, ok, total, key = carry
    dtype = slots[0].dtype
    key, k_par, k_pred = jax.random.split(key, 3)
    # redrawn parents are always multinomial (the thesis's "a new particle is
    # stochastically selected")
    new_parents = resampling.multinomial_from_cdf(res_cdf, jax.random.uniform(k_par, (D,), dtype=dtype))
    cand = sample(k_pred, new_parents)
    budget = jnp.minimum(D if budget is None else budget, max_total - total)
    return _fill_pending(slots, ok, total, cand, new_parents, budget, track_parents) + (key,)


def redraw_stages(carry, D: int, K: int, sample, res_cdf, max_total: int):
    """K consecutive stages of budget D (`redraw_stage`) drawn at once: the K stages'
    keys are the chain the stages split one after another, their K·D predictions are
    drawn together (the proposal vmapped over the stages' keys), and the j-th accepted
    of them, in stage order, fills the j-th pending slot.  That is what the K stages do
    in turn: each fills the lowest-numbered slots still pending with its accepted
    predictions in order, and the count adds D for a stage that fills none of the last
    and stops at the one that fills it.  A stage after that one, or past the frame's
    max_total, is drawn and not used, as the stages in turn would not draw it.  Same
    carry as `redraw_stage` (no parents tracked: the fast filter's loop).

    ``sample`` runs under `jax.vmap` over the K keys, so a proposal's sample must be
    vmappable (as it must for `filter.run_batch`).  The draws are the stages' own; in
    the last bit a vmapped proposal may round differently, which in float32 can move a
    prediction lying on its band's edge across it."""
    slots, ok, total, key = carry
    dtype = slots[0].dtype

    def split(k, _):
        k, k_par, k_pred = jax.random.split(k, 3)
        return k, (k_par, k_pred)

    key, (k_pars, k_preds) = jax.lax.scan(split, key, None, length=K)
    u = jax.vmap(lambda k: jax.random.uniform(k, (D,), dtype=dtype))(k_pars)
    new_parents = resampling.multinomial_from_cdf(res_cdf, u.reshape(K * D)).reshape(K, D)
    cand = jax.vmap(sample)(k_preds, new_parents)
    cand = jax.tree_util.tree_map(lambda a: a.reshape((K * D,) + a.shape[2:]), cand)
    budget = jnp.minimum(K * D, max_total - total)
    return _fill_pending(slots, ok, total, cand, new_parents.reshape(K * D), budget, False) + (key,)


def _fill_pending(slots, ok, total, cand, new_parents, budget, track_parents: bool):
    """The pending slots filled by the accepted candidates among the first ``budget`` of
    cand = (φ′ (D,b), accepted (D,), aux) in order, and the count (`redraw_stage`).
    -> (slots, ok (N,), total ())."""
    cand_phi, cand_ok, cand_aux = cand
    D = cand_ok.shape[0]
    pend = ~ok
    pos = jnp.cumsum(pend.astype(jnp.int32)) - 1  # rank of each pending slot
    n_pend = pos[-1] + 1
    j = jnp.arange(D, dtype=jnp.int32)
    acc = cand_ok & (j < budget)
    rank = jnp.cumsum(acc.astype(jnp.int32)) - 1  # rank of each accepted prediction
    n_acc = rank[-1] + 1
    which = jnp.zeros((D,), jnp.int32).at[jnp.where(acc, rank, D)].set(j, mode="drop")  # j-th accepted
    filled = pend & (pos < n_acc)
    idx = which[jnp.clip(pos, 0, D - 1)]
    if track_parents:
        slots = fill(filled, idx, (cand_phi, cand_aux, new_parents, jnp.ones((D,), bool)), slots)
    else:
        slots = fill(filled, idx, (cand_phi, cand_aux), slots[:2]) + slots[2:]
    used = jnp.where(n_acc >= n_pend, which[jnp.clip(n_pend - 1, 0, D - 1)] + 1, budget)
    return slots, ok | filled, total + jnp.where(n_pend > 0, used, 0)


def redraw_until_accepted(slots, ok, total, key, sample, res_cdf, config: TrackerConfig):
    """The fast filter's redraws: each stage of `redraw_budgets` but the last runs once
    if some slot is pending, then a `lax.while_loop` at the last budget until every slot
    is accepted or the frame's max_rounds·N predictions are spent.  Not reverse-mode
    differentiable (the gradient mode runs the static stages alone).
    -> (slots, ok (N,), predictions drawn ())."""
    limit = max_total(config)
    budgets = redraw_budgets(config)

    def pending_any(c):
        _, ok_, total_, _ = c
        return jnp.any(~ok_) & (total_ < limit)

    carry = (slots, ok, total, key)
    staged = budgets[:-1]
    if staged:
        # The stages before the last share one body that draws the first stage's D₁
        # predictions and lets the first D_s of them take part: the program holds one
        # copy of the proposal for all of them instead of one per stage, so it is
        # smaller and compiles faster.  The draws are those of a stage of D_s: JAX's
        # partitionable threefry (the default) draws each element from its own index,
        # so the first D_s of D₁ draws are the D_s draws (with it switched off they are
        # other i.i.d. draws, as valid).  The loop stops at the first stage that finds
        # no slot pending, as the stages do (inside vmap: when no run needs it).
        sizes = jnp.asarray(staged, jnp.int32)

        def stage(c):
            s, inner = c
            return s + 1, redraw_stage(inner, staged[0], sample, res_cdf, limit, False, budget=sizes[s])

        carry = jax.lax.while_loop(
            lambda c: (c[0] < len(staged)) & pending_any(c[1]), stage, (jnp.asarray(0, jnp.int32), carry)
        )[1]
    # the last stage runs at the loop's budget: "once if pending, then while pending" is
    # the loop alone, which spares the program a copy of the proposal.  Each pass runs K
    # of its stages at once (`redraw_stages`: the same draws), as many as the first
    # stage's size and PASS_PREDICTIONS hold: where the prior fits badly the loop runs
    # many passes, and at small D one draw of K·D costs little more than one of D
    last = budgets[-1]
    K = max(1, min(budgets[0], PASS_PREDICTIONS) // last)
    if K > 1:
        body = lambda c: redraw_stages(c, last, K, sample, res_cdf, limit)  # noqa: E731
    else:
        body = lambda c: redraw_stage(c, last, sample, res_cdf, limit, False)  # noqa: E731
    carry = jax.lax.while_loop(pending_any, body, carry)
    slots, ok, total, _ = carry
    return slots, ok, total


def acceptance(ok, total, dtype):
    """The frame's diagnostics of the redraws: predictions drawn per accepted particle
    (fig. 6.5b's prediction acceptance ratio) and the share of slots still rejected.
    ok (N,) bool, total () -> (draws per accepted particle (), hit_bound ())."""
    n_ok = jnp.sum(ok)
    draws = total.astype(dtype) / jnp.maximum(n_ok, 1).astype(dtype)
    hit_bound = jnp.mean((~ok).astype(dtype))
    return draws, hit_bound
