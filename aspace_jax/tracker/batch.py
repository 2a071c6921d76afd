"""The default tracker's batch of runs as one compiled program (the experiments' entry
point, through `sequence.track_sequence`).

`default_batch` is `build(model, config, params).run_batch` under `jax.jit`, with the
config, the batch layout and the device mesh static and the model and parameters traced,
so new values never recompile; `batch_outputs` calls it on the devices of a
`sharding.devices` choice.  `trace_count` says how many programs were traced so far
(one per config, shapes, dtypes and device choice).
"""

from __future__ import annotations

from functools import partial

import jax

from aspace_jax.tracker import sharding
from aspace_jax.tracker.filter import build

_traces = 0  # times `default_batch` was traced (`trace_count`)


def trace_count() -> int:
    """How many times `default_batch` has been traced in this process: each call with a
    new config, batch layout, shapes, dtypes or device mesh traces (and compiles) it once;
    calls with new model or parameter values only reuse the program."""
    return _traces


@partial(jax.jit, static_argnames=("config", "batch_sequences", "mesh"))
def default_batch(keys, model, params, initial_postures, observations, contexts, config, batch_sequences, mesh):
    """The default tracker's `run_batch` outputs (StepOutput, leaves (R,T,…)), jitted.

    mesh: None for one device (the plain vmap), else the `sharding.batch_mesh` the runs
    are split over; the outputs are then replicated on every device.  Call it through
    `batch_outputs`; `lower` it with the same arguments to read the program."""
    global _traces
    _traces += 1
    trk = build(model, config, params)
    # mesh None: one device, the plain vmap (a one-device list, since None would mean the
    # process-wide choice)
    outs = trk.run_batch(
        keys,
        initial_postures,
        observations,
        contexts,
        batch_sequences,
        devices=jax.local_devices()[:1] if mesh is None else mesh,
    )[1]
    if mesh is not None:
        # every device (so every process) gets all runs: the outputs are small next to the
        # work, and one process can then read and write them all
        outs = sharding.replicate(outs, mesh)
    return outs


def batch_outputs(
    keys, model, params, initial_postures, observations, contexts, config, batch_sequences=False, devices=None
):
    """The default tracker's `run_batch` outputs (StepOutput, leaves (R,T,…)), compiled
    once per config, shapes and device choice (model and params are traced arguments,
    so new values never recompile).

    devices: as `sharding.devices` (default: the process-wide choice, else all devices).
    With more than one, the R runs (and with batch_sequences the sequences) are split
    over them (`sharding.shard_batch`) and the outputs gathered: single-device arrays
    on every process, equal to the one-device outputs (in float32 up to XLA's
    batch-size-dependent rounding, see `sharding`)."""
    mesh = sharding.batch_mesh(devices)
    outs = default_batch(
        keys, model, params, initial_postures, observations, contexts, config, bool(batch_sequences), mesh
    )
    return outs if mesh is None else sharding.to_local(outs)
