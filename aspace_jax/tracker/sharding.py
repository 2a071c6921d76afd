"""Batches of tracker runs over several devices and processes.

The runs of a batch (`tracker.build(...).run_batch`, `tracker.track_sequence` and every
experiment built on them) are independent, so they split over a one-axis
`jax.sharding.Mesh` without any communication: `shard_batch` pads the run axis to a
multiple of the device count (repeating the last run), gives each device its block of
runs with `jax.shard_map` and drops the padding afterwards.  Each device computes its
block exactly as one device computes that block alone.  Against one device computing
all R runs in one batch the results are the same, except that in float32 XLA's CPU
backend lets YNNPACK pick a dot product's summation order from the batch size, so a
last-bit difference can appear and grow through resampling (statistically the same
runs; ``XLA_FLAGS=--xla_cpu_experimental_ynn_fusion_type=`` removes it).

Which devices: a `devices` argument (None, an int, a sequence of devices or a Mesh,
see `devices`), whose default None is the process-wide choice of `set_devices` (the
CLI's ``--devices N``), else every device of every process.  One device means no mesh,
no padding and no sharding: the plain vmap.

Several processes (hosts): `initialize` starts `jax.distributed` from arguments or the
environment; then `jax.devices()` lists the devices of all processes, the mesh spans
them, each process computes its block of runs and the results are gathered so that
every process holds all of them (process 0 writes the files, `is_main_process`).  On
CPU the cross-process collectives are gloo, the default of
``jax_cpu_collectives_implementation`` in the jax this project pins (nothing to set).

One run over several devices: `split_rows`, inside a `jax.shard_map` whose inputs are
whole on every device, computes a row-wise kernel (a particle's match row or
likelihood) block by block and gathers the rows (benchmarks/bench_scale.py).
"""

from __future__ import annotations

import functools
import os
from typing import Sequence

import jax
import numpy as np
from jax._src import distributed as jax_distributed  # JAX keeps its distributed client there only
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from aspace_jax.tracker import watchdog

#: the name of the mesh axis the runs are split over
AXIS = "runs"

#: environment variables `initialize` reads when its arguments are absent
ENV_COORDINATOR = "ASPACE_COORDINATOR"
ENV_NUM_PROCESSES = "ASPACE_NUM_PROCESSES"
ENV_PROCESS_ID = "ASPACE_PROCESS_ID"

_choice = None  # the process-wide device choice of `set_devices` (None: all devices)


# ----------------------------------------------------------------------------- device choice


def set_devices(devices=None) -> None:
    """Set the process-wide device choice that ``devices=None`` means everywhere
    (`devices` accepts the same values); None restores the default, every device.
    Checked now: a bad value raises ValueError and leaves the choice unchanged."""
    global _choice
    if devices is not None:
        _resolve(devices)
    _choice = devices


def get_devices():
    """The process-wide choice of `set_devices` (None when unset)."""
    return _choice


def devices(spec=None) -> tuple:
    """The devices a batch runs on, in mesh order.  -> tuple of jax Devices.

    spec: None -> the `set_devices` choice, else every device of every process
    (`jax.devices()`); an int n -> the first n local devices of every process (n ≤
    `jax.local_device_count()`); a sequence of devices -> those; a Mesh -> its devices.
    Raises ValueError for anything else."""
    if spec is None:
        spec = _choice
    return _resolve(spec)


def _resolve(spec) -> tuple:
    if spec is None:
        return tuple(jax.devices())
    if isinstance(spec, Mesh):
        return tuple(spec.devices.flat)
    if isinstance(spec, (int, np.integer)) and not isinstance(spec, bool):
        n, local = int(spec), jax.local_device_count()
        if not 1 <= n <= local:
            hint = (
                f"; start with XLA_FLAGS=--xla_force_host_platform_device_count={n} for {n} CPU devices"
                if jax.default_backend() == "cpu" and n > local
                else ""
            )
            raise ValueError(
                f"devices: expected 1 to {local} (this process's {jax.default_backend()} devices), got {n}{hint}"
            )
        by_process = {}
        for d in jax.devices():
            by_process.setdefault(d.process_index, []).append(d)
        return tuple(d for p in sorted(by_process) for d in by_process[p][:n])
    if (
        isinstance(spec, Sequence)
        and not isinstance(spec, str)
        and len(spec) > 0
        and all(isinstance(d, jax.Device) for d in spec)
    ):
        if len(set(spec)) != len(spec):
            raise ValueError(f"devices: a device is listed twice in {list(spec)}")
        return tuple(spec)
    raise ValueError(f"devices: expected None, a device count, a list of devices or a Mesh, got {spec!r}")


