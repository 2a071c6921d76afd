"""Batches of runs over several devices and processes (`aspace_jax.tracker.sharding`).

The test process has one CPU device, so the checks with two devices run this file as a
script in a subprocess with ``XLA_FLAGS=--xla_force_host_platform_device_count=2``, and
the multi-process check starts two such scripts joined by `jax.distributed` on
127.0.0.1:

    python -m tests.tracker.test_sharding devices                 # prints one JSON line
    python -m tests.tracker.test_sharding process --coordinator 127.0.0.1:PORT --num-processes 2
        --process-id I --out DIR
"""

import argparse
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from aspace_jax.cli import _devices
from aspace_jax.tracker import sharding

REPO = Path(__file__).resolve().parents[2]


# ----------------------------------------------------------------------------- helpers, one device


def test_padding_repeats_the_last_run():
    assert [sharding.padded_size(n, 2) for n in (1, 2, 3, 30, 31)] == [2, 2, 4, 30, 32]
    assert sharding.padded_size(5, 4) == 8 and sharding.padded_size(8, 4) == 8
    tree = {"a": np.arange(3.0), "b": np.arange(6).reshape(3, 2)}
    p = sharding.pad_leading(tree, 4)
    np.testing.assert_array_equal(p["a"], [0.0, 1.0, 2.0, 2.0])
    np.testing.assert_array_equal(p["b"], [[0, 1], [2, 3], [4, 5], [4, 5]])
    assert sharding.pad_leading(tree, 3)["a"] is tree["a"]  # nothing to pad: unchanged
    keys = jax.random.split(jax.random.key(0), 3)
    np.testing.assert_array_equal(jax.random.key_data(sharding.pad_leading(keys, 4))[3], jax.random.key_data(keys)[2])


def test_one_device_means_no_mesh_and_choices_are_checked():
    assert len(sharding.devices()) == jax.device_count() == 1
    assert sharding.batch_mesh() is None and sharding.batch_mesh(1) is None
    assert sharding.batch_mesh(jax.devices()) is None
    for bad in (0, 2, True, "all", [], 1.5):
        with pytest.raises(ValueError, match="devices"):
            sharding.devices(bad)
    with pytest.raises(ValueError, match="xla_force_host_platform_device_count=2"):
        sharding.set_devices(2)
    assert sharding.get_devices() is None  # a rejected choice leaves the default
    try:
        sharding.set_devices(1)
        assert sharding.get_devices() == 1 and sharding.batch_mesh() is None
    finally:
        sharding.set_devices(None)


def test_initialize_reads_arguments_then_environment(monkeypatch):
    for k in (sharding.ENV_COORDINATOR, sharding.ENV_NUM_PROCESSES, sharding.ENV_PROCESS_ID, "JAX_COORDINATOR_ADDRESS"):
        monkeypatch.delenv(k, raising=False)
    assert sharding.initialize() == (0, 1)  # nothing asked: one process, nothing started
    assert sharding.initialize("127.0.0.1:1", 1, 0) == (0, 1)  # one process needs no coordinator
    assert not jax.distributed.is_initialized()
    with pytest.raises(ValueError, match="coordinator"):
        sharding.initialize("127.0.0.1", 2, 0)
    with pytest.raises(ValueError, match="process_id"):
        sharding.initialize("127.0.0.1:1234", 2, 2)
    monkeypatch.setenv(sharding.ENV_NUM_PROCESSES, "two")
    with pytest.raises(ValueError, match=r"\$ASPACE_NUM_PROCESSES"):
        sharding.initialize("127.0.0.1:1234")
    monkeypatch.setenv(sharding.ENV_NUM_PROCESSES, "2")
    monkeypatch.setenv(sharding.ENV_PROCESS_ID, "5")
    with pytest.raises(ValueError, match="process_id"):
        sharding.initialize("127.0.0.1:1234")


