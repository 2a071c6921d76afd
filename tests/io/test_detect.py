"""2D keypoints from video (`io.keypoints.detect`, ``aspace-jax detect``): the BlazePose
to COCO mapping, the detector's file, the detector run in another Python (a stand-in
script here, MediaPipe itself on the data's real clips where its environment exists),
and the chain detect -> track --keypoints -> view."""

import json
import os
import stat
from pathlib import Path

import numpy as np
import pytest

from aspace_jax import cli
from aspace_jax.core import body, camera
from aspace_jax.io import keypoints
from aspace_jax.io.keypoints import detect

# BlazePose's landmark numbers of the COCO-17 keypoints, from MediaPipe's documentation
# (pose landmark model): nose 0, eyes 2 and 5, ears 7 and 8, shoulders 11/12, elbows
# 13/14, wrists 15/16, hips 23/24, knees 25/26, ankles 27/28
COCO_FROM_BLAZEPOSE = [0, 2, 5, 7, 8, 11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28]


def _canned(n=6, person=(1, 2, 4), fps=25.0, size=(320, 240)):
    """A detector file of ``n`` frames with a person in frames ``person``: landmark i of
    frame t at (10 t + i, 100 + i) px, visibility 0.5 + i / 100, world (i, -i, t) cm."""
    image, world = [], []
    for t in range(n):
        if t not in person:
            image.append(None)
            world.append(None)
            continue
        image.append([[10.0 * t + i, 100.0 + i, 0.5 + i / 100] for i in range(33)])
        world.append([[i / 100, -i / 100, t / 100] for i in range(33)])
    return {
        "video": "clip.avi",
        "fps": fps,
        "width": size[0],
        "height": size[1],
        "frames": n,
        "detector": "stand-in",
    }, {
        "image": image,
        "world": world,
    }


def _write_canned(path, **kw):
    head, body_ = _canned(**kw)
    path.write_text(json.dumps(head | body_))
    return path


def test_coco_keypoints_are_the_blazepose_landmarks_of_their_names():
    assert list(detect.COCO_FROM_BLAZEPOSE) == COCO_FROM_BLAZEPOSE


def test_detection_to_coco_file_and_back(tmp_path):
    """The detector's file -> COCO dataset file -> `read_coco`: frames, rate, image
    size, and each joint as the COCO mapping builds it from the landmarks by hand."""
    det = detect.read_detection(_write_canned(tmp_path / "lm.json"))
    assert det.fps == 25.0 and det.image_size == (320.0, 240.0)
    assert np.isnan(det.image[[0, 3, 5]]).all() and np.isfinite(det.image[[1, 2, 4]]).all()
    detect.write_keypoints(tmp_path / "kp.json", det)
    kp = keypoints.read(tmp_path / "kp.json")
    assert kp.fps == 25.0 and kp.image_size == (320.0, 240.0)
    # frames 1..4 (the file's first and last frames with a person); frame 3 all missing
    assert kp.frames.tolist() == [1, 2, 3, 4]
    assert (kp.confidence[2] == 0).all()
    for row, t in ((0, 1), (1, 2), (3, 4)):
        lm = lambda i: (10.0 * t + i, 100.0 + i)  # noqa: E731
        J = body.JOINT_INDEX
        np.testing.assert_allclose(kp.points[row, J["l_knee"]], lm(25))
        np.testing.assert_allclose(kp.points[row, J["r_heel"]], lm(28))  # COCO's ankle stands for the heel
        np.testing.assert_allclose(kp.points[row, J["pelvis"]], np.mean([lm(23), lm(24)], axis=0))
        np.testing.assert_allclose(kp.points[row, J["head"]], np.mean([lm(i) for i in (0, 2, 5, 7, 8)], axis=0))
        np.testing.assert_allclose(kp.confidence[row, J["r_wrist"]], 0.5 + 16 / 100)


def test_a_detection_written_reads_back(tmp_path):
    det = detect.read_detection(_write_canned(tmp_path / "lm.json"))
    detect.write_detection(tmp_path / "again.json", det)
    back = detect.read_detection(tmp_path / "again.json")
    np.testing.assert_array_equal(back.image, det.image)
    np.testing.assert_array_equal(back.world, det.world)
    assert (back.fps, back.image_size, back.detector) == (det.fps, det.image_size, det.detector)


