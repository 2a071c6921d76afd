"""``aspace-jax recognise`` and the misfit / playback-rate additions of ``aspace-jax
track``, on a tiny two-action model of the synthetic walker (no real data needed):
"walk" is the synthetic cycles, "run" the same cycles with both arms raised above the
shoulders (a posture no walk has, so the two are told apart at once)."""

import json

import numpy as np
import pytest

from aspace_jax.cli import main

#: the options every tracking call here shares: one cycle, the NPFT (the quickest to compile), few
#: particles and runs
FAST = ["--test", "synthetic", "--cycles", "1", "--tracker", "npft", "--particles", "32", "--runs", "2"]


def _raise_arms(joints):
    """Elbows and wrists mirrored through the shoulders' height (Y up): arms raised."""
    j = np.array(joints, float)
    for shoulder, elbow, wrist in ((5, 6, 7), (8, 9, 10)):
        j[:, [elbow, wrist], 1] = 2 * j[:, shoulder, 1:2] - j[:, [elbow, wrist], 1]
    return j


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """(two-action model path, one-action model path): walk and arms-raised "run"."""
    from aspace_jax.datasets import catalogued as datasets
    from aspace_jax.prior import combined, from_motions, model_file

    walk = [np.asarray(j) for j in datasets.synthetic_cycles(n_subjects=2, n_cycles=2, trials_per_subject=1).joints]
    model, _ = from_motions.learn_actions({"walk": walk, "run": [_raise_arms(j) for j in walk]}, b=[3, 2], d=10)
    assert model.action_names == ("walk", "run")
    # nested aSpace: the walk moves in its own 3 directions, the run in all 5
    np.testing.assert_array_equal(model.segments.dims, [3, 5])
    root = tmp_path_factory.mktemp("actions")
    multi, single = root / "multi.npz", root / "walk.npz"
    model_file.save(model, multi)
    model_file.save(combined.select(model, "walk"), single)
    return multi, single


def _last_json(capsys):
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_recognise_synthetic_walk(models, tmp_path, capsys):
    multi, _ = models
    labels, plot = tmp_path / "labels.json", tmp_path / "post.png"
    capsys.readouterr()
    assert (
        main(["recognise", "--model", str(multi), *FAST, "--json", "--plot", str(plot), "--labels-json", str(labels)])
        == 0
    )
    out = _last_json(capsys)
    saved = json.loads(labels.read_text())
    T = len(out["frames"])
    assert T > 50 and len(saved["labels"]) == T == len(out["labels"]) == len(out["errors"]) == len(saved["frames"])
    assert set(saved["labels"]) <= {"walk", "run"} and saved["actions"] == ["walk", "run"]
    assert np.asarray(saved["posterior"]).shape == (T, 2)
    assert np.allclose(np.sum(out["posterior"], axis=1), 1.0, atol=1e-6)
    assert out["truth"] == "walk" and isinstance(out["accuracy"], float) and 0.0 <= out["accuracy"] <= 1.0
    assert out["accuracy"] > 0.5  # the walk is recognised as a walk
    assert saved["accuracy"] == out["accuracy"] and out["labels_json"] == str(labels)
    assert sum(s["frames"] for s in out["segments"]) == T and out["segments"][0]["from"] == out["frames"][0]
    assert np.isfinite(out["mean_mm"]) and all(np.isfinite(out["errors"]))
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # the text form: a table of segments, the accuracy, the mean error; existing
    # outputs are overwritten only with --force
    assert main(["recognise", "--model", str(multi), *FAST, "--labels-json", str(labels)]) == 2
    assert "--labels-json" in capsys.readouterr().err
    assert main(["recognise", "--model", str(multi), *FAST, "--labels-json", str(labels), "--force"]) == 0
    text = capsys.readouterr().out
    assert "| from frame | to frame | label | mean posterior |" in text
    assert "accuracy against the synthetic walker (walk):" in text and "mean error" in text
    assert f"labels: {labels}" in text