def test_cli_device_args():
    p = argparse.ArgumentParser()
    _devices.add_device_args(p)
    a = p.parse_args(["--devices", "1", "--coordinator", "h:1", "--num-processes", "1", "--process-id", "0"])
    assert (a.devices, a.coordinator, a.num_processes, a.process_id) == (1, "h:1", 1, 0)
    try:
        assert _devices.apply_device_args(a) is True  # one process: this one writes
        assert sharding.get_devices() == 1
        with pytest.raises(ValueError, match="--devices"):
            _devices.apply_device_args(p.parse_args(["--devices", "0"]))
        with pytest.raises(ValueError, match="devices: expected 1 to 1"):
            _devices.apply_device_args(p.parse_args(["--devices", "3"]))  # JAX has started: still 1 CPU device
    finally:
        sharding.set_devices(None)
    d = p.parse_args([])
    assert (d.devices, d.coordinator, d.num_processes, d.process_id) == (None, None, None, None)


# ----------------------------------------------------------------------------- two devices (subprocess)


def test_devices_option_makes_host_devices_before_jax_starts():
    """``--devices 2`` in a fresh process on CPU: two host devices, and batches split
    over both (no XLA_FLAGS needed)."""
    code = (
        "import argparse, jax\n"
        "from aspace_jax.tracker import sharding\n"
        "from aspace_jax.cli import _devices\n"
        "p = argparse.ArgumentParser(); _devices.add_device_args(p)\n"
        "w = _devices.apply_device_args(p.parse_args(['--devices', '2']))\n"
        "print(w, jax.device_count(), sharding.batch_mesh().devices.size)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120, env=_env())
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.split() == ["True", "2", "2"]


#: XLA flags the subprocesses drop: the device count is theirs to choose, and the claims
#: of bit-for-bit equality are about the package's own fusion emitters (the suite
#: compiles with the older ones, conftest.py, which do not keep every result equal
#: across batch sizes)
_DROPPED = ("--xla_force_host_platform_device_count", "--xla_cpu_use_fusion_emitters")


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if k != "JAX_NUM_CPU_DEVICES"}
    # the session's other XLA flags are kept (its optimisation level)
    flags = [f for f in env.get("XLA_FLAGS", "").split() if not f.startswith(_DROPPED)]
    flags += extra.pop("XLA_FLAGS", "").split()
    env.update(JAX_PLATFORMS="cpu", PYTHONPATH=str(REPO), XLA_FLAGS=" ".join(flags), **extra)
    return env


def test_two_devices_shard_runs_with_results_of_one():
    """With 2 host devices the runs are split over both (a 2-partition program with no
    cross-device reduction, one compilation per device choice).  Each device's block of
    runs is computed exactly as one device computes that block alone: the sharded
    outputs equal, bit for bit, the one-device outputs of the blocks (float32:
    run_batch under the caller's jit, 3 different sequences padded to 4).

    Against one device running all R runs in one batch they are equal bit for bit in
    float64 (track_sequence, 5 runs padded to 6); in float32 that equality is not
    guaranteed: XLA's CPU backend lets YNNPACK choose a dot's summation order from its
    batch size, so 30 runs in one batch and 15 per device can differ in the last bit
    (seen at N=500, from the 5th frame on), which resampling then amplifies.  So in
    float32 the first frame is asserted to 1e-6 relative."""
    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-m", "tests.tracker.test_sharding", "devices"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
        env=_env(XLA_FLAGS="--xla_force_host_platform_device_count=2"),
    )
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["device_count"] == 2
    assert res["num_partitions"] == 2 and res["all_reduce"] == 0
    assert res["compiles"] == 2  # one per device choice, none for new keys
    assert res["runs"] == 5 and res["sequences"] == 3 and res["dtype32"] == "float32"
    assert res["f32_vs_blocks"] == []
    assert res["f64_vs_one_batch"] == []
    assert res["f32_first_frame_rel"] <= 1e-6, res["f32_first_frame_rel"]
    assert res["differs_across_runs"] and res["differs_across_sequences"]  # not one run copied
    print(
        f"2-device check: {time.perf_counter() - t0:.1f} s; float32 equal to one batch: {res['f32_vs_one_batch'] == []}"
    )