def test_min_visibility_drops_keypoints(tmp_path):
    det = detect.read_detection(_write_canned(tmp_path / "lm.json"))
    pts, conf = detect.coco_keypoints(det, min_visibility=0.6)
    # visibility 0.5 + i/100: landmarks below 10 go, the rest stay
    kept = [i for i in COCO_FROM_BLAZEPOSE if 0.5 + i / 100 >= 0.6]
    assert (conf[1] > 0).sum() == len(kept) and (conf[0] == 0).all()
    assert (pts[conf == 0] == 0).all()


def test_world_joints_turn_mediapipes_frame_to_y_up(tmp_path):
    det = detect.read_detection(_write_canned(tmp_path / "lm.json"))
    W = detect.world_joints(det)
    t, J = 2, body.JOINT_INDEX
    # landmark i at (i, -i, t) cm in MediaPipe's frame (y down, z away): (i, i, -t) here
    np.testing.assert_allclose(W[t, J["l_heel"]], [0.29, 0.29, -0.02])
    np.testing.assert_allclose(W[t, J["neck"]], [0.115, 0.115, -0.02])
    assert np.isnan(W[0]).all()


@pytest.mark.parametrize(
    "edit, said",
    [
        (lambda d: d | {"fps": 0}, "fps: expected a positive number"),
        (lambda d: d | {"frames": 7}, "image: expected a list of 7 frames"),
        (lambda d: d | {"image": d["image"][:2] + [[[1, 2]] * 33] + d["image"][3:]}, r"image\[2\]: expected 33 finite"),
        (lambda d: d | {"world": [None] * 6}, "image and world disagree"),
        (lambda d: d | {"image": [None if f is None else [[1, 2, 1.5]] * 33 for f in d["image"]]}, "visibilities"),
    ],
)
def test_bad_detector_files_are_refused(tmp_path, edit, said):
    head, body_ = _canned()
    (tmp_path / "lm.json").write_text(json.dumps(edit(head | body_)))
    with pytest.raises(ValueError, match=said):
        detect.read_detection(tmp_path / "lm.json")


def _stand_in(tmp_path, canned: Path | None) -> Path:
    """An executable standing in for the detector's Python: it writes ``canned`` where
    the script is told to (argument 3), or fails like a Python without MediaPipe."""
    exe = tmp_path / "python-stand-in"
    if canned is None:
        exe.write_text("#!/bin/sh\necho \"ModuleNotFoundError: No module named 'mediapipe'\" >&2\nexit 1\n")
    else:
        exe.write_text(f'#!/bin/sh\ntest -f "$1" && test -f "$2" && cp "{canned}" "$3"\n')
    exe.chmod(exe.stat().st_mode | stat.S_IEXEC)
    return exe


