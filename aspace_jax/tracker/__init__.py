"""The particle-filter tracker of thesis ch. 5 (Algorithm 5.1) and its variants
(PFT, NPFT, generic PF, §6.3.4), as a composable kernel.

    config = TrackerConfig.defaults("pft")          # static: N, b_filt, variant, ...
    params = TrackerParams.defaults()               # arrays: alpha, gamma, k, noise_scale
    trk = build(model, config, params)              # parts optional: proposal=, log_likelihood=, resample=
    state = trk.init(key, initial_postures)
    state, out = trk.step(state, observation, context)
    state, outs = trk.run(state, observations, contexts)        # lax.scan of step
    state, outs = trk.run_batch(keys, initial_postures, observations, contexts)
    result = track_sequence(key, model, joints_gt, "lateral", joint_ids, config, params, runs=30)

The modules: `filter` (`build` and the kernel's functions), `proposals`, `dynamics`,
`posture_filter` and `rejection` (steps 2-4), `likelihood` (step 5), `resampling`
(step 1), `differentiable` (the gradient mode), `state` (the types and the parts'
`typing.Protocol`s), `observations` (synthetic observations), `sequence` (the §6.3.4
protocol), `batch` (its compiled batch of runs), `sharding` (devices and processes),
`watchdog` (a multi-process run that loses a process ends), `person` (the person's
offset).
"""

from aspace_jax.tracker import proposals
from aspace_jax.tracker.filter import build, weighted_mean
from aspace_jax.tracker.observations import make_contexts, observe
from aspace_jax.tracker.proposals import Proposal
from aspace_jax.tracker.rejection import redraw_budgets
from aspace_jax.tracker.sequence import ProtocolInputs, TrackResult, protocol, track_result, track_sequence
from aspace_jax.tracker.state import (
    Context,
    LogLikelihood,
    Observation,
    ProposalFunction,
    ProposalSample,
    Resampler,
    StateLogLikelihood,
    StepOutput,
    Tracker,
    TrackerConfig,
    TrackerParams,
    TrackerState,
)

__all__ = [
    "Proposal",
    "ProtocolInputs",
    "TrackResult",
    "build",
    "make_contexts",
    "observe",
    "proposals",
    "protocol",
    "redraw_budgets",
    "track_result",
    "track_sequence",
    "weighted_mean",
    "Context",
    "LogLikelihood",
    "Observation",
    "ProposalFunction",
    "ProposalSample",
    "Resampler",
    "StateLogLikelihood",
    "StepOutput",
    "Tracker",
    "TrackerConfig",
    "TrackerParams",
    "TrackerState",
]