def _worker_devices():
    import functools
    import re

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from aspace_jax import tracker
    from aspace_jax.datasets import synthetic
    from aspace_jax.prior import from_motions
    from aspace_jax.tracker import TrackerConfig, batch, sequence

    motions = synthetic.walker(seed=0, n_subjects=3, n_cycles=3, trials_per_subject=2)
    model, _ = from_motions.learn_from_motions(motions[0::2], b=5, d=10)
    gt = jnp.asarray(motions[1].joints)
    res = {"device_count": jax.device_count()}

    def host(x):
        return np.asarray(jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else x)

    def diff(a, b):
        """The leaves of a and b that are not equal bit for bit (NaN equal to NaN)."""
        return [
            jax.tree_util.keystr(path)
            for (path, x), y in zip(jax.tree_util.tree_leaves_with_path(a), jax.tree_util.tree_leaves(b))
            if not np.array_equal(host(x), host(y), equal_nan=True)
        ]

    def blocks(fn, keys, *batched):
        """fn on one device for each device's block of runs (padding as shard_batch)."""
        n = keys.shape[0]
        size = sharding.padded_size(n, 2)
        args = sharding.pad_leading((keys,) + batched, size)
        h = size // 2
        outs = [fn(*jax.tree_util.tree_map(lambda a: a[i * h : (i + 1) * h], args)) for i in range(2)]
        return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b])[:n], *outs)

    # float64, the experiments' entry point: 5 runs over 2 devices (padded to 6)
    cfg = TrackerConfig.defaults("pft", n_particles=64, max_rounds=20)
    before = batch.trace_count()
    one = tracker.track_sequence(jax.random.key(0), model, gt[:36], "lateral", None, cfg, runs=5, devices=1)
    two = tracker.track_sequence(jax.random.key(0), model, gt[:36], "lateral", None, cfg, runs=5)
    tracker.track_sequence(jax.random.key(1), model, gt[:36], "lateral", None, cfg, runs=5)  # cached
    res["compiles"] = batch.trace_count() - before
    res["runs"] = int(two.errors.shape[0])
    params = tracker.TrackerParams.defaults()
    p = sequence.protocol(jax.random.key(0), model, gt[:36], "lateral", None, cfg, params, 5)
    # (each block computed alone is checked in float32 below; in float64 the split runs
    # equal the one batch of all runs, which is the stronger claim)
    res["f64_vs_one_batch"] = diff(one.outputs, two.outputs) + (
        [] if np.array_equal(one.errors, two.errors) else ["errors"]
    )
    res["differs_across_runs"] = bool(np.any(two.estimates[0] != two.estimates[-1]))
    # the program as traced (lowering only: compiling it again would cost as much as the run)
    ir = batch.default_batch.lower(
        p.keys, model, params, p.initial_postures, p.observations, p.contexts, cfg, False, sharding.batch_mesh()
    ).as_text()
    res["num_partitions"] = int(re.search(r"mhlo.num_partitions = (\d+)", ir).group(1))
    res["all_reduce"] = len(re.findall(r"all_reduce|psum", ir))

    # float32, run_batch under the caller's jit, 3 different sequences (padded to 4)
    f32 = lambda t: jax.tree_util.tree_map(  # noqa: E731
        lambda a: a.astype(jnp.float32) if jnp.issubdtype(a.dtype, jnp.floating) else a, t
    )
    m32 = f32(model)
    cfg = TrackerConfig.defaults("npft", n_particles=48)
    seqs = [
        f32(sequence.protocol(jax.random.key(s), m32, gt[5 * s : 5 * s + 30], "lateral", None, cfg, None, 1))
        for s in range(3)
    ]
    stack = lambda *t: jax.tree_util.tree_map(lambda *a: jnp.stack(a), *t)  # noqa: E731
    ip, ob, cx = (stack(*(getattr(s, f) for s in seqs)) for f in ("initial_postures", "observations", "contexts"))
    keys = jax.random.split(jax.random.key(3), 3)
    p32 = tracker.TrackerParams(*(jnp.asarray(v, jnp.float32) for v in tracker.TrackerParams.defaults()))
    trk = tracker.build(m32, cfg, p32)
    single = jax.jit(functools.partial(trk.run_batch, batch_sequences=True, devices=1))
    split = jax.jit(functools.partial(trk.run_batch, batch_sequences=True))(keys, ip, ob, cx)
    res["sequences"] = int(split[1].estimate.shape[0])
    res["dtype32"] = str(split[1].estimate.dtype)
    res["f32_vs_blocks"] = diff(split, blocks(single, keys, ip, ob, cx))
    full = single(keys, ip, ob, cx)
    res["f32_vs_one_batch"] = diff(split, full)
    res["f32_first_frame_rel"] = max(
        float(np.max(np.abs(host(a)[:, 0] - host(b)[:, 0]) / np.maximum(np.abs(host(b)[:, 0]), 1e-30)))
        for a, b in zip(jax.tree_util.tree_leaves(split[1]), jax.tree_util.tree_leaves(full[1]))
        if jnp.issubdtype(a.dtype, jnp.floating)
    )
    res["differs_across_sequences"] = bool(np.any(split[1].joints[0] != split[1].joints[1]))
    print(json.dumps(res))


