"""The animated GIF of a motion (`plots.animation`) and ``aspace-jax view``."""

import json

import numpy as np
import pytest
from PIL import Image

from aspace_jax.core import body
from aspace_jax.core import camera as camera_mod
from aspace_jax.plots import animation
from tests.helpers import walker_joints


def _gif_frames(path):
    """The frames of a GIF as (n, H, W, 3) uint8 and the first frame's delay (ms)."""
    im = Image.open(path)
    frames = []
    for i in range(im.n_frames):
        im.seek(i)
        frames.append(np.asarray(im.convert("RGB")))
    im.seek(0)
    return np.stack(frames), im.info.get("duration")


def test_limb_polyline_is_each_limb_then_a_break():
    J = np.random.default_rng(0).normal(size=(2, 15, 3))
    P = animation.limb_polyline(J)
    assert P.shape == (2, 36, 3)
    for i, (s, e) in enumerate(zip(body.LIMB_START, body.LIMB_END)):
        np.testing.assert_array_equal(P[:, 3 * i], J[:, s])
        np.testing.assert_array_equal(P[:, 3 * i + 1], J[:, e])
        assert np.isnan(P[:, 3 * i + 2]).all()
    assert animation.limb_polyline(J[..., :2]).shape == (2, 36, 2)  # 2D points alike


def test_shown_frames_skip_beyond_the_gif_rate():
    idx, fps = animation.shown_frames(10, 30.0)
    np.testing.assert_array_equal(idx, [0, 2, 4, 6, 8])
    assert fps == 15.0
    idx, fps = animation.shown_frames(10, 24.0)
    assert len(idx) == 10 and fps == 24.0
    idx, fps = animation.shown_frames(10, 24.0, every=3)
    np.testing.assert_array_equal(idx, [0, 3, 6, 9])
    assert fps == 8.0
    for bad, match in (((0, 30.0), "joints"), ((5, 0.0), "fps"), ((5, 30.0, 0), "every")):
        with pytest.raises(ValueError, match=match):
            animation.shown_frames(*bad)


@pytest.fixture(scope="module")
def walk():
    """Two seconds of the synthetic walker at 30 fps, and a truth whose left wrist is
    10 cm higher from frame 30 on."""
    J = walker_joints(0, 2.0, 30.0)
    G = J.copy()
    G[30:, body.L_WRIST, 1] += 0.1
    return J, G


def test_gif_of_a_motion_with_its_truth(walk, tmp_path):
    """One GIF frame per shown frame, at the GIF rate's delay; the frames differ (the
    skeleton moves, the cursor runs); the error is the root-relative eq. 6.1 distance:
    0, then 100 mm / 15 joints."""
    J, G = walk
    a = animation.animate(tmp_path / "w.gif", J, 30.0, truth=G, title="walker")
    frames, delay = _gif_frames(tmp_path / "w.gif")
    assert len(a.frames) == frames.shape[0] == 30 and a.fps == 15.0
    assert delay == a.delay_ms == 70  # 1/15 s to the GIF's hundredths
    changed = np.abs(frames[1:].astype(int) - frames[:-1]).sum(-1) > 0
    assert changed.reshape(len(changed), -1).mean(-1).min() > 1e-3  # every frame moves
    np.testing.assert_allclose(a.error_mm[:30], 0.0, atol=1e-9)
    np.testing.assert_allclose(a.error_mm[30:], 100.0 / 15, rtol=1e-9)


