"""``aspace-jax gait`` and ``track --keypoints --gait``: the gait parameters of a tracked
motion's JSON or a motion file, as a table, as JSON and as a figure."""

import json
from types import SimpleNamespace

import numpy as np
import pytest

from aspace_jax.cli import main, track_keypoints
from aspace_jax.evaluation import gait_report
from aspace_jax.evaluation.gait_parameters import gait_parameters
from aspace_jax.io import keypoints
from tests.helpers import PLANTED, planted_walk, world_result

FPS = PLANTED["fps"]


def _motion_json(path, T=400):
    J = planted_walk(T=T)[0]
    path.write_text(json.dumps({"fps": FPS, "joints": J.tolist()}))
    return J


def _last_json(capsys):
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_gait_of_a_tracked_motion(tmp_path, capsys):
    J = _motion_json(tmp_path / "walk.json")
    want = gait_report.as_dict(gait_parameters(J, FPS))
    assert main(["gait", str(tmp_path / "walk.json"), "--json", "--plot", str(tmp_path / "g.png")]) == 0
    out = _last_json(capsys)
    assert out == {"motion": str(tmp_path / "walk.json"), "name": "walk", **json.loads(json.dumps(want))}
    assert (tmp_path / "g.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["gait", str(tmp_path / "walk.json")]) == 0
    text = capsys.readouterr().out
    assert "gait of walk (400 frames at 100 fps; strides from frame 20 to 350: 3 left, 2 right)" in text
    row = next(line for line in text.splitlines() if "stance (% of stride)" in line)
    cells = [c.strip() for c in row.strip("|").split("|")]
    left, right, si = want["left"]["stance_pct"], want["right"]["stance_pct"], want["symmetry"]["stance_pct"]
    assert cells == ["stance (% of stride)", f"{left:.2f}", f"{right:.2f}", "", f"{si:.2f}"]


def test_gait_refuses_with_exit_2_and_the_file_named(tmp_path, capsys):
    _motion_json(tmp_path / "short.json", T=250)
    assert main(["gait", str(tmp_path / "short.json")]) == 2
    err = capsys.readouterr().err
    assert f"error: {tmp_path / 'short.json'}: joints: 1 walking stride(s) of the right foot" in err
    _motion_json(tmp_path / "walk.json")
    assert main(["gait", str(tmp_path / "walk.json"), "--units", "cm"]) == 2
    assert "--units: apply to motion files, not to the tracked motion" in capsys.readouterr().err
    assert main(["gait", str(tmp_path / "missing.json")]) == 2
    assert "missing.json: no such file" in capsys.readouterr().err
    (tmp_path / "g.png").write_bytes(b"")
    assert main(["gait", str(tmp_path / "walk.json"), "--plot", str(tmp_path / "g.png")]) == 2
    assert f"--plot {tmp_path / 'g.png'}: exists; pass --force" in capsys.readouterr().err


@pytest.mark.realdata
def test_gait_of_a_test_sequence_by_name(data_root, capsys):
    from aspace_jax import datasets
    from aspace_jax.io import mocap

    assert main(["gait", "S1", "--data", str(data_root), "--json"]) == 0
    out = _last_json(capsys)
    m = mocap.load_world(datasets.trial_path(data_root, "16_16"))
    g = gait_parameters(m.joints, m.fps)
    assert out["name"] == "16_16" and out["speed"] == g.speed and out["left"]["strides"] == g.left.strides.tolist()


def _fake_track(monkeypatch, tmp_path, T):
    """``track --keypoints`` with the tracking replaced by the planted walk's T frames."""
    J = planted_walk(T=T)[0]
    kp = keypoints.Keypoints(np.zeros((T, 15, 2)), np.ones((T, 15)), np.arange(T), "fake")
    keypoints.write_csv(tmp_path / "kp.csv", kp)
    monkeypatch.setattr(track_keypoints.model_file, "load", lambda path: SimpleNamespace(lengths=1, fps=FPS))
    monkeypatch.setattr(track_keypoints, "track_with_progress", lambda *a: world_result(J, FPS))
    argv = ["track", "--model", "m.npz", "--keypoints", str(tmp_path / "kp.csv"), "--fps", str(FPS)]
    argv += ["--image-size", "1920", "1080"]
    return J, argv + ["-o", str(tmp_path / "out.json"), "--gait"]


def test_track_gait_adds_the_gait_of_the_motion_found(monkeypatch, tmp_path, capsys):
    J, argv = _fake_track(monkeypatch, tmp_path, 400)
    assert main(argv + ["--json"]) == 0
    out = _last_json(capsys)
    assert out["gait"] == json.loads(json.dumps(gait_report.as_dict(gait_parameters(J, FPS))))
    # the motion written is the one analysed: `gait` on it gives the same
    assert main(["gait", str(tmp_path / "out.json"), "--json"]) == 0
    again = _last_json(capsys)
    np.testing.assert_allclose(
        [again["speed"], again["cadence"]], [out["gait"]["speed"], out["gait"]["cadence"]], atol=1e-5
    )


def test_track_gait_of_a_short_track_warns_and_goes_on(monkeypatch, tmp_path, capsys):
    _J, argv = _fake_track(monkeypatch, tmp_path, 250)
    assert main(argv + ["--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out.strip().splitlines()[-1])["gait"] is None
    assert "warning: --gait: no gait parameters of the motion found: joints: 1 walking stride(s)" in captured.err
    assert (tmp_path / "out.json").is_file()


def test_track_gait_goes_with_keypoints(capsys):
    assert main(["track", "--model", "m.npz", "--test", "S1", "--gait"]) == 2
    assert "--gait: goes with --keypoints, not with --test" in capsys.readouterr().err
