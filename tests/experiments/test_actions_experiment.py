"""The several-action experiment and `train --actions` (real data), and its sequence
helpers (synthetic)."""

import json
from pathlib import Path

import numpy as np
import pytest

from aspace_jax.experiments import actions, config, runner

REPO = Path(__file__).resolve().parents[2]


def test_played_at_interpolates_in_time():
    t = np.arange(11, dtype=float)
    joints = np.broadcast_to(t[:, None, None], (11, 15, 3)).copy()
    slow = actions.played_at(joints, 0.5)
    np.testing.assert_allclose(slow[:, 0, 0], np.arange(0, 10, 0.5))
    fast = actions.played_at(joints, 2.0)
    np.testing.assert_allclose(fast[:, 3, 1], [0, 2, 4, 6, 8])


def test_join_continues_the_path_at_the_closest_postures():
    from aspace_jax.core import body
    from aspace_jax.datasets import synthetic

    walkers = synthetic.walker(seed=0, n_subjects=2, n_cycles=2, trials_per_subject=1)
    a, b = np.asarray(walkers[0].joints[:200]), np.asarray(walkers[1].joints[:120])
    joined, k = actions.join(a, b, cycle=100, fps=120.0)
    pa, pb = np.asarray(body.directions(a)), np.asarray(body.directions(b))
    # the NumPy search: the walk's last cycle against the run's first half
    d2 = ((pa[100:, None] - pb[None, :60]) ** 2).sum(-1)
    kk, jj = np.unravel_index(np.argmin(d2), d2.shape)
    assert k == 100 + kk + 1 and len(joined) == k + len(b) - jj
    np.testing.assert_array_equal(joined[:k], a[:k])
    step_before = a[k - 1, body.PELVIS] - a[k - 2, body.PELVIS]
    step_at = joined[k, body.PELVIS] - joined[k - 1, body.PELVIS]
    np.testing.assert_allclose(step_at[[0, 2]], step_before[[0, 2]], atol=1e-12)
    # the second part keeps its own shape and heights: only moved along the ground
    shift = joined[k:] - b[jj:]
    np.testing.assert_allclose(shift, np.broadcast_to(shift[0, 0], shift.shape), atol=1e-12)
    assert shift[0, 0, 1] == 0.0


def test_synthetic_pace_replays_the_fast_walker_at_the_models_cycle():
    (base, slow, model, b1), (fast, seq, model2, b2) = actions.synthetic_pace(
        5, 10, {"max_disparity": None, "mu": 0.01}
    )
    F = int(model.mean.shape[0])
    assert model is model2 and base == b1 == b2 == "synthetic at 1.0"
    # the held-out synthetic walk: 4 cycles of about 124 frames against the model's 150
    per_cycle = len(seq.joints) / 4
    assert fast == f"synthetic at {F / per_cycle:.2f}" == "synthetic at 1.21"
    assert abs(len(slow.joints) / 4 - F) < 1.0
    np.testing.assert_allclose(slow.joints[0], seq.joints[0])


def test_config_refuses_bad_sequence_specs():
    cfg = config.load(REPO / "configs" / "actions.toml")
    with pytest.raises(ValueError, match="data.slow"):
        config.override(cfg, data={"slow": ["16_33:0"]})
    with pytest.raises(ValueError, match="data.transition"):
        config.override(cfg, data={"transition": ["S1"]})


#: the frames of S1 the quick run below tracks: 106 from its frame 100, where the
#: walk reaches the posture closest to R1's start about 40 frames before its end (the
#: transition has a walk to join).  106 frames: S1 and S1 replayed 1.4x faster (75
#: frames) both track within one padded length (`observations.pad_frames`), which
#: R1's 97 frames and the misfit check's 106 of 16_36 share, so the walking model, its
#: playback rates and the model of two actions compile once each
S1_FRAMES = (100, 206)