def test_gif_over_the_keypoints(walk, tmp_path):
    """With keypoints and their camera the right panel (the image plane) moves too; the
    keypoints need the camera and the motion's length."""
    J, _ = walk
    cam = camera_mod.lateral(J[:, body.PELVIS])
    K = np.array(camera_mod.project(cam, J))
    K[:, body.HEAD] = np.nan  # a missing keypoint is not drawn (nor an error)
    animation.animate(tmp_path / "k.gif", J, 30.0, keypoints=K, camera=cam, every=4)
    frames, _ = _gif_frames(tmp_path / "k.gif")
    assert frames.shape[0] == 15
    W = frames.shape[2]
    right = np.abs(frames[1:, :, W // 2 :].astype(int) - frames[:-1, :, W // 2 :]).sum(-1) > 0
    assert right.reshape(len(right), -1).mean(-1).min() > 1e-3
    with pytest.raises(ValueError, match="camera"):
        animation.animate(tmp_path / "x.gif", J, 30.0, keypoints=K)
    with pytest.raises(ValueError, match="keypoints"):
        animation.animate(tmp_path / "x.gif", J, 30.0, keypoints=K[:-1], camera=cam)
    with pytest.raises(ValueError, match="truth"):
        animation.animate(tmp_path / "x.gif", J, 30.0, truth=J[:-1])
    assert not (tmp_path / "x.gif").exists()


def test_view_command(walk, tmp_path, capsys):
    """``view`` of a tracked motion's JSON with a truth (here another JSON at twice the
    rate, resampled to the motion's), its summary, and its refusals (exit 2, named)."""
    from aspace_jax.cli import main

    J, G = walk
    (tmp_path / "m.json").write_text(json.dumps({"fps": 30.0, "joints": J.tolist()}))
    # the truth at 60 fps: frames halfway between the motion's
    G60 = np.empty((2 * len(G) - 1, 15, 3))
    G60[0::2], G60[1::2] = G, 0.5 * (G[1:] + G[:-1])
    (tmp_path / "t.json").write_text(json.dumps({"fps": 60.0, "joints": G60.tolist()}))
    capsys.readouterr()
    code = main(
        ["view", str(tmp_path / "m.json"), "--truth", str(tmp_path / "t.json"), "-o", str(tmp_path / "v.gif"), "--json"]
    )
    out = capsys.readouterr()
    assert code == 0, out.err
    summary = json.loads(out.out.strip().splitlines()[-1])
    assert summary["frames"] == _gif_frames(tmp_path / "v.gif")[0].shape[0] == 30
    assert summary["mean_error_mm"] == pytest.approx(0.5 * 100.0 / 15, rel=1e-6)
    for argv, named in (
        (["-o", str(tmp_path / "v.avi")], "-o"),
        (["-o", str(tmp_path / "w.gif"), "--keypoints", str(tmp_path / "k.csv")], "--camera"),
        (["-o", str(tmp_path / "w.gif"), "--every", "0"], "--every"),
        (["-o", str(tmp_path / "v.gif")], "--force"),
        (["-o", str(tmp_path / "w.html"), "--keypoints", str(tmp_path / "k.csv"), "--camera", "c.toml"], "--keypoints"),
    ):
        assert main(["view", str(tmp_path / "m.json"), *argv]) == 2
        err = capsys.readouterr().err
        assert named in err and "Traceback" not in err, err
    assert not (tmp_path / "w.gif").exists() and not (tmp_path / "w.html").exists()
    # the viewer page of the same motion and truth
    assert (
        main(["view", str(tmp_path / "m.json"), "--truth", str(tmp_path / "t.json"), "-o", str(tmp_path / "v.html")])
        == 0
    )
    page = (tmp_path / "v.html").read_text()
    assert page.startswith("<!doctype html>") and '"truth":[[[' in page


def test_mp4_of_a_motion(walk, tmp_path):
    """With the video extra: an H.264 MP4 at the motion's own rate (every frame up to
    `MAX_MP4_FPS`), read back frame by frame by ffmpeg: the count, the size (even) and
    frames that differ.  An unknown suffix is refused naming it."""
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    J, G = walk
    a = animation.animate(tmp_path / "w.mp4", J, 30.0, truth=G, every=2)
    assert len(a.frames) == 30 and a.fps == 15.0
    reader = imageio_ffmpeg.read_frames(str(tmp_path / "w.mp4"))
    meta = next(reader)
    W, H = meta["size"]
    frames = np.stack([np.frombuffer(f, np.uint8).reshape(H, W, 3) for f in reader])
    assert frames.shape[0] == 30 and W % 2 == 0 and H % 2 == 0 and meta["fps"] == 15.0
    step = np.abs(frames[1:].astype(int) - frames[:-1]).max(-1) > 30  # beyond H.264's rounding
    assert step.reshape(len(step), -1).mean(-1).min() > 1e-4
    full = animation.animate(tmp_path / "all.mp4", J[:20], 30.0)
    assert len(full.frames) == 20 and full.fps == 30.0  # no GIF cap
    with pytest.raises(ValueError, match="path: expected a file ending in .gif, .mp4"):
        animation.animate(tmp_path / "w.avi", J, 30.0)
