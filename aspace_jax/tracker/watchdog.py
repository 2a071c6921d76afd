"""Ending a multi-process run when one of its processes dies.

The processes of a multi-process run (`sharding.initialize`) meet in the collectives
that gather the runs.  When one of them dies, the others would wait there: gloo gives up
on a peer after 30 s, and JAX's coordination service only aborts the survivors once the
dead process has missed its heartbeats for the heartbeat timeout (JAX's default is
100 s), with a C++ stack trace.

`start` runs a daemon thread in each process that, every second, raises a counter of its
own in the coordination service's key-value store and reads the others'.  A process
whose counter has not moved for `STALE_S` seconds has died (the thread keeps counting
while its main thread computes, compiles or waits: the longest pause measured through
tracing, compiling and training was a third of a second).  The survivor then prints one
line naming it and ends at once with `FAULT_EXIT`, and likewise when the coordinator
(process 0) cannot be reached.  A run that lost a process so never writes its outputs:
process 0 writes them only after every run is gathered.  A process that finishes
normally marks its counter done at exit, and its peers stop watching it; one that ends
on an uncaught exception, or after `mark_failed` (the CLI calls it when a command
fails), marks it failed, and its peers end at once, naming it.
"""

from __future__ import annotations

import atexit
import os
import sys
import threading
import time

import jax

#: exit status of a process that ends because another process of its run died
FAULT_EXIT = 3

#: seconds between two beats
EVERY_S = 1.0

#: seconds without a beat after which another process counts as dead
STALE_S = 10.0

#: the heartbeat timeout `sharding.initialize` passes to JAX, the backstop of a run
#: started without the watch: JAX then aborts the survivors after this long
HEARTBEAT_TIMEOUT_S = 30

#: the key-value store's keys of the beats (one per process) and the values of a process
#: that has finished, and of one that has failed
PREFIX, DONE, FAILED = "aspace-jax/alive/", "done", "failed"

_watches: list = []  # the failure flags of the watches running in this process


def mark_failed() -> None:
    """Mark this process as failed in each watch it runs: at exit they tell the other
    processes of the run so, and those end at once instead of waiting for it in a
    collective.  Nothing happens where no watch runs (one process)."""
    for flag in list(_watches):
        flag.set()


def fault_message(process_id: int, num_processes: int, missing, stale_s: float = STALE_S, failed=()) -> str:
    """The line a surviving process prints.  missing: the processes that stopped beating
    (a sequence of ints), or None when the coordinator cannot be reached; failed: those
    that marked themselves failed; stale_s: the silence that counts as stopped."""
    if missing is None:
        what = "the coordinator (process 0) cannot be reached"
    else:
        parts = []
        if failed:
            names = ", ".join(f"process {j}" for j in sorted(failed))
            parts.append(f"{names} failed")
        silent = sorted(set(missing) - set(failed))
        if silent:
            names = ", ".join(f"process {j}" for j in silent)
            verb = "has" if len(silent) == 1 else "have"
            parts.append(f"{names} {verb} stopped (no sign of life for {stale_s:.0f} s)")
        what = " and ".join(parts)
    return (
        f"aspace-jax: {what}; process {process_id} of {num_processes} ends without writing results "
        f"(exit status {FAULT_EXIT})"
    )


def _exit(message: str) -> None:
    print(message, file=sys.stderr, flush=True)
    os._exit(FAULT_EXIT)  # at once: the main thread may be waiting in a collective


def start(
    client, process_id: int, num_processes: int, *, every_s=EVERY_S, stale_s=STALE_S, on_fault=None, runtime_up=None
):
    """Watch the other processes of the run from a daemon thread.

    client: JAX's distributed runtime client (its key-value store); on_fault: called
    once with the `fault_message` when a process stops beating for stale_s seconds,
    marks itself failed, or the store cannot be reached while JAX's distributed runtime
    is still up (default: print it on stderr and end this process with `FAULT_EXIT`);
    runtime_up: whether it is (default `jax.distributed.is_initialized`).
    The thread marks this process done (failed after an uncaught exception or
    `mark_failed`) and stops at interpreter exit, or when the returned function is
    called.  Every process of the run must watch: one that does not beats never.
    -> stop()."""
    on_fault = on_fault or _exit
    runtime_up = runtime_up or jax.distributed.is_initialized
    me, others = int(process_id), [j for j in range(int(num_processes)) if j != int(process_id)]
    stopped, failed_here = threading.Event(), threading.Event()
    lock = threading.Lock()  # a beat never lands after the mark written at stop
    _watches.append(failed_here)

    def beat(count):
        with lock:
            if not stopped.is_set():
                client.key_value_set(f"{PREFIX}{me}", str(count), allow_overwrite=True)

    def watch():
        seen = {j: (None, time.monotonic()) for j in others}  # last value, when it changed
        count, failed = 0, []
        while not stopped.wait(every_s):
            try:
                count += 1
                beat(count)
                for j in list(seen):
                    try:
                        value = client.key_value_try_get(f"{PREFIX}{j}")
                    except Exception as exc:  # noqa: BLE001
                        if not str(exc).startswith("NOT_FOUND"):
                            raise
                        value = None  # not started yet
                    if value == DONE:
                        del seen[j]
                    elif value == FAILED:
                        failed.append(j)
                    elif value != seen[j][0]:
                        seen[j] = (value, time.monotonic())
            except Exception:  # noqa: BLE001 (the store is gone: so is the coordinator)
                if not runtime_up():
                    return  # shut down on purpose (jax.distributed.shutdown): no fault
                missing = None
            else:
                now = time.monotonic()
                missing = sorted(set(failed) | {j for j, (_, t) in seen.items() if now - t > stale_s})
                if not missing:
                    continue
            if not stopped.is_set():  # (at exit the store may be gone already)
                on_fault(fault_message(me, num_processes, missing, stale_s, failed))
            return

    def stop():
        with lock:
            if stopped.is_set():
                return
            stopped.set()
            # an uncaught exception is recorded in sys.last_value before the exit handlers run
            mark = FAILED if failed_here.is_set() or getattr(sys, "last_value", None) is not None else DONE
            if failed_here in _watches:
                _watches.remove(failed_here)
            try:
                client.key_value_set(f"{PREFIX}{me}", mark, allow_overwrite=True)
            except Exception:  # noqa: BLE001 (nothing left to tell)
                pass

    threading.Thread(target=watch, name="aspace-jax-watchdog", daemon=True).start()
    # registered after jax's own exit handler, so it runs first: the watch ends before
    # the processes leave through JAX's shutdown barrier
    atexit.register(stop)
    return stop
