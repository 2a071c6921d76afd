"""The motion data the priors learn from and the tracker is scored on: the catalogue of
trials (`catalogue`, read from ``configs/cmu.toml``), finding and loading them as training
cycles and test sequences (`catalogued`), and synthetic walkers for tests and the demo
(`synthetic`).

    cyc = action_cycles("walk")                 # training cycles of the catalogue's split
    seq = test_sequence("S1")                   # a test sequence with its ground truth
"""

from aspace_jax.datasets import catalogue, synthetic
from aspace_jax.datasets.catalogued import (
    DEFAULT_DATA,
    LOAD_OPTIONS,
    Cycles,
    Skipped,
    TestSequence,
    action_cycles,
    at_rate,
    data_dir,
    in_spans,
    load_action,
    load_options,
    motion_cycles,
    motion_path,
    motion_summary,
    named_test,
    skipped_messages,
    synthetic_cycles,
    test_frames,
    test_sequence,
    trial_path,
    trial_sequences,
)

__all__ = [
    "catalogue",
    "synthetic",
    "DEFAULT_DATA",
    "LOAD_OPTIONS",
    "Cycles",
    "Skipped",
    "TestSequence",
    "action_cycles",
    "at_rate",
    "data_dir",
    "in_spans",
    "load_action",
    "load_options",
    "motion_cycles",
    "motion_path",
    "motion_summary",
    "named_test",
    "skipped_messages",
    "synthetic_cycles",
    "test_frames",
    "test_sequence",
    "trial_path",
    "trial_sequences",
]
