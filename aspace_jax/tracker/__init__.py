"""The particle-filter tracker of thesis ch. 5 (Algorithm 5.1) and its variants
(PFT, NPFT, generic PF, §6.3.4).

    config = TrackerConfig.defaults("pft")          # static: N, b_filt, variant, ...
    params = TrackerParams.defaults()               # arrays: alpha, gamma, k, noise_scale
    state = init(key, model, initial_postures, config, params)
    state, out = step(state, obs, ctx, model, config, params)
    outs = run(key, model, initial_postures, observations, contexts, config, params)
    outs = run_batch(keys, model, initial_postures, observations, contexts, config, params)
    result = track_sequence(key, model, joints_gt, "lateral", joint_ids, config, params, runs=30)
"""

from aspace_jax.tracker.filter import (
    TRACE_COUNTS,
    TrackResult,
    init,
    make_contexts,
    observe,
    run,
    run_batch,
    step,
    track_sequence,
    weighted_mean,
)
from aspace_jax.tracker.state import (
    Context,
    Observation,
    StepOutput,
    TrackerConfig,
    TrackerParams,
    TrackerState,
)

__all__ = [
    "TRACE_COUNTS", "TrackResult", "init", "make_contexts", "observe", "run", "run_batch", "step",
    "track_sequence", "weighted_mean", "Context", "Observation", "StepOutput", "TrackerConfig",
    "TrackerParams", "TrackerState",
]