def request_cpu_devices(n: int) -> bool:
    """Ask for n CPU devices (``jax_num_cpu_devices``, in place of
    ``XLA_FLAGS=--xla_force_host_platform_device_count=n``).  Only possible before JAX
    has started its backends; other backends (GPU) are unaffected.  -> whether it took
    effect (False once JAX has started with another count)."""
    try:
        jax.config.update("jax_num_cpu_devices", int(n))
    except RuntimeError:  # the backends are up: the count is fixed now
        return False
    return True


def batch_mesh(spec=None) -> Mesh | None:
    """The one-axis mesh (axis `AXIS`) of `devices(spec)`, or None for a single device
    (the unsharded path).  The same devices give the same (equal, hashable) Mesh, so a
    jit with the mesh as a static argument compiles once per device choice."""
    devs = devices(spec)
    return None if len(devs) == 1 else _mesh(devs)


@functools.lru_cache(maxsize=None)
def _mesh(devs: tuple) -> Mesh:
    return Mesh(np.asarray(devs, dtype=object), (AXIS,))


def spans_processes(mesh: Mesh | None) -> bool:
    """Whether the mesh holds devices of more than one process."""
    return mesh is not None and len({d.process_index for d in mesh.devices.flat}) > 1


# ----------------------------------------------------------------------------- padding and sharding