def test_detect_command_runs_the_detector_python(tmp_path, capsys, monkeypatch):
    video = tmp_path / "clip.avi"
    video.write_bytes(b"not decoded by the stand-in")
    exe = _stand_in(tmp_path, _write_canned(tmp_path / "lm.json"))
    monkeypatch.setenv(detect.ENV, str(exe))
    out = tmp_path / "kp.json"
    assert cli.main(["detect", str(video), "-o", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["frames"] == 6 and summary["frames_with_person"] == 3 and summary["fps"] == 25.0
    assert keypoints.read(out).frames.tolist() == [1, 2, 3, 4]
    # the detector's failure is an error naming it, exit 2
    monkeypatch.setenv(detect.ENV, str(_stand_in(tmp_path, None)))
    assert cli.main(["detect", str(video), "-o", str(tmp_path / "kp2.json")]) == 2
    assert "No module named 'mediapipe'" in capsys.readouterr().err


def test_no_detector_python_says_how_to_make_one(monkeypatch, tmp_path):
    monkeypatch.delenv(detect.ENV, raising=False)
    monkeypatch.chdir(tmp_path)  # no .venv-video here
    monkeypatch.setattr(detect.importlib.util, "find_spec", lambda name: None)
    with pytest.raises(ValueError, match=r"numpy < 2.*make video-env"):
        detect.detector_python()
    with pytest.raises(ValueError, match="no such file"):
        detect.detector_python("/nonexistent/python")


# ---------------------------------------------------------------- the real clips

CLIPS = {  # clip -> (frames, frames the person is wholly in view, fewest detected)
    "casiab_001-nm-01-090.avi": (106, (42, 105), 55),
    "ucb_oakd_060_001_nm-01.avi": (108, (0, 107), 90),
}


@pytest.fixture(scope="module")
def detector_python():
    """The detector's Python as `detect` finds it.  Missing is a failure in CI (which
    makes it: make video-env), a skip elsewhere."""
    try:
        return detect.detector_python()
    except ValueError as exc:
        if os.environ.get("CI"):
            pytest.fail(f"no detector Python in CI: {exc}")
        pytest.skip("no detector Python (make video-env)")


@pytest.mark.realdata
@pytest.mark.parametrize("clip", sorted(CLIPS))
def test_mediapipe_finds_the_walker_in_the_real_clips(data_root, detector_python, clip):
    det = detect.run_detector(data_root / "video" / clip, detector_python, timeout=300)
    n, (first, last), fewest = CLIPS[clip]
    found = np.flatnonzero(np.isfinite(det.image[:, 0, 0]))
    assert det.image.shape == (n, 33, 3) and len(found) >= fewest
    assert first <= found[0] and found[-1] <= last
    # a person: the head above the hips above the ankles, inside the image
    J = body.JOINT_INDEX
    kp_pts, conf = detect.coco_keypoints(det)
    seen = kp_pts[conf > 0]
    assert (seen >= 0).all() and (seen <= det.image_size).all() and (conf[found] > 0).mean() > 0.9
    W = detect.world_joints(det)[found]
    assert (W[:, J["head"], 1] > W[:, J["pelvis"], 1]).mean() > 0.95
    assert (W[:, J["pelvis"], 1] > W[:, J["l_heel"], 1]).mean() > 0.95


@pytest.fixture(scope="module")
def walk_model_file(data_root, tmp_path_factory):
    """A walking model of three CMU walks (three people), for tracking the clips."""
    out = tmp_path_factory.mktemp("model") / "walk.npz"
    assert cli.main(["train", "16_15", "35_01", "07_01", "-o", str(out), "--data", str(data_root)]) == 0
    return out


@pytest.mark.realdata
def test_video_to_3d_to_animation(data_root, detector_python, tmp_path, walk_model_file, capsys):
    """detect, then track --keypoints, then view, on the side-view clip: the tracked
    walk follows the detections (reprojected within 12 px, median over joints and
    frames) and the animation has a frame per shown frame, frames that differ."""
    from PIL import Image  # matplotlib's own dependency

    kp, motion, gif = tmp_path / "kp.json", tmp_path / "motion.json", tmp_path / "walk.gif"
    video = data_root / "video" / "casiab_001-nm-01-090.avi"
    assert cli.main(["detect", str(video), "-o", str(kp), "--python", detector_python]) == 0
    argv = ["track", "--model", str(walk_model_file), "--keypoints", str(kp), "-o", str(motion)]
    assert cli.main(argv + ["--particles", "200", "--camera-height", "1.0"]) == 0
    out = json.loads(motion.read_text())
    assert out["fps"] == 25.0 and len(out["joints"]) >= 55
    spec = camera.spec_from_table(out["camera_used"], "motion.json")
    P = np.asarray(camera.project(spec.camera, np.asarray(out["joints"])))
    seen = keypoints.read(kp)
    err = np.linalg.norm(P - seen.points, axis=-1)
    assert np.nanmedian(err) < 12.0, np.nanmedian(err)
    capsys.readouterr()
    assert cli.main(["view", str(motion), "-o", str(gif), "--keypoints", str(kp), "--every", "4"]) == 0
    im = Image.open(gif)
    assert im.n_frames == len(range(0, len(out["joints"]), 4))
    frames = []
    for k in (0, im.n_frames - 1):
        im.seek(k)
        frames.append(np.asarray(im.convert("L"), float))
    assert np.abs(frames[0] - frames[1]).mean() > 1.0
    capsys.readouterr()


def test_view_without_a_recorded_camera_asks_for_one(tmp_path, capsys):
    motion = tmp_path / "m.json"
    J = np.zeros((2, 15, 3)) + np.arange(15)[None, :, None] * 0.1
    motion.write_text(json.dumps({"fps": 25.0, "joints": J.tolist()}))
    kp = tmp_path / "kp.csv"
    kp.write_text("frame,joint,x,y,confidence\n0,head,1,2,1\n1,head,1,2,1\n")
    assert cli.main(["view", str(motion), "-o", str(tmp_path / "v.gif"), "--keypoints", str(kp)]) == 2
    assert "records no camera" in capsys.readouterr().err and not (tmp_path / "v.gif").exists()
