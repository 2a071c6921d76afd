"""``track --keypoints`` options that reach the tracker (the keypoint file's rate,
``--leg-swap``), what its JSON records (the camera used, the root's spread) and ``view``
reprojecting with that camera: the tracking itself replaced by a planted walk."""

import json
from types import SimpleNamespace

import numpy as np
import pytest

from aspace_jax.cli import main, track_keypoints
from aspace_jax.core import camera
from aspace_jax.io import keypoints
from aspace_jax.world import files as world_files
from tests.helpers import planted_walk, world_result

T = 40


def _dataset_file(path, fps):
    """A COCO dataset file of T frames (640×480 images, info.fps), every keypoint seen."""
    kp = keypoints.Keypoints(np.full((T, 15, 2), 100.0), np.ones((T, 15)), np.arange(T), "made")
    results = path.with_suffix(".results.json")
    keypoints.write_coco(results, kp)
    entries = json.loads(results.read_text())
    images = [{"id": t, "width": 640, "height": 480} for t in range(T)]
    path.write_text(json.dumps({"images": images, "annotations": entries, "info": {"fps": fps}}))
    return path


@pytest.fixture
def fake_tracker(monkeypatch, tmp_path):
    """The tracker replaced by the planted walk; what it was called with, recorded."""
    J = planted_walk(T=T)[0]
    seen = {}

    def track(key, model, kp, spec, fps, config, params, wp, **kw):
        seen.update(fps=fps, wp=wp, spec=spec)
        res = world_result(J, fps)
        return res._replace(root_std=np.full((T, 2), 0.05))

    monkeypatch.setattr(track_keypoints.model_file, "load", lambda path: SimpleNamespace(lengths=1, fps=120.0))
    monkeypatch.setattr(track_keypoints.frame_rate, "resample_rate", lambda model, fps: SimpleNamespace(d=3))
    monkeypatch.setattr(track_keypoints.world, "track_keypoints", track)
    return seen


def test_the_files_rate_and_leg_swap_reach_the_tracker(fake_tracker, tmp_path, capsys):
    kp = _dataset_file(tmp_path / "kp.json", 25.0)
    out = tmp_path / "motion.json"
    argv = ["track", "--model", "m.npz", "--keypoints", str(kp), "-o", str(out), "--leg-swap", "0.3"]
    assert main(argv) == 0
    assert fake_tracker["fps"] == 25.0 and fake_tracker["wp"].leg_swap == 0.3
    saved = json.loads(out.read_text())
    assert saved["fps"] == 25.0 and saved["leg_swap"] == 0.3
    # the default camera, recorded: the file's image size gives its focal length
    spec = camera.spec_from_table(saved["camera_used"], "camera_used")
    assert (spec.width, spec.height) == (640.0, 480.0) and float(spec.camera.f) == 640.0
    assert saved["root_std_m"] == [[0.05, 0.05]] * T
    # an --fps against the file's is used, and said
    capsys.readouterr()
    assert main(argv[:-2] + ["--fps", "30", "--force"]) == 0
    assert fake_tracker["fps"] == 30.0 and fake_tracker["wp"].leg_swap == 0.0
    assert "--fps 30: the keypoint file says 25 fps; tracking at 30" in capsys.readouterr().err


def test_view_reprojects_with_the_camera_the_track_recorded(fake_tracker, tmp_path):
    from PIL import Image  # matplotlib's own dependency

    kp = _dataset_file(tmp_path / "kp.json", 25.0)
    out, gif = tmp_path / "motion.json", tmp_path / "walk.gif"
    assert main(["track", "--model", "m.npz", "--keypoints", str(kp), "-o", str(out)]) == 0
    assert main(["view", str(out), "-o", str(gif), "--keypoints", str(kp), "--every", "10"]) == 0
    assert Image.open(gif).n_frames == len(range(0, T, 10))


def test_root_spread_in_the_json_is_null_where_unknown():
    res = world_result(planted_walk(T=5)[0])
    assert world_files.result_dict(res)["root_std_m"] is None  # a result without one
    spread = np.array([[np.nan, np.nan], [0.1, 0.02], [0.2, 0.03], [0.3, 0.04], [0.4, 0.05]])
    got = world_files.result_dict(res._replace(root_std=spread))["root_std_m"]
    assert got == [[None, None], [0.1, 0.02], [0.2, 0.03], [0.3, 0.04], [0.4, 0.05]]