def padded_size(n: int, k: int) -> int:
    """The smallest multiple of k that is ≥ n (n runs over k devices)."""
    return -(-int(n) // int(k)) * int(k)


def pad_leading(tree, size: int):
    """Every leaf of ``tree`` (leading axis n ≥ 1) padded to ``size`` along axis 0 by
    repeating its last entry: padding runs are copies of a real run, so they compute
    nothing a real run would not (no NaN, no extra rejection rounds).  -> tree."""

    def pad(a):
        n = a.shape[0]
        if size == n:
            return a
        return a[np.minimum(np.arange(size), n - 1)]

    return jax.tree_util.tree_map(pad, tree)


def _leading(tree) -> int:
    sizes = {a.shape[0] for a in jax.tree_util.tree_leaves(tree)}
    if len(sizes) != 1:
        raise ValueError(
            f"shard_batch: the batched arguments must share their leading (run) axis, got sizes {sorted(sizes)}"
        )
    return sizes.pop()


def shard_batch(fn, mesh: Mesh, args: tuple, batched: tuple):
    """``fn(*args)`` with the leading (run) axis of the batched arguments split over
    ``mesh``'s axis `AXIS`; for an ``fn`` (a vmap over that axis) whose runs do not
    interact.

    args: fn's arguments (pytrees); batched: one bool per argument, True for those
    with a leading run axis R (the same R for all), False for those every run shares
    (replicated).  The runs are padded to a multiple of the device count (`pad_leading`),
    each device computes its contiguous block with ``fn`` (`jax.shard_map`, no
    collectives), and the padding is dropped.  -> fn's output, leaves with leading R."""
    k = mesh.devices.size
    n = _leading([a for a, b in zip(args, batched) if b])
    size = padded_size(n, k)
    args = tuple(pad_leading(a, size) if b else a for a, b in zip(args, batched))
    specs = tuple(P(AXIS) if b else P() for b in batched)
    # check_vma=False: fn has no collectives to check, and the tracker's custom
    # batching rules carry no varying-axis annotations
    out = jax.shard_map(fn, mesh=mesh, in_specs=specs, out_specs=P(AXIS), check_vma=False)(*args)
    if size == n:
        return out
    return jax.tree_util.tree_map(lambda a: a[:n], out)


def replicate(tree, mesh: Mesh):
    """Inside a jit: constrain every leaf to be whole on every device of ``mesh`` (an
    all-gather of the runs), so that each process can read all of them."""
    return jax.lax.with_sharding_constraint(tree, NamedSharding(mesh, P()))


def to_local(tree):
    """Replicated arrays (`replicate`) -> this process's copy on its first device (plain
    single-device arrays, as the unsharded path returns)."""
    return jax.tree_util.tree_map(lambda a: a.addressable_data(0) if isinstance(a, jax.Array) else a, tree)


# ----------------------------------------------------------------------------- several processes


def initialize(
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    *,
    timeout_s: int = 300,
    watch: bool = True,
) -> tuple[int, int]:
    """Start multi-process JAX (`jax.distributed.initialize`); call it first, before any
    JAX computation.

    coordinator: "HOST:PORT" of process 0 (which listens there), default
    $ASPACE_COORDINATOR, else $JAX_COORDINATOR_ADDRESS; num_processes and process_id
    (0 … num_processes−1): default $ASPACE_NUM_PROCESSES / $ASPACE_PROCESS_ID.  With
    none of them given (or one process) it does nothing: a single process.  Values still
    missing are left to JAX's cluster detection (SLURM, Open MPI), which raises when it
    finds none.  timeout_s bounds the wait for the other processes.  watch: end this
    process with a one-line error when another process of the run dies
    (`watchdog.start`; without it the survivors wait up to JAX's heartbeat timeout,
    `watchdog.HEARTBEAT_TIMEOUT_S`, then abort).  Calling it again once initialised does
    nothing.  -> (process index, process count).
    Raises ValueError for a malformed value, naming the argument or variable."""
    if jax.distributed.is_initialized():
        return jax.process_index(), jax.process_count()
    coordinator = coordinator or os.environ.get(ENV_COORDINATOR) or os.environ.get("JAX_COORDINATOR_ADDRESS")
    num_processes = _int_arg(num_processes, "num_processes", ENV_NUM_PROCESSES, 1)
    process_id = _int_arg(process_id, "process_id", ENV_PROCESS_ID, 0)
    if (coordinator is None and num_processes is None and process_id is None) or num_processes == 1:
        return 0, 1
    if coordinator is not None:
        host, _, port = str(coordinator).rpartition(":")
        if not host or not port.isdigit():
            raise ValueError(f"coordinator: expected HOST:PORT, got {coordinator!r}")
    if num_processes is not None and process_id is not None and not process_id < num_processes:
        raise ValueError(
            f"process_id: expected 0 to {num_processes - 1} (num_processes={num_processes}), got {process_id}"
        )
    jax.distributed.initialize(
        coordinator,
        num_processes,
        process_id,
        initialization_timeout=int(timeout_s),
        heartbeat_timeout_seconds=watchdog.HEARTBEAT_TIMEOUT_S,
    )
    if watch:
        watchdog.start(jax_distributed.global_state.client, jax.process_index(), jax.process_count())
    return jax.process_index(), jax.process_count()


def _int_arg(value, name: str, env: str, low: int):
    source = name
    if value is None and os.environ.get(env) not in (None, ""):
        value, source = os.environ[env], f"${env}"
    if value is None:
        return None
    try:
        v = int(value)
    except (TypeError, ValueError):
        raise ValueError(f"{source}: expected an integer, got {value!r}") from None
    if isinstance(value, bool) or v < low or (isinstance(value, float) and value != v):
        raise ValueError(f"{source}: expected an integer >= {low}, got {value!r}")
    return v


def is_main_process() -> bool:
    """Whether this is process 0, the one that writes results (True in one process)."""
    return jax.process_index() == 0


# ----------------------------------------------------------------------------- one run over several devices

#: the name of the mesh axis the particles of one run are split over (`split_rows`)
PARTICLES = "particles"


def split_rows(fn, rows, axis: str = PARTICLES):
    """Inside `jax.shard_map` over ``axis`` with ``rows`` replicated: ``fn(rows)``
    computed by each device on its block of rows only, then gathered on every device
    (`jax.lax.all_gather`).  For an ``fn`` that works row by row (a particle's match
    row, its likelihood): the result equals ``fn(rows)``, with each device doing 1/k
    of the work.  rows: a pytree of arrays with leading axis n (padded to a multiple
    of the device count by repeating the last row).  -> fn's outputs, leading axis n."""
    k = jax.lax.axis_size(axis)
    n = _leading(rows)
    size = padded_size(n, k)
    block = size // k
    start = jax.lax.axis_index(axis) * block
    local = jax.tree_util.tree_map(lambda a: jax.lax.dynamic_slice_in_dim(a, start, block, 0), pad_leading(rows, size))
    out = fn(local)
    return jax.tree_util.tree_map(lambda o: jax.lax.all_gather(o, axis, tiled=True)[:n], out)