def test_recognise_arms_raised_is_the_other_action(models, tmp_path, capsys):
    """A file not in the catalogue: labelled, but no accuracy (and it says why)."""
    from aspace_jax.datasets import synthetic
    from aspace_jax.io.mocap.bvh_write import write_bvh

    multi, _ = models
    # the trial that `--test synthetic --cycles 1` tracks (so the same shapes: compiled once)
    m = synthetic.walker(seed=0, n_subjects=1, n_cycles=1, trials_per_subject=3)[2]
    path = tmp_path / "arms_up.bvh"
    write_bvh(path, _raise_arms(m.joints), fps=m.fps)
    capsys.readouterr()
    assert main(["recognise", "--model", str(multi), *FAST[2:], "--test", str(path), "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out.strip().splitlines()[-1])
    assert out["truth"] is None and out["accuracy"] is None and "not in the catalogue" in out["truth_note"]
    assert "warning: no accuracy" in captured.err
    assert np.mean(np.asarray(out["labels"]) == "run") > 0.5


def test_recognise_refusals(models, tmp_path, capsys):
    multi, single = models
    capsys.readouterr()
    assert main(["recognise", "--model", str(single), *FAST]) == 2
    assert "recognise needs a model of several actions: train one with --actions walk,run" in capsys.readouterr().err
    existing = tmp_path / "labels.json"
    existing.write_text("earlier\n")
    assert main(["recognise", "--model", str(multi), *FAST, "--labels-json", str(existing)]) == 2
    err = capsys.readouterr().err
    assert str(existing) in err and "--force" in err and existing.read_text() == "earlier\n"
    for bad in ("0.8,x", "1,1", "9"):
        assert main(["recognise", "--model", str(multi), *FAST, "--rates", bad]) == 2
        assert "--rates" in capsys.readouterr().err


def test_track_rates_and_misfit(models, monkeypatch, capsys):
    """A walking model on a walk: the prior fits (few flagged frames, no warning), the
    playback rates are reported; frames flagged by `misfit.flags` are warned about."""
    from aspace_jax.evaluation import misfit

    _, single = models
    argv = ["track", "--model", str(single), *FAST, "--rates", "0.8,1,1.25", "--json"]
    capsys.readouterr()
    assert main(argv) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out.strip().splitlines()[-1])
    assert out["rates"] == [0.8, 1.0, 1.25] and 0.8 <= out["mean_rate"] <= 1.25
    assert 0.0 <= out["misfit_frames"] <= 0.1 and out["misfit_reference_mm"] > 0
    assert "action_posterior" not in out and "does not fit" not in captured.err

    real = misfit.flags

    def flag_frames_20_to_59(outputs, reference, gamma, fps, *a, **k):
        fl = np.array(real(outputs, reference, gamma, fps, *a, **k))
        fl[..., 10:50] = True  # tracked frames 10.. are frames 20.. of the sequence (d = 10)
        return fl

    monkeypatch.setattr(misfit, "flags", flag_frames_20_to_59)
    assert main(argv) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out.strip().splitlines()[-1])
    assert out["misfit_frames"] >= 40 / out["frames"]
    assert "warning: the motion prior does not fit" in captured.err and "(frames 20-59" in captured.err
    assert "the person may not be doing the model's action" in captured.err


def test_track_several_actions_reports_their_posterior(models, capsys):
    multi, _ = models
    capsys.readouterr()
    # at the rates of test_recognise_at_several_rates: the same tracker program
    assert main(["track", "--model", str(multi), *FAST, "--rates", "0.8,1,1.25"]) == 0
    text = capsys.readouterr().out
    assert "mean action posterior: walk" in text and "motion prior's fit:" in text
    assert "playback rates 0.8, 1, 1.25: mean rate followed" in text


def test_recognise_at_several_rates(models, capsys):
    multi, _ = models
    capsys.readouterr()
    assert main(["recognise", "--model", str(multi), *FAST, "--rates", "0.8,1,1.25", "--json"]) == 0
    out = _last_json(capsys)
    assert out["rates"] == [0.8, 1.0, 1.25] and 0.8 <= out["mean_rate"] <= 1.25
    assert out["truth"] == "walk" and 0.0 <= out["accuracy"] <= 1.0
