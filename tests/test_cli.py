"""End-to-end checks of the ``aspace-jax`` subcommands the lead owns (sync, track, demo)."""

import json

import numpy as np
import pytest

from aspace_jax.cli import build_parser, main


def _last_json(capsys):
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_help_lists_every_command():
    text = build_parser().format_help()
    for cmd in ("info", "aspace", "sync", "train", "gait-id", "track", "fit-params", "experiment", "report", "demo"):
        assert cmd in text


@pytest.fixture(scope="module")
def synthetic_model(tmp_path_factory):
    out = tmp_path_factory.mktemp("model") / "walk.npz"
    assert main(["train", "--synthetic", "--b", "5", "-o", str(out)]) == 0
    return out


def test_track_synthetic_json(synthetic_model, capsys):
    capsys.readouterr()
    assert main(["track", "--model", str(synthetic_model), "--test", "synthetic", "--cycles", "1",
                 "--view", "frontal", "--joints", "3", "--particles", "64", "--runs", "3", "--json"]) == 0
    out = _last_json(capsys)
    for k in ("mean_mm", "max_mm", "min_mm", "std_mm", "estimate_std_mm", "acceptance", "bound_hits",
              "frames", "ms_per_frame", "compile_s"):
        assert k in out and np.isfinite(out[k]), k
    assert out["min_mm"] <= out["mean_mm"] <= out["max_mm"]
    assert out["acceptance"] >= 1.0 and 0.0 <= out["bound_hits"] <= 1.0
    assert out["mean_mm"] < 80.0  # a tracked synthetic walk, not a lost one
    assert out["frames"] > 50


def test_track_params_file(synthetic_model, tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[tracker]\nbeta = 1.0\n")
    assert main(["track", "--model", str(synthetic_model), "--test", "synthetic", "--params", str(bad)]) == 2
    assert "tracker.beta" in capsys.readouterr().err
    good = tmp_path / "p.toml"
    good.write_text("[tracker]\ngamma = 60.0\nk = 2.5\n")
    from aspace_jax.cli.track import load_params

    p = load_params(good)
    assert float(p.gamma) == 60.0 and float(p.k) == 2.5 and float(p.alpha) == 30.0
    neg = tmp_path / "neg.toml"
    neg.write_text("[tracker]\ngamma = -1.0\n")
    with pytest.raises(ValueError, match="tracker.gamma' must be positive"):
        load_params(neg)
    # the file reaches the tracker: a much sharper likelihood changes the estimates
    sharp = tmp_path / "sharp.toml"
    sharp.write_text("[tracker]\ngamma = 2000.0\n")
    common = ["track", "--model", str(synthetic_model), "--test", "synthetic", "--cycles", "1",
              "--particles", "64", "--runs", "2", "--json"]
    capsys.readouterr()
    assert main(common) == 0
    base = _last_json(capsys)
    assert main(common + ["--params", str(sharp)]) == 0
    tuned = _last_json(capsys)
    assert tuned["mean_mm"] != base["mean_mm"]


def test_track_user_errors(tmp_path, capsys):
    assert main(["track", "--model", str(tmp_path / "missing.npz"), "--test", "synthetic"]) == 2
    assert "missing.npz" in capsys.readouterr().err


@pytest.mark.realdata
@pytest.mark.slow
def test_sync_cli_real_data(data_root, tmp_path, capsys):
    png = tmp_path / "sync.png"
    assert main(["sync", "--action", "walk", "--data", str(data_root), "--json", "--plot", str(png)]) == 0
    out = _last_json(capsys)
    assert png.stat().st_size > 10_000
    text = json.dumps(out)
    assert "pattern" in out
    # synchronisation must lower the distance to the pattern (see tests/test_sync.py for the ratio)
    before = [v for k, v in out.items() if "before" in k and isinstance(v, (int, float))]
    after = [v for k, v in out.items() if "after" in k and isinstance(v, (int, float))]
    assert before and after and all(a < b for a, b in zip(after, before)), text


def test_track_sequence_rejects_inconsistent_input(synthetic_model):
    import jax

    from aspace_jax import action_model, datasets
    from aspace_jax.tracker import TrackerConfig, TrackerParams, track_sequence

    model = action_model.load(synthetic_model)
    gt = datasets.test_sequence("synthetic", cycles=1).joints
    key = jax.random.PRNGKey(0)
    bad = gt.copy()
    bad[5, 3, 1] = np.nan
    with pytest.raises(ValueError, match="joints_gt: contains NaN"):
        track_sequence(key, model, bad, runs=1)
    with pytest.raises(ValueError, match="config.d"):
        track_sequence(key, model, gt, config=TrackerConfig.defaults("pft", d=8), runs=1)
    with pytest.raises(ValueError, match="config.b_filt"):
        track_sequence(key, model, gt, config=TrackerConfig.defaults("pft", b_filt=9), runs=1)
    with pytest.raises(ValueError, match="params.gamma"):
        track_sequence(key, model, gt, params=TrackerParams.defaults(gamma=-1.0), runs=1)


def test_track_refine_option(synthetic_model, capsys):
    capsys.readouterr()
    assert main(["track", "--model", str(synthetic_model), "--test", "synthetic", "--cycles", "1",
                 "--particles", "32", "--runs", "2", "--refine", "3", "--json"]) == 0
    out = _last_json(capsys)
    assert out["refine_steps"] == 3
    assert np.isfinite(out["refined_mean_mm"]) and out["refined_mean_mm"] != out["mean_mm"]
    assert abs(out["refined_mean_mm"] - out["mean_mm"]) < 0.5 * out["mean_mm"]
    assert main(["track", "--model", str(synthetic_model), "--test", "synthetic", "--refine", "-1"]) == 2
