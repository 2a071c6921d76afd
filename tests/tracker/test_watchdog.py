"""The watch over the processes of a multi-process run (`aspace_jax.tracker.watchdog`)
against a key-value store in memory; tests/tracker/test_sharding.py kills a real
process."""

import threading
import time

from aspace_jax.tracker import watchdog


class Store:
    """The two calls of JAX's distributed client the watch uses, in memory; a peer's
    beats are whatever the test writes.  broken: every call raises, as when the
    coordinator is gone."""

    def __init__(self):
        self.kv, self.broken = {}, False

    def key_value_set(self, key, value, allow_overwrite=False):
        if self.broken:
            raise RuntimeError("UNAVAILABLE: Socket closed")
        assert allow_overwrite
        self.kv[key] = value

    def key_value_try_get(self, key):
        if self.broken:
            raise RuntimeError("UNAVAILABLE: Socket closed")
        if key not in self.kv:
            raise RuntimeError(f"NOT_FOUND: Config key {key} not found.")
        return self.kv[key]


def _watch(store, me, n, stale_s):
    faults, called = [], threading.Event()
    stop = watchdog.start(
        store,
        me,
        n,
        every_s=0.01,
        stale_s=stale_s,
        on_fault=lambda m: (faults.append(m), called.set()),
        runtime_up=lambda: True,  # (no jax.distributed here)
    )
    return stop, faults, called


def test_a_peer_that_stops_beating_is_reported_once_with_its_number():
    store = Store()
    stop, faults, called = _watch(store, 0, 3, stale_s=0.3)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 0.8:  # process 2 beats throughout, process 1 for 0.2 s
        for j in ("1", "2") if time.monotonic() - t0 < 0.2 else ("2",):
            store.kv[watchdog.PREFIX + j] = str(time.monotonic())
        time.sleep(0.01)
    assert called.wait(2.0)
    stop()
    assert faults == [watchdog.fault_message(0, 3, [1], 0.3)]
    assert faults[0].startswith("aspace-jax: process 1 has stopped") and "process 0 of 3" in faults[0]
    assert store.kv[watchdog.PREFIX + "0"] == watchdog.DONE  # its own mark at stop


def test_beats_keep_a_peer_alive_and_a_finished_peer_is_not_watched():
    store = Store()
    stop, faults, _ = _watch(store, 1, 3, stale_s=0.2)
    store.kv[watchdog.PREFIX + "2"] = watchdog.DONE  # finished: never beats again
    t0 = time.monotonic()
    while time.monotonic() - t0 < 0.8:
        store.kv[watchdog.PREFIX + "0"] = str(time.monotonic())
        time.sleep(0.01)
    own = store.kv[watchdog.PREFIX + "1"]
    stop()
    assert faults == [] and int(own) > 10  # it beat all along
    assert store.kv[watchdog.PREFIX + "1"] == watchdog.DONE


def test_a_failed_peer_ends_the_others_at_once_and_a_failing_process_says_so():
    """A peer that marked itself failed is reported at the next look, not after the
    silence; this process marks itself failed at stop after `watchdog.mark_failed`."""
    store = Store()
    stop, faults, called = _watch(store, 0, 3, stale_s=5.0)
    store.kv[watchdog.PREFIX + "1"] = watchdog.FAILED
    store.kv[watchdog.PREFIX + "2"] = "1"
    assert called.wait(2.0)
    stop()
    assert faults == [watchdog.fault_message(0, 3, [1], 5.0, failed=[1])]
    assert faults[0].startswith("aspace-jax: process 1 failed; process 0 of 3 ends")
    store2 = Store()
    stop2, _, _ = _watch(store2, 2, 3, stale_s=5.0)
    watchdog.mark_failed()
    stop2()
    assert store2.kv[watchdog.PREFIX + "2"] == watchdog.FAILED
    store3 = Store()
    stop3, _, _ = _watch(store3, 1, 2, stale_s=5.0)  # a watch started afterwards is not marked
    stop3()
    assert store3.kv[watchdog.PREFIX + "1"] == watchdog.DONE


def test_a_store_that_cannot_be_reached_means_the_coordinator_is_gone():
    store = Store()
    stop, faults, called = _watch(store, 1, 2, stale_s=5.0)
    time.sleep(0.05)
    store.broken = True
    assert called.wait(2.0)
    stop()
    assert faults == [watchdog.fault_message(1, 2, None)]
    assert "the coordinator (process 0) cannot be reached" in faults[0]
