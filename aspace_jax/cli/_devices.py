"""The device options of the commands that run batches of tracker runs: ``--devices N``
and the multi-process options ``--coordinator HOST:PORT --num-processes P --process-id
I`` (`aspace_jax.tracker.sharding`).

    add_device_args(parser)          # when building the subcommand's parser
    writer = apply_device_args(args) # first thing in its run(), before any JAX work
"""

from __future__ import annotations

from aspace_jax.tracker import sharding


def add_device_args(parser) -> None:
    """Declare ``--devices``, ``--coordinator``, ``--num-processes`` and ``--process-id``
    on ``parser`` (an argparse parser), in their own group."""
    g = parser.add_argument_group("devices and processes (runs are split over them)")
    g.add_argument(
        "--devices",
        type=int,
        metavar="N",
        default=None,
        help="devices of each process to split the runs over (default: all local devices; on CPU, "
        "N > 1 creates N host devices)",
    )
    g.add_argument(
        "--coordinator",
        metavar="HOST:PORT",
        default=None,
        help=f"address of process 0 for a multi-process run (default ${sharding.ENV_COORDINATOR}, "
        f"else $JAX_COORDINATOR_ADDRESS)",
    )
    g.add_argument(
        "--num-processes",
        type=int,
        metavar="P",
        default=None,
        help=f"number of processes (default ${sharding.ENV_NUM_PROCESSES}; none: one process)",
    )
    g.add_argument(
        "--process-id",
        type=int,
        metavar="I",
        default=None,
        help=f"this process's index, 0 … P−1 (default ${sharding.ENV_PROCESS_ID}); process 0 writes the results",
    )


def apply_device_args(args) -> bool:
    """Act on the options of `add_device_args`: start multi-process JAX when asked
    (arguments or environment, `sharding.initialize`), then set the process-wide device
    choice (`sharding.set_devices`).  Call it before any JAX computation.
    -> whether this process writes the outputs (process 0; True in one process).
    Raises ValueError for a bad value (the CLI prints it and exits with status 2)."""
    sharding.initialize(
        getattr(args, "coordinator", None), getattr(args, "num_processes", None), getattr(args, "process_id", None)
    )
    n = getattr(args, "devices", None)
    if n is not None:
        if isinstance(n, bool) or n < 1:
            raise ValueError(f"--devices: expected a device count >= 1, got {n}")
        if n > 1:
            # on CPU the N devices must be made before JAX starts (no effect elsewhere)
            sharding.request_cpu_devices(n)
        sharding.set_devices(n)
    return sharding.is_main_process()