# ----------------------------------------------------------------------------- two processes (subprocesses)


def _tiny_cfg():
    """configs/table_6_3.toml's [quick] table shrunk: S1, NPFT (whose program compiles in
    less than half the PFT's time: each process compiles it), lateral, all joints, 24
    frames, N=30, 3 runs (an odd count: the two processes pad it to 4)."""
    from aspace_jax.core.files import read_toml
    from aspace_jax.experiments import config

    raw = read_toml(REPO / "configs" / "table_6_3.toml")
    q = raw.setdefault("quick", {})
    q.setdefault("data", {}).update(tests=["S1"], frames=24)
    q.setdefault("tracker", {}).update(particles=30, variants=["npft"])
    q.setdefault("eval", {}).update(runs=3, views=["lateral"], joint_sets=["all"], timing_pass=False)
    return config.validate(raw, "table_6_3 (sharding test)")


def _digest(results: dict) -> str:
    import hashlib

    from aspace_jax.experiments import common

    return hashlib.sha1(json.dumps(common.clean(results), sort_keys=True).encode()).hexdigest()


def _start_processes(tmp_path, data_root, n: int = 2, name: str = "p") -> list:
    """The n processes of the tiny run (`_worker_process`), joined on a free port of
    127.0.0.1, each writing (process 0 only) under tmp_path/<name><i>; pipes for their
    outputs."""
    port = _free_port()
    return [
        subprocess.Popen(
            [sys.executable, "-m", "tests.tracker.test_sharding", "process", "--coordinator", f"127.0.0.1:{port}"]
            + ["--num-processes", str(n), "--process-id", str(i), "--out", str(tmp_path / f"{name}{i}")]
            + ["--data", str(data_root)],
            cwd=REPO,
            env=_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(n)
    ]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.realdata
@pytest.mark.slow
def test_two_processes_write_the_results_of_one(data_root, tmp_path):
    """Two processes on localhost (coordinator 127.0.0.1, one CPU device each) run the
    tiny Table 6.3 experiment with its runs split over both; each gets every run:
    process 0's results.json equals that of one process alone byte for byte, and
    process 1 returns the same results (whether or not it writes them).  The one
    process is a third subprocess, so that all three compile alike (`_env`)."""
    t0 = time.perf_counter()
    info = _finish(_start_processes(tmp_path, data_root), t0)
    assert [i["process"] for i in info] == [[0, 2], [1, 2]]
    assert all(i["devices"] == 2 and i["local_devices"] == 1 for i in info)
    assert all(i["meshes"] == [[2, True]] for i in info)  # the one cell's runs split over both processes
    assert [i["writer"] for i in info] == [True, False]
    t_two = time.perf_counter() - t0

    (alone,) = _finish(_start_processes(tmp_path, data_root, n=1, name="one"), time.perf_counter())
    assert alone["process"] == [0, 1] and alone["devices"] == 1 and alone["writer"]
    one = (tmp_path / "one0" / "results.json").read_bytes()
    assert json.loads(one)["cells"][0]["runs"] == 3
    assert (tmp_path / "p0" / "results.json").read_bytes() == one
    assert [i["results"] for i in info] == [alone["results"]] * 2  # process 1 holds the same results
    print(f"2 processes: {t_two:.1f} s, then 1 process: {time.perf_counter() - t0 - t_two:.1f} s")


def _finish(procs: list, t0: float, limit_s: float = 120.0) -> list:
    """Wait for procs (started at t0, `limit_s` for all), kill what is left, assert each
    exited 0 -> the JSON line each printed last."""
    outs = []
    try:
        for p in procs:
            outs.append(p.communicate(timeout=max(1.0, limit_s - (time.perf_counter() - t0))))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    for p, (_so, se) in zip(procs, outs):
        assert p.returncode == 0, se[-3000:]
    return [json.loads(so.strip().splitlines()[-1]) for so, _ in outs]


@pytest.mark.realdata
@pytest.mark.slow
def test_a_process_that_dies_ends_the_other_without_results(data_root, tmp_path):
    """Process 1 of the two-process run above is killed once both have joined: process
    0 ends about `watchdog.STALE_S` later, not at JAX's heartbeat timeout or in a
    collective, with one line naming the dead process, exit status `FAULT_EXIT`, and
    no output written."""
    import threading

    from aspace_jax.tracker import watchdog

    procs = _start_processes(tmp_path, data_root)
    try:
        ready = threading.Event()
        threading.Thread(target=lambda: procs[1].stdout.readline() == "ready\n" and ready.set(), daemon=True).start()
        assert ready.wait(120), procs[1].stderr.read()[-3000:] if procs[1].poll() is not None else "no ready line"
        procs[1].kill()
        t_kill = time.perf_counter()
        _, err = procs[0].communicate(timeout=90)
        ended = time.perf_counter() - t_kill
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait()
    assert procs[0].returncode == watchdog.FAULT_EXIT, err[-3000:]
    assert err.strip().splitlines()[-1] == watchdog.fault_message(0, 2, [1])
    # the last beat process 0 saw came up to two beats before the kill
    assert watchdog.STALE_S - 2 * watchdog.EVERY_S <= ended < watchdog.STALE_S + 10, ended  # the bound asked: 60 s
    assert not (tmp_path / "p0").exists() or not any((tmp_path / "p0").iterdir())


def _worker_process(argv):
    ap = argparse.ArgumentParser()
    _devices.add_device_args(ap)
    ap.add_argument("--out", required=True)
    ap.add_argument("--data", required=True)
    args = ap.parse_args(argv)
    writer = _devices.apply_device_args(args)  # before any JAX work
    print("ready", flush=True)  # every process has joined (the fault test waits for it)
    jax.config.update("jax_enable_x64", True)  # as the test process (conftest)
    from aspace_jax.experiments import runner

    # record the meshes the batches were split over (shard_batch runs when traced)
    meshes, shard_batch = [], sharding.shard_batch

    def recording(fn, mesh, *a):
        meshes.append(mesh)
        return shard_batch(fn, mesh, *a)

    sharding.shard_batch = recording
    res = runner.run_experiment(_tiny_cfg(), args.out, quick=True, data=args.data)
    print(
        json.dumps(
            {
                "process": [jax.process_index(), jax.process_count()],
                "devices": jax.device_count(),
                "results": _digest(res),
                "local_devices": jax.local_device_count(),
                "meshes": [[m.devices.size, sharding.spans_processes(m)] for m in meshes],
                "writer": writer,
            }
        )
    )


if __name__ == "__main__":
    if sys.argv[1] == "devices":
        _worker_devices()
    elif sys.argv[1] == "process":
        _worker_process(sys.argv[2:])
    else:
        raise SystemExit(f"unknown worker {sys.argv[1]!r}")
