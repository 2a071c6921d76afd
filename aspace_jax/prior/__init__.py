"""The action-specific motion prior of thesis ch. 4: the action model Γ = {Ψ̄, σ_t, v_t, Σ_t}
learnt from synchronised performances, and what the tracker asks of it (ch. 5).

    model, info = learn_from_motions(cycles, b=5, d=10)   # §4.2-4.4, `from_motions`
    save(model, "walk.npz"); model = load("walk.npz")      # the .npz file, `model_file`
    model = resample_rate(model, 60.0)                     # another frame rate, `frame_rate`
    both = combine([walk, run], ["walk", "run"])           # several actions, `combined`
    j = successor(model, i)                                # frames inside an action, `frame_index`
    log_s = log_similarity(model, history)                 # eq. 5.4, `matching`

The modules, each after what it computes: `action_model` (the types and eq. 4.25-4.30),
`frame_index`, `combined`, `frame_rate`, `model_file`, `from_motions`, `sync` (the DSI trellis,
§4.3), `matching` (§5.3.1) and `population` (the prior of a person's offset).  The
reports of `training` (JSON-ready summaries, figures) read the catalogue and draw with
matplotlib, so they are imported from `aspace_jax.prior.training` itself.
"""

from aspace_jax.prior import matching, population, sync
from aspace_jax.prior.action_model import (
    DEFAULT_FPS,
    ActionModel,
    ActionNames,
    Segments,
    constant_velocity_errors,
    directions,
    learn,
    make_segments,
    normalise,
    one_step_errors,
    regularise_cov,
    smooth_junction,
    unit_steps,
)
from aspace_jax.prior.combined import combine, select, split
from aspace_jax.prior.frame_index import (
    at_position,
    fractional_frames,
    frame_action,
    frame_segments,
    free_dims,
    offset_frames,
    predecessor,
    successor,
)
from aspace_jax.prior.frame_rate import resample_rate
from aspace_jax.prior.from_motions import learn_actions, learn_from_motions
from aspace_jax.prior.matching import (
    DEFAULT_ALPHA,
    log_similarity,
    log_similarity_split,
    match_probabilities,
    sample_match,
    window_indices,
    window_postures,
    window_terms,
)
from aspace_jax.prior.model_file import FORMAT_VERSION, KIND, from_arrays, load, save
from aspace_jax.prior.population import prior_cov, subject_offsets
from aspace_jax.prior.sync import SyncResult, natural_cubic_spline, resample, resample_all, synchronise

__all__ = [
    # the model and its learning (action_model)
    "ActionModel",
    "ActionNames",
    "Segments",
    "DEFAULT_FPS",
    "make_segments",
    "learn",
    "unit_steps",
    "normalise",
    "directions",
    "smooth_junction",
    "regularise_cov",
    "one_step_errors",
    "constant_velocity_errors",
    # frames inside an action (frames)
    "frame_segments",
    "offset_frames",
    "successor",
    "predecessor",
    "fractional_frames",
    "at_position",
    "frame_action",
    "free_dims",
    # several actions (combined)
    "combine",
    "split",
    "select",
    # another frame rate (frame_rate)
    "resample_rate",
    # the model file (model_file)
    "FORMAT_VERSION",
    "KIND",
    "save",
    "load",
    "from_arrays",
    # training from motions (from_motions)
    "learn_from_motions",
    "learn_actions",
    # synchronisation (sync)
    "sync",
    "SyncResult",
    "synchronise",
    "resample",
    "resample_all",
    "natural_cubic_spline",
    # matching (matching)
    "matching",
    "DEFAULT_ALPHA",
    "window_indices",
    "window_postures",
    "window_terms",
    "log_similarity",
    "log_similarity_split",
    "sample_match",
    "match_probabilities",
    # the population prior of a person's offset (population)
    "population",
    "subject_offsets",
    "prior_cov",
]
