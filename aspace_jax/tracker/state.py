"""The tracker's configuration, parameters, state, inputs and outputs (ch. 5), and the
signatures of its pluggable parts.

`TrackerConfig` is static and hashable (it fixes shapes and code
paths; changing it recompiles once), `TrackerParams` holds the arrays that may carry
gradients (changing them never recompiles), the rest are NamedTuples of arrays.
`ProposalFunction`, `ProposalSample`, `LogLikelihood`, `StateLogLikelihood` and
`Resampler` are the `typing.Protocol`s a part passed to `tracker.build` follows.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Callable, NamedTuple, Protocol

import jax.numpy as jnp
import numpy as np

from aspace_jax.core.camera import Camera
from aspace_jax.core.files import read_toml

VARIANTS = ("pft", "npft", "generic")
RESAMPLING = ("multinomial", "systematic")
#: what a slot the rejection redraws could not fill holds (`TrackerConfig.fallback`)
FALLBACKS = ("nearest", "keep")


@dataclass(frozen=True)
class TrackerConfig:
    """Static settings (frozen and hashable: a static jit argument).  Checked on
    construction: a bad value raises ValueError naming the field.

    n_particles: N (thesis default 500);  b_filt: dimensions checked by the posture
    filter (eq. 5.7; default 3 for the PFT; the NPFT and generic PF have none, 0);  max_rounds: bounds the rejection
    redraws of one frame to max_rounds·N predictions in all, max_rounds per slot on
    average, so a frame the prior does not fit costs a bounded multiple of one that it
    fits (default 8; the thesis redraws until accepted: 100 with fallback 'keep' comes
    close);  fallback: what a slot still rejected when the frame's total is spent
    holds, 'nearest' (the nearest posture the proposal admits, its ``admissible``:
    eq. 5.7's band edge; a rejected prediction handed on would be rejected again next
    frame, and the particles drift off the prior) or 'keep' (its last rejected
    prediction); either way it is counted in `StepOutput.hit_bound`.  max_rounds 1 draws
    no redraws and so no fallback: the first round as drawn;
    resampling: the scheme of `build`'s default resampler, 'multinomial' (thesis)
    or 'systematic';  variant: 'pft' | 'npft' | 'generic' (§6.3.4), the default proposal of
    `build`;  unlabeled: observed points carry no joint labels and are matched to the
    nearest projected joint (eq. 5.9);  d: history length of the matching (eq. 5.4,
    thesis 10; must equal the model's);  round_fraction: after the first full round,
    the first rejection stage draws ceil(round_fraction·N) predictions, each later
    stage half as many (see `rejection.redraw_budgets`);  round_stages: the most such
    static stages before the fallback while_loop (both are performance knobs: results
    are the same in distribution for any values);  rates: the playback rates at which
    the match (eq. 5.4-5.5) compares the history with every window of Ψ̄ (default
    (1.0,), the thesis's: the performer moves at the mean performance's pace); with
    several, a particle draws its window and its rate jointly and advances by its rate
    (`proposals.learnt`), so a faster or slower performer is followed;  reduction: how
    the default likelihood (eq. 5.10) combines the observed points' distances, 'sum'
    (the thesis's equation) or 'mean' (`likelihood` says why the sum).
    """

    n_particles: int = 500
    b_filt: int | None = None
    max_rounds: int = 8
    fallback: str = "nearest"
    resampling: str = "multinomial"
    variant: str = "pft"
    unlabeled: bool = False
    d: int = 10
    round_fraction: float = 0.5
    round_stages: int = 3
    rates: tuple = (1.0,)
    reduction: str = "sum"

    def __post_init__(self):
        rates = self.rates
        if isinstance(rates, (int, float, np.number)) and not isinstance(rates, bool):
            rates = (rates,)
        try:
            rates = tuple(float(r) for r in rates)
        except (TypeError, ValueError):
            raise ValueError(f"rates: expected a sequence of positive numbers, got {self.rates!r}") from None
        if not rates or not all(math.isfinite(r) and 0.1 <= r <= 4.0 for r in rates) or len(set(rates)) != len(rates):
            raise ValueError(f"rates: expected distinct playback rates in [0.1, 4], got {self.rates!r}")
        object.__setattr__(self, "rates", rates)
        if self.variant not in VARIANTS:
            raise ValueError(f"variant: expected one of {VARIANTS}, got {self.variant!r}")
        if self.reduction not in ("sum", "mean"):
            raise ValueError(f"reduction: expected 'sum' or 'mean', got {self.reduction!r}")
        if self.fallback not in FALLBACKS:
            raise ValueError(f"fallback: expected one of {FALLBACKS}, got {self.fallback!r}")
        if self.resampling not in RESAMPLING:
            raise ValueError(f"resampling: expected one of {RESAMPLING}, got {self.resampling!r}")
        if self.b_filt is None:  # the variant's own: the PFT filters 3 dimensions, the others none
            object.__setattr__(self, "b_filt", 3 if self.variant == "pft" else 0)
        elif self.variant != "pft" and not isinstance(self.b_filt, bool) and self.b_filt != 0:
            raise ValueError(
                f"b_filt: the {self.variant!r} variant has no posture filter, so b_filt must be 0, got {self.b_filt}"
            )
        for name, low in (("n_particles", 1), ("b_filt", 0), ("max_rounds", 1), ("d", 3), ("round_stages", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise ValueError(f"{name}: expected an integer, got {v!r}")
            if int(v) < low:
                why = " (the history needs two estimates)" if name == "d" else ""
                raise ValueError(f"{name}: expected >= {low}{why}, got {v}")
        if not 0.0 < float(self.round_fraction) <= 1.0:
            raise ValueError(f"round_fraction: expected a fraction in (0, 1], got {self.round_fraction}")

    @classmethod
    def defaults(cls, variant: str = "pft", **overrides) -> "TrackerConfig":
        """Thesis defaults (N=500, d=10, b_filt=3 for PFT; b_filt=0 for NPFT/generic)."""
        if variant not in VARIANTS:
            raise ValueError(f"variant: expected one of {VARIANTS}, got {variant!r}")
        base = dict(variant=variant, b_filt=3 if variant == "pft" else 0)
        base.update(overrides)
        return cls(**base)

    def replace(self, **changes) -> "TrackerConfig":
        """A copy with some fields changed (checked again)."""
        return dataclasses.replace(self, **changes)

    def validate(self) -> "TrackerConfig":
        """Return self (a TrackerConfig is checked when it is made)."""
        return self


class TrackerParams(NamedTuple):
    """Differentiable parameters (arrays; changing them never recompiles).

    alpha: () direction exponent α of the similarity (eq. 5.4, thesis 30);
    gamma: () likelihood sharpness γ in 1/m (eq. 5.10, thesis 80);
    k: () posture-filter width k₁ in standard deviations (eq. 5.7, thesis 3);
    noise_scale: () factor on the diffusion η(Σ) (eq. 5.6; 1 = the learnt Σ).
    """

    alpha: jnp.ndarray
    gamma: jnp.ndarray
    k: jnp.ndarray
    noise_scale: jnp.ndarray

    @classmethod
    def defaults(cls, **overrides) -> "TrackerParams":
        """Thesis defaults α=30, γ=80, k=3, noise_scale=1."""
        vals = dict(alpha=30.0, gamma=80.0, k=3.0, noise_scale=1.0)
        vals.update(overrides)
        return cls(**{k: jnp.asarray(v, dtype=jnp.result_type(float)) for k, v in vals.items()})

    @classmethod
    def from_toml(cls, path) -> "TrackerParams":
        """Read a [tracker] table (alpha, gamma, k, noise_scale; missing keys keep the
        thesis defaults).  Raises ValueError naming the file and key."""

        raw = read_toml(path, "parameter")
        tab = raw.get("tracker")
        if not isinstance(tab, dict):
            raise ValueError(f"{path}: missing table [tracker]")
        vals = {}
        for k, v in tab.items():
            if k not in cls._fields:
                raise ValueError(f"{path}: unknown key 'tracker.{k}'; expected {sorted(cls._fields)}")
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"{path}: key 'tracker.{k}' must be a number, got {v!r}")
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{path}: key 'tracker.{k}' must be a positive finite number, got {v!r}")
            vals[k] = float(v)
        return cls.defaults(**vals)

    def to_toml(self, comment: str = "") -> str:
        """The [tracker] table that `from_toml` reads (comment lines first)."""
        lines = [f"# {c}" for c in comment.splitlines()] if comment else []
        lines.append("[tracker]")
        for f in self._fields:
            v = float(getattr(self, f))
            if not math.isfinite(v):
                raise ValueError(f"params: {f} is not finite ({v})")
            lines.append(f"{f} = {v!r}")
        return "\n".join(lines) + "\n"


class TrackerState(NamedTuple):
    """The filter's state after frame t (pytree of arrays).

    particles: (N,b) φ_t in aSpace coordinates;  log_weights: (N,) unnormalised log
    weights log p(I_t | φ_t) (eq. 5.10; in the differentiable mode plus the gradient
    factors of `differentiable`, and the proposal's aux["log_weight"]);  history: (d−1,b) the estimates
    φ̂_{t−d+1..t−1} that precede the particles' frame (Algorithm 5.1 builds
    Φ = (φ̂_{t−d+1}, …, φ̂_{t−1}, φ_t));  estimate: (b,) φ̂_t (eq. 5.3);  key: PRNG key;
    cache: what the proposal precomputes from the history for the next frame (the
    PFT/NPFT: the (F,) window sums of eq. 5.4; the generic PF: nothing).  It travels in
    the scan carry, a materialised buffer, so XLA cannot fuse (and repeat) it into the
    N×F match kernel.  None means "not computed yet": `step` computes it (set it to
    None after changing the history of a state by hand, or it is stale);
    aux: the proposal's per-particle state (a dict of (N,…) arrays; the PFT/NPFT:
    "window", the successor window each particle was propagated to).  None: not set
    yet (`step` sets it).
    """

    particles: jnp.ndarray
    log_weights: jnp.ndarray
    history: jnp.ndarray
    estimate: jnp.ndarray
    key: jnp.ndarray
    cache: Any = None
    aux: Any = None


class Observation(NamedTuple):
    """2D evidence of one frame.

    points2d: (J,2) pixels;  mask: (J,) bool, True where the point is observed.
    Labeled mode (default): J = 15 and row j is joint j.  Unlabeled mode
    (`TrackerConfig.unlabeled`): J is any number of detections, each matched to its
    nearest projected joint (eq. 5.9).  Non-finite points count as missing.
    """

    points2d: jnp.ndarray
    mask: jnp.ndarray


class Context(NamedTuple):
    """What the thesis takes from ground truth for one frame (§6.3.4).

    camera: the Camera;  root: (3,) pelvis position in the performance frame (m);
    lengths: (12,) the subject's limb lengths (m).
    """

    camera: Camera
    root: jnp.ndarray
    lengths: jnp.ndarray


class StepOutput(NamedTuple):
    """Per-frame diagnostics (stacked over frames by `run`).

    estimate: (b,) φ̂_t (eq. 5.3);  joints: (15,3) its 3D joints (reconstruct + FK with
    the context's lengths and root);  draws_per_accept: () predictions drawn per accepted
    particle (the thesis's 'prediction acceptance ratio', fig. 6.5b);  hit_bound: ()
    share of slots still rejected when the frame's max_rounds·N predictions are spent
    (under `TrackerConfig.fallback` 'nearest' they hold the nearest admissible posture);
    ess: () effective sample size 1/Σπ²;  log_lik: () log of the mean unnormalised
    weight, log (1/N) Σ p(I_t|φ_n) (0 when nothing is observed);  observed: () bool,
    False when the frame had no valid observation (every point masked or non-finite):
    its estimate is the prior's prediction alone, not evidence (always True for an
    observation that is not an `Observation`);  action_posterior: (A,) the weight share
    of each of the model's actions (the action of each particle's window; uniform when
    the proposal keeps no window; (1,) ones for a model of one action);  rate: () the
    weighted mean playback rate of the particles (`TrackerConfig.rates`; the single
    rate when there is one).
    """

    estimate: jnp.ndarray
    joints: jnp.ndarray
    draws_per_accept: jnp.ndarray
    hit_bound: jnp.ndarray
    ess: jnp.ndarray
    log_lik: jnp.ndarray
    observed: jnp.ndarray
    action_posterior: jnp.ndarray
    rate: jnp.ndarray


class Tracker(NamedTuple):
    """A built tracker (`tracker.build`): four pure functions, `filter.init`, `step`, `run`
    and `run_batch` bound (`functools.partial`) to the model, the config, the parameters
    and the parts.  None is jitted: wrap them in `jax.jit` (or call them inside a jitted
    function, which also keeps the parameters traced).

    init(key, initial_postures) -> TrackerState
        initial_postures (d,b) oldest first, or a pair ((d−1,b), (b,)).
    step(state, observation, context) -> (TrackerState, StepOutput)
        one frame of Algorithm 5.1.
    run(state, observations, contexts) -> (TrackerState, StepOutput)
        `step` scanned over frames (`lax.scan`): leaves with a leading T axis; equal to a
        Python loop of `step`.
    run_batch(keys, initial_postures, observations, contexts, batch_sequences=False, devices=None)
        -> (TrackerState, StepOutput): vmap of init + run over keys (R,); with
        batch_sequences (a Python bool: under jit, a static argument) the other
        arguments carry a leading R axis, else every run tracks the same sequence.
        With several devices (`sharding.devices`) the runs are split over them.
    """

    init: Callable
    step: Callable
    run: Callable
    run_batch: Callable


# ----------------------------------------------------------------------------- pluggable parts


class ProposalFunction(Protocol):
    """A proposal as a plain function (Algorithm 5.1 steps 2-4; `proposals.from_function`
    wraps it).  One prediction per parent: the filter redraws the rejected ones (eq. 5.7)."""

    def __call__(self, key, state: TrackerState, parents, context: Context) -> tuple[Any, Any, dict]:
        """key: PRNG key;  state: the particles at t−1;  parents: (M,) int32 indices into
        them;  context: frame t's.  -> (predictions (M,b) of the state's dtype, accepted
        (M,) bool, aux: {} or {"log_weight": (M,)}, added to the predictions' log weights)."""
        ...


class ProposalSample(Protocol):
    """The draw of a `proposals.Proposal` (its ``sample``): a `ProposalFunction` that also
    gets the frame's tables (``prepare(state, context)``, computed once per frame)."""

    def __call__(self, key, state: TrackerState, parents, context: Context, tables: Any) -> tuple[Any, Any, dict]:
        """-> (predictions (M,b), accepted (M,) bool, aux: a dict of (M,…) per-prediction
        arrays, kept per slot through the redraws; "log_weight" (M,) is added to the log
        weights, the other entries become `TrackerState.aux`)."""
        ...


class LogLikelihood(Protocol):
    """The observation model (Algorithm 5.1 step 5; default eq. 5.10, `likelihood.eq_5_10`).
    A `likelihood.Likelihood` follows it and adds a fast path on aSpace coordinates."""

    def __call__(self, joints, observation: Observation, context: Context, params: TrackerParams) -> Any:
        """joints: (N,15,3) the particles' joints in the performance frame (m).  -> (N,)
        unnormalised log weights (NaN counts as −inf)."""
        ...


class StateLogLikelihood(Protocol):
    """The function of a `likelihood.StateLikelihood`: a log-likelihood that reads the
    particles' proposal state as well as φ (root and heading in `world`)."""

    def __call__(self, particles, aux: dict, observation: Any, context: Any, params: TrackerParams) -> Any:
        """particles (N,b); aux: the new particles' `TrackerState.aux`.  -> (N,) log weights."""
        ...


class Resampler(Protocol):
    """Resampling by weight (Algorithm 5.1 step 1; `resampling.multinomial` / `systematic`)."""

    def __call__(self, key, log_weights, n: int) -> Any:
        """log_weights: (N,) unnormalised.  -> (n,) int32 indices drawn ∝ exp(log_weights)."""
        ...