def _s1_cut(test_sequence):
    """`datasets.test_sequence`, S1 cut to `S1_FRAMES` (in the performance frame of its
    first frame kept, as every test sequence is); any other sequence as it is."""
    from aspace_jax.io import mocap

    def cut(name, *args, **kwargs):
        seq = test_sequence(name, *args, **kwargs)
        if name != "S1":
            return seq
        a, b = S1_FRAMES
        return seq._replace(
            joints=mocap.to_performance_frame(seq.joints[a:b]), frames=(seq.frames[0] + a, seq.frames[0] + b)
        )

    return cut


@pytest.mark.realdata
@pytest.mark.slow
def test_actions_quick_run(data_root, tmp_path, monkeypatch):
    """The quick config end to end on shorter sequences (the experiment has no frames
    key: S1 is cut to `S1_FRAMES` where it is read; the misfit check reads 16_36's first
    106 frames; S1 replayed 1.4× faster, the fastest replay within S1's padded length):
    the walk+run model labels the held-out run as run and S1 as walk, and most frames
    of the walk → run transition right (labelling all of it walk or all of it run
    scores 0.26 or 0.74); playback rates follow the faster replay, with a lower error
    than one rate; the walking model flags the run, not S1.

    Seeds 0-7 gave accuracy 1.0 on S1 and R1 and 0.88-0.99 on the transition, the model
    of two actions within 0.8 mm of the walking model on S1, a mean rate of 1.17-1.30
    and 0.2-2.8 mm (1.5 on average) less error with rates than with one rate (seeds 0-5
    on the whole S1 replayed 1.3× faster: 0.15-1.6 mm), and 0 % of S1's frames flagged
    against 100 % of the run's."""
    from aspace_jax.datasets import catalogued

    monkeypatch.setattr(catalogued, "test_sequence", _s1_cut(catalogued.test_sequence))
    cfg = config.override(
        config.apply_quick(config.load(REPO / "configs" / "actions.toml")),
        data={"paces": [1.4], "misfit": ["16_36:0:106"]},
    )
    res = runner.run_experiment(cfg, tmp_path, data=data_root)
    acc = {r["sequence"]: r["accuracy"] for r in res["actions"]}
    assert acc["S1"] >= 0.95 and acc["R1"] >= 0.95, acc
    (s1,) = [r for r in res["actions"] if r["sequence"] == "S1"]
    assert abs(s1["multi_mm"] - s1["walk_mm"]) < 3.0, s1
    (trans,) = res["transition"]["cells"]
    assert trans["accuracy"] >= 0.85 and res["transition"]["frame"] > 40, res["transition"]
    (fast,) = [r for r in res["pace"] if r["sequence"] == "S1 at 1.4"]
    assert fast["rates_mm"] < fast["one_rate_mm"] and fast["mean_rate"] > 1.1, fast
    flagged = {r["sequence"]: r["flagged"] for r in res["misfit"]}
    assert flagged["S1"] <= 0.02 and flagged["16_36:0:106"] >= 0.9, flagged
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["model"]["actions"] == ["walk", "run"] and saved["model"]["b"] == 10
    assert (tmp_path / "actions_transition.png").is_file()


@pytest.mark.realdata
@pytest.mark.slow
def test_train_actions_cli_writes_a_model_of_two_actions(data_root, tmp_path, capsys):
    from aspace_jax.cli import main
    from aspace_jax.prior import combined, model_file

    out = tmp_path / "walk_run.npz"
    assert main(["train", "--actions", "walk,run", "--data", str(data_root), "-o", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert summary["actions"] == ["walk", "run"] and summary["b"] == 10
    assert summary["per_action"]["run"]["cycles"] == 10
    assert [summary["per_action"][a]["dims"] for a in ("walk", "run")] == [5, 10]
    m = model_file.load(out)
    np.testing.assert_array_equal(m.segments.dims, [5, 10])
    assert m.action_names == ("walk", "run") and m.F == sum(p["F"] for p in summary["per_action"].values())
    walk = combined.select(m, "walk")
    assert walk.F == summary["per_action"]["walk"]["F"] and walk.segments is None
    assert main(["train", "--actions", "walk,swim", "--data", str(data_root), "-o", str(tmp_path / "x.npz")]) == 2
    assert "swim" in capsys.readouterr().err
