import json
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax.core import body, camera
from aspace_jax.io import keypoints
from aspace_jax.io.keypoints import Keypoints

J = body.JOINT_INDEX


def _coco_entry(frame, kps, score=0.9, **extra):
    """A COCO result entry; kps: {coco name: (x, y, c)}, the others missing (0, 0, 0)."""
    flat = []
    for name in keypoints.COCO_KEYPOINTS:
        flat += list(kps.get(name, (0, 0, 0)))
    return {"image_id": frame, "category_id": 1, "keypoints": flat, "score": score, **extra}


# frame 3: a hand-computed example; frame 4 absent; frame 5: hips and shoulders only
FRAME3 = {
    "nose": (100, 50, 0.9),
    "left_eye": (104, 46, 0.8),
    "right_eye": (96, 46, 0.0),
    "left_ear": (110, 48, 0.6),
    "left_shoulder": (130, 100, 0.9),
    "right_shoulder": (70, 100, 0.0),
    "left_elbow": (140, 150, 0.5),
    "right_elbow": (60, 150, 0.4),
    "left_wrist": (145, 190, 0.3),
    "right_wrist": (55, 190, 0.2),
    "left_hip": (120, 200, 0.7),
    "right_hip": (80, 200, 0.5),
    "left_knee": (121, 300, 1.0),
    "right_knee": (79, 300, 0.95),
    "left_ankle": (122, 400, 0.85),
    "right_ankle": (78, 400, 0.0),
}
FRAME5 = {
    "left_shoulder": (131, 101, 0.6),
    "right_shoulder": (71, 99, 0.8),
    "left_hip": (121, 201, 0.4),
    "right_hip": (81, 203, 1.0),
}


def _expected():
    """The 15-joint content of FRAME3/FRAME5 computed by hand (module docstring mapping)."""
    P = np.full((3, 15, 2), np.nan)
    C = np.zeros((3, 15))

    def put(t, joint, x, y, c):
        P[t, J[joint]] = (x, y)
        C[t, J[joint]] = c

    put(0, "head", (100 + 104 + 110) / 3, (50 + 46 + 48) / 3, (0.9 + 0.8 + 0.6) / 3)  # right eye, ears: c = 0
    put(0, "pelvis", 100, 200, 0.5)  # mid-hips, min confidence
    # neck: the right shoulder is missing, so no neck
    put(0, "l_shoulder", 130, 100, 0.9)
    put(0, "l_elbow", 140, 150, 0.5), put(0, "r_elbow", 60, 150, 0.4)
    put(0, "l_wrist", 145, 190, 0.3), put(0, "r_wrist", 55, 190, 0.2)
    put(0, "l_hip", 120, 200, 0.7), put(0, "r_hip", 80, 200, 0.5)
    put(0, "l_knee", 121, 300, 1.0), put(0, "r_knee", 79, 300, 0.95)
    put(0, "l_heel", 122, 400, 0.85)  # heel <- ankle; right ankle missing
    put(2, "l_shoulder", 131, 101, 0.6), put(2, "r_shoulder", 71, 99, 0.8)
    put(2, "neck", 101, 100, 0.6)
    put(2, "l_hip", 121, 201, 0.4), put(2, "r_hip", 81, 203, 1.0)
    put(2, "pelvis", 101, 202, 0.4)
    return P, C


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text if isinstance(text, str) else json.dumps(text))
    return p


def _same(a: Keypoints, b: Keypoints):
    np.testing.assert_array_equal(a.frames, b.frames)
    np.testing.assert_allclose(a.confidence, b.confidence, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(np.isnan(a.points), np.isnan(b.points))
    np.testing.assert_allclose(a.points, b.points, rtol=0, atol=1e-9)


# ---------------------------------------------------------------- readers


def test_coco_mapping_by_hand(tmp_path):
    p = _write(tmp_path, "det.json", [_coco_entry(5, FRAME5, bbox=[0, 0, 1, 1]), _coco_entry(3, FRAME3)])
    kp = keypoints.read(p)
    assert kp.source == str(p)
    assert kp.points.shape == (3, 15, 2) and kp.confidence.shape == (3, 15)
    assert kp.points.dtype == np.float64 and kp.frames.dtype == np.int64
    np.testing.assert_array_equal(kp.frames, [3, 4, 5])
    P, C = _expected()
    _same(kp, Keypoints(P, C, np.array([3, 4, 5]), ""))
    assert np.all(kp.confidence[1] == 0) and np.all(np.isnan(kp.points[1]))  # the absent frame


def test_csv_equals_coco(tmp_path):
    P, C = _expected()
    lines = ["frame,joint,x,y,confidence"]
    for t, frame in enumerate([3, 4, 5]):
        for j, name in enumerate(body.JOINTS):
            if C[t, j] > 0:
                lines.append(f"{frame},{name},{float(P[t, j, 0])!r},{float(P[t, j, 1])!r},{float(C[t, j])!r}")
    lines.insert(3, "3,neck,,,0")  # an explicit missing row is a missing keypoint
    lines.insert(5, "")  # a blank line is skipped
    a = keypoints.read(_write(tmp_path, "det.csv", "\r\n".join(lines) + "\r\n"))
    b = keypoints.read(_write(tmp_path, "det.json", [_coco_entry(3, FRAME3), _coco_entry(5, FRAME5)]))
    _same(a, b)


def test_coco_visibility_flags(tmp_path):
    kps = {"left_hip": (120, 200, 2), "right_hip": (80, 200, 1), "nose": (100, 50, 0), "left_knee": (1, 2, 2)}
    kp = keypoints.read_coco(_write(tmp_path, "gt.json", [_coco_entry(0, kps)]))
    assert kp.confidence[0, J["l_hip"]] == 1.0 and kp.confidence[0, J["r_hip"]] == 1.0
    assert kp.confidence[0, J["pelvis"]] == 1.0 and kp.confidence[0, J["l_knee"]] == 1.0
    assert kp.confidence[0, J["head"]] == 0.0  # flag 0: missing
    # without any 2, the values 0/1 are confidences (the same numbers)
    kps = {"left_hip": (120, 200, 1), "right_hip": (80, 200, 0.5)}
    kp = keypoints.read_coco(_write(tmp_path, "det.json", [_coco_entry(0, kps)]))
    assert kp.confidence[0, J["pelvis"]] == 0.5


def _coco_cases():
    ok = _coco_entry(7, FRAME3)

    def with_(**kw):
        return [{**ok, **kw}]

    def kp_at(m, v):
        e = json.loads(json.dumps(ok))
        e["keypoints"][m] = v
        return [e]

    no_kp = {k: v for k, v in ok.items() if k != "keypoints"}
    no_id = {k: v for k, v in ok.items() if k != "image_id"}
    no_cat = {k: v for k, v in ok.items() if k != "category_id"}
    return [
        ("invalid json", '[{"image_id": 1,', ["not valid JSON"]),
        ("not a list", '{"detections": []}', ["expected a list", "'annotations'"]),
        ("empty list", "[]", ["empty"]),
        ("entry not an object", "[3]", ["entry 0", "object"]),
        ("missing keypoints", [ok, no_kp], ["entry 1", "'keypoints'"]),
        ("missing image_id", [no_id], ["entry 0", "'image_id'"]),
        ("missing category_id", [no_cat], ["entry 0", "'category_id'"]),
        ("other category", with_(category_id=2), ["entry 0", "frame 7", "'category_id'"]),
        ("second person", [ok, ok], ["entry 1", "a second person in frame 7"]),
        ("keypoints length", with_(keypoints=[0.0] * 50), ["entry 0", "frame 7", "'keypoints'", "51"]),
        ("keypoints not a list", with_(keypoints="x"), ["entry 0", "'keypoints'", "51"]),
        ("non-numeric", kp_at(4, "a"), ["entry 0", "frame 7", "'keypoints'[4]", "left_eye.y"]),
        ("NaN", json.dumps(kp_at(0, 0.0)).replace("[0.0,", "[NaN,", 1), ["entry 0", "'keypoints'[0]", "nan"]),
        ("Infinity", json.dumps(kp_at(3, 0.0)).replace("0.0", "-Infinity", 1), ["'keypoints'[", "inf"]),
        ("huge", json.dumps(kp_at(0, 0.0)).replace("[0.0,", "[1e999,", 1), ["'keypoints'[0]", "inf"]),
        ("negative frame", with_(image_id=-1), ["entry 0", "'image_id'", "-1"]),
        ("float frame", with_(image_id=1.5), ["entry 0", "'image_id'", "1.5"]),
        ("bool frame", with_(image_id=True), ["entry 0", "'image_id'"]),
        ("confidence > 1", kp_at(2, 1.5), ["entry 0", "frame 7", "'keypoints'[2]", "nose.c", "[0, 1]"]),
        ("negative confidence", kp_at(5, -0.1), ["entry 0", "'keypoints'[5]", "left_eye.c"]),
        ("bad score", with_(score="high"), ["entry 0", "'score'"]),
        ("frame span", [ok, _coco_entry(10**8, FRAME5)], ["span more than"]),
    ]


def assert_refused(load, p, parts):
    """load(p) raises a ValueError whose message names the file p and every one of parts."""
    with pytest.raises(ValueError) as exc:
        load(p)
    msg = str(exc.value)
    assert str(p) in msg
    for part in parts:
        assert part in msg, (part, msg)


@pytest.mark.parametrize("name, content, parts", _coco_cases(), ids=[c[0] for c in _coco_cases()])
def test_coco_bad_input(tmp_path, name, content, parts):
    p = _write(tmp_path, "bad_detections.json", content)
    assert_refused(keypoints.read, p, parts)


HEAD = "frame,joint,x,y,confidence\n"
CSV_CASES = [
    ("wrong header", "frame,joint,x,y\n1,head,1,2\n", [":1:", "header", "frame,joint,x,y,confidence"]),
    ("header order", "joint,frame,x,y,confidence\n", [":1:", "header"]),
    ("column count", HEAD + "1,head,1,2,1\n1,neck,1,2\n", [":3:", "5 columns", "got 4"]),
    ("non-numeric x", HEAD + "1,head,abc,2,1\n", [":2:", "'x'", "abc"]),
    ("nan y", HEAD + "1,head,1,nan,1\n", [":2:", "'y'", "not finite"]),
    ("inf confidence", HEAD + "1,head,1,2,inf\n", [":2:", "'confidence'"]),
    ("confidence > 1", HEAD + "1,head,1,2,1.5\n", [":2:", "'confidence'", "[0, 1]"]),
    ("negative confidence", HEAD + "1,head,1,2,-0.5\n", [":2:", "'confidence'", "[0, 1]"]),
    ("unknown joint", HEAD + "1,head,1,2,1\n1,nose,1,2,1\n", [":3:", "'joint'", "'nose'", "l_heel", "pelvis"]),
    ("duplicate", HEAD + "4,head,1,2,1\n4,neck,1,2,1\n4,head,3,4,1\n", [":4:", "frame 4 head", "line 2"]),
    ("negative frame", HEAD + "-1,head,1,2,1\n", [":2:", "'frame'", "-1"]),
    ("float frame", HEAD + "1.0,head,1,2,1\n", [":2:", "'frame'"]),
    ("empty x", HEAD + "1,head,,2,1\n", [":2:", "'x'", "empty"]),
    ("empty file", "", ["empty file"]),
    ("header only", HEAD, ["no data rows"]),
    ("underscore", HEAD + "1,head,1_0,2,1\n", [":2:", "'x'"]),
]


@pytest.mark.parametrize("name, text, parts", CSV_CASES, ids=[c[0] for c in CSV_CASES])
def test_csv_bad_input(tmp_path, name, text, parts):
    p = _write(tmp_path, "bad_points.csv", text)
    assert_refused(keypoints.read, p, parts)


def test_csv_not_utf8(tmp_path):
    p = tmp_path / "latin.csv"
    p.write_bytes(HEAD.encode() + b"1,h\xe9ad,1,2,1\n")
    with pytest.raises(ValueError, match="not UTF-8"):
        keypoints.read_csv(p)


def test_read_dispatch_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.json"):
        keypoints.read(tmp_path / "missing.json")
    with pytest.raises(FileNotFoundError, match="missing.csv"):
        keypoints.read_csv(tmp_path / "missing.csv")
    d = tmp_path / "folder.json"
    d.mkdir()
    with pytest.raises(ValueError, match="folder.json: is a directory"):
        keypoints.read(d)
    p = _write(tmp_path, "points.txt", HEAD + "1,head,1,2,1\n")
    with pytest.raises(ValueError) as exc:
        keypoints.read(p)
    assert "points.txt" in str(exc.value) and ".json" in str(exc.value) and ".csv" in str(exc.value)


# ---------------------------------------------------------------- writers, masking


def _observed(seed=0, T=40, drop=0.2):
    cam = camera.lateral(f=800.0, c=(640.0, 360.0))
    kp, _ = keypoints.project_sequence(jax.random.PRNGKey(seed), _walk(T), cam, 30.0, 30.0, 1.5, drop)
    rng = np.random.default_rng(seed)
    conf = np.where(kp.confidence > 0, rng.uniform(0.05, 1.0, kp.confidence.shape), 0.0)
    return kp._replace(confidence=conf, frames=kp.frames + 100)


def test_csv_round_trip_exact(tmp_path):
    kp = _observed()
    kp = kp._replace(confidence=kp.confidence.copy(), points=kp.points.copy())
    kp.confidence[0] = 0  # a first frame with nothing present is kept
    kp.points[0] = np.nan
    p = tmp_path / "out" / "kp.csv"
    keypoints.write_csv(p, kp)
    back = keypoints.read(p)
    np.testing.assert_array_equal(back.frames, kp.frames)
    np.testing.assert_array_equal(back.confidence, kp.confidence)
    np.testing.assert_array_equal(back.points, kp.points)  # NaN in the same places, values bit-exact


def test_coco_dataset_layout_gives_the_image_size(tmp_path):
    """The COCO dataset layout (images + annotations) reads as its annotations would in
    the results layout, with the images' size; images of two sizes are refused."""
    kp = _observed(1)
    results = tmp_path / "kp.json"
    keypoints.write_coco(results, kp)
    entries = json.loads(results.read_text())
    images = [{"id": e["image_id"], "file_name": f"{e['image_id']}.jpg", "width": 640, "height": 480} for e in entries]
    data = tmp_path / "data.json"
    data.write_text(json.dumps({"images": images, "annotations": entries, "categories": [{"id": 1}]}))
    a, b = keypoints.read(results), keypoints.read(data)
    assert a.image_size is None and b.image_size == (640.0, 480.0)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.frames, b.frames)
    images[3]["width"] = 1280
    data.write_text(json.dumps({"images": images, "annotations": entries}))
    with pytest.raises(ValueError, match=re.escape(str(data)) + r": images of different sizes"):
        keypoints.read(data)
    # the rate, when info gives it (as `detect` writes)
    data.write_text(json.dumps({"images": images[:3], "annotations": entries, "info": {"fps": 25}}))
    assert keypoints.read(data).fps == 25.0 and a.fps is None
    for bad in (0, "25", True, None):
        data.write_text(json.dumps({"annotations": entries, "info": {"fps": bad}}))
        if bad is None:
            assert keypoints.read(data).fps is None
            continue
        with pytest.raises(ValueError, match=re.escape(str(data)) + r": info\.fps: expected a positive frame rate"):
            keypoints.read(data)


def test_coco_round_trip(tmp_path):
    kp = _observed(1)
    p = tmp_path / "kp.json"
    keypoints.write_coco(p, kp)
    back = keypoints.read(p)
    np.testing.assert_array_equal(back.frames, kp.frames)
    kept = [J[n] for n in keypoints.COCO_WRITE]  # the 13 joints with a COCO slot
    np.testing.assert_array_equal(back.confidence[:, kept], kp.confidence[:, kept])
    np.testing.assert_array_equal(back.points[:, kept], kp.points[:, kept])
    # pelvis and neck are re-derived from the hips and shoulders
    hips = kp.points[:, [J["l_hip"], J["r_hip"]]]
    np.testing.assert_allclose(back.points[:, J["pelvis"]], hips.mean(axis=1), atol=1e-9)
    np.testing.assert_array_equal(
        back.confidence[:, J["pelvis"]], kp.confidence[:, [J["l_hip"], J["r_hip"]]].min(axis=1)
    )
    entry = json.loads(p.read_text())[0]
    assert entry["category_id"] == 1 and len(entry["keypoints"]) == 51 and entry["image_id"] == 100


def test_writers_refuse_bad_records(tmp_path):
    kp = _observed()
    bad = kp._replace(confidence=kp.confidence * 2.0)
    with pytest.raises(ValueError, match="confidence"):
        keypoints.write_csv(tmp_path / "x.csv", bad)
    bad = kp._replace(frames=kp.frames[::-1].copy())
    with pytest.raises(ValueError, match="consecutive"):
        keypoints.write_coco(tmp_path / "x.json", bad)
    assert not (tmp_path / "x.csv").exists() and not (tmp_path / "x.json").exists()


def test_mask_low_confidence():
    P = np.arange(2 * 15 * 2, dtype=float).reshape(2, 15, 2)
    C = np.linspace(0, 1, 30).reshape(2, 15)
    kp = Keypoints(P, C, np.array([0, 1]), "x")
    m = keypoints.mask_low_confidence(kp, 0.5)
    low = C < 0.5
    assert low.sum() == 15
    np.testing.assert_array_equal(m.confidence, np.where(low, 0.0, C))
    assert np.all(np.isnan(m.points[low])) and np.array_equal(m.points[~low], P[~low])
    assert np.array_equal(keypoints.mask_low_confidence(kp, 0.0).points[C > 0], P[C > 0])
    for t in (-0.1, 1.5, float("nan"), "0.5"):
        with pytest.raises(ValueError, match="threshold"):
            keypoints.mask_low_confidence(kp, t)


# ---------------------------------------------------------------- cameras


def test_camera_toml_round_trip(tmp_path):
    R = np.asarray(camera.lateral(distance=4.0).R)
    cam = camera.Camera(
        f=jnp.asarray(1000.0), c=jnp.asarray([640.5, 359.25]), R=jnp.asarray(R), t=jnp.asarray([0.1, -0.2, 4.0])
    )
    for spec in (camera.CameraSpec(cam, 1280.0, 720.0, 1.1), camera.CameraSpec(cam, None, None, 1.0)):
        p = tmp_path / "cam.toml"
        camera.save_toml(p, spec)
        back = camera.load_toml(p)
        assert back.width == spec.width and back.height == spec.height
        assert back.fy_over_fx == pytest.approx(spec.fy_over_fx, rel=1e-15)
        for a, b in zip(back.camera, spec.camera):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    text = p.read_text()
    assert "f = 1000.0" in text and "fx" not in text


def _toml(tmp_path, body_text):
    p = tmp_path / "camera.toml"
    p.write_text(body_text)
    return p


GOOD = "f = 900\nc = [320, 240]\nR = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\nt = [0, 0, 5]\n"
CAMERA_CASES = [
    ("not a rotation", GOOD.replace("[0, 1, 0]", "[0, 1.01, 0]"), ["'R'", "not a rotation"]),
    ("reflection", GOOD.replace("[0, 0, 1]]", "[0, 0, -1]]"), ["'R'", "det"]),
    ("R shape", GOOD.replace("[[1, 0, 0], ", "["), ["'R'", "3 rows"]),
    ("unknown key", GOOD + "k1 = 0.1\n", ["'k1'", "allowed keys", "fx", "height"]),
    ("negative f", GOOD.replace("f = 900", "f = -900"), ["'f'", "positive"]),
    ("fx without fy", GOOD.replace("f = 900", "fx = 900"), ["'f'", "fy"]),
    ("f and fx", GOOD + "fx = 900\n", ["either 'f'"]),
    ("c length", GOOD.replace("[320, 240]", "[320, 240, 1]"), ["'c'", "2 numbers"]),
    ("t length", GOOD.replace("[0, 0, 5]", "[0, 5]"), ["'t'", "3 numbers"]),
    ("t text", GOOD.replace("[0, 0, 5]", '[0, 0, "5"]'), ["'t[2]'", "number"]),
    ("nan", GOOD.replace("f = 900", "f = nan"), ["'f'", "finite"]),
    ("missing t", GOOD.replace("t = [0, 0, 5]\n", ""), ["missing key 't'"]),
    ("width zero", GOOD + "width = 0\n", ["'width'", "positive"]),
]


@pytest.mark.parametrize("name, text, parts", CAMERA_CASES, ids=[c[0] for c in CAMERA_CASES])
def test_camera_toml_bad(tmp_path, name, text, parts):
    p = _toml(tmp_path, "[camera]\n" + text)
    assert_refused(camera.load_toml, p, parts)


def test_camera_toml_tables(tmp_path):
    with pytest.raises(ValueError, match=r"missing \[camera\] table"):
        camera.load_toml(_toml(tmp_path, GOOD))
    with pytest.raises(ValueError, match="unknown top-level key"):
        camera.load_toml(_toml(tmp_path, "[camera]\n" + GOOD + "[lens]\nk1 = 0\n"))
    with pytest.raises(FileNotFoundError, match="nope.toml"):
        camera.load_toml(tmp_path / "nope.toml")
    spec = camera.load_toml(_toml(tmp_path, "[camera]\n" + GOOD))
    assert spec.width is None and spec.fy_over_fx == 1.0 and float(spec.camera.f) == 900.0


def test_default_camera():
    spec = camera.default_camera(640, 480, camera_height=1.2, distance=4.0)
    cam = spec.camera
    assert float(cam.f) == 640.0 and spec.width == 640.0 and spec.fy_over_fx == 1.0
    np.testing.assert_allclose(np.asarray(cam.c), [320.0, 240.0])
    np.testing.assert_allclose(np.asarray(cam.R)[2], [1, 0, 0], atol=1e-12)  # looks along +x
    # the origin's vertical at camera height is on the optical axis, 4 m deep
    X = np.array([[0.0, 1.2, 0.0], [0.0, 0.2, 0.5], [6.0, 1.2, 5.0]])
    uv = np.asarray(camera.project(cam, X))
    np.testing.assert_allclose(uv[0], [320.0, 240.0], atol=1e-9)
    np.testing.assert_allclose(uv[1], [320 + 640 * 0.5 / 4, 240 + 640 * 1.0 / 4], atol=1e-9)  # below, right
    assert 0 < uv[1, 0] < 640 and 0 < uv[1, 1] < 480
    np.testing.assert_allclose(uv[2, 0], 640.0, atol=1e-9)  # 26.6° off axis: the image edge (53° FOV)
    assert float(camera.depth(cam, X[0])) == pytest.approx(4.0)
    c0 = camera.default_camera(1920, 1080).camera
    np.testing.assert_allclose(-np.asarray(c0.R).T @ np.asarray(c0.t), [0, 1.0, 0], atol=1e-12)
    with pytest.raises(ValueError, match="width"):
        camera.default_camera(0, 480)


def test_default_camera_tilted_and_with_a_lens():
    """A camera pitched 20° down sees the floor point on its optical axis at the image
    centre and a point level with it f·tan 20° above the centre; a field of view of 90°
    across the 1280 px side is f = 640 px; focal and fov together are refused."""
    spec = camera.default_camera(1280, 720, camera_height=1.5, tilt_deg=20.0, fov_deg=90.0)
    cam = spec.camera
    np.testing.assert_allclose(float(cam.f), 640.0, rtol=1e-12)
    t = np.radians(20.0)
    on_axis = np.array([1.5 / np.tan(t), 0.0, 0.0])  # where the optical axis meets the floor
    level = np.array([5.0, 1.5, 0.0])
    uv = np.asarray(camera.project(cam, np.stack([on_axis, level])))
    np.testing.assert_allclose(uv[0], [640.0, 360.0], atol=1e-9)
    np.testing.assert_allclose(uv[1], [640.0, 360.0 - 640.0 * np.tan(t)], atol=1e-9)
    np.testing.assert_allclose(-np.asarray(cam.R).T @ np.asarray(cam.t), [0.0, 1.5, 0.0], atol=1e-12)
    assert float(camera.default_camera(640, 480, focal=900.0).camera.f) == 900.0
    # a level camera is the one this function always gave
    level_cam = camera.default_camera(640, 480, tilt_deg=0.0).camera
    np.testing.assert_array_equal(np.asarray(level_cam.R), np.asarray(camera.default_camera(640, 480).camera.R))
    for kw, match in (
        ({"focal": 900.0, "fov_deg": 60.0}, "focal or fov_deg, not both"),
        ({"tilt_deg": 90.0}, r"tilt_deg must be within \(-90, 90\)"),
        ({"fov_deg": 180.0}, r"fov_deg must be within \(0, 180\)"),
        ({"focal": -1.0}, "focal"),
    ):
        with pytest.raises(ValueError, match=match):
            camera.default_camera(640, 480, **kw)


def test_square_pixels():
    R = np.asarray(camera.look_at([0.3, 1.5, 6.0], [0.0, 1.0, 0.0]).R)
    t = -R @ np.array([0.3, 1.5, 6.0])
    fx, fy, c = 1000.0, 1150.0, np.array([640.0, 360.0])
    X = np.random.default_rng(0).uniform(-1, 1, size=(20, 3)) + [0, 1, 0]
    Xc = X @ R.T + t
    uv = np.stack([fx * Xc[:, 0] / Xc[:, 2] + c[0], fy * Xc[:, 1] / Xc[:, 2] + c[1]], axis=-1)  # non-square
    spec = camera.CameraSpec(
        camera.Camera(jnp.asarray(fx), jnp.asarray(c), jnp.asarray(R), jnp.asarray(t)), None, None, fy / fx
    )
    sq = camera.square_pixels(uv, spec)
    np.testing.assert_allclose(sq, np.asarray(camera.project(spec.camera, X)), atol=1e-9)
    assert not np.allclose(sq, uv, atol=1.0)
    np.testing.assert_array_equal(sq[:, 0], uv[:, 0])
    assert np.isnan(camera.square_pixels(np.array([np.nan, np.nan]), spec)).all()
    # file_pixels takes the projection back to the file's non-square pixels
    back = camera.file_pixels(camera.project(spec.camera, X), spec.camera, spec.fy_over_fx)
    np.testing.assert_allclose(back, uv, atol=1e-9)


# ---------------------------------------------------------------- project_sequence


def _walk(T, fps=30.0):
    """A body-model walker along x′ (T,15,3) in the lateral camera's world."""
    t = np.arange(T) / fps
    u = np.zeros((T, 12, 3))
    u[:, :, 1] = -1.0
    u[:, [0, 2], :] = [0, 0, 1]
    u[:, [1, 3], :] = [0, 1, 0]
    swing = 0.4 * np.sin(2 * np.pi * t)
    for i, s in ((4, 1), (5, -1), (8, -1), (9, 1)):
        u[:, i] = np.stack([np.sin(s * swing), -np.cos(s * swing), 0 * t], axis=-1)
    L = np.array([0.22, 0.52, 0.36, 0.22, 0.44, 0.43, 0.43, 0.42, 0.29, 0.29, 0.27, 0.27])
    root = np.stack([1.2 * t - 1.0, 0.9 + 0 * t, 0 * t], axis=-1)
    return np.array(body.forward(u.reshape(T, -1), L, root))


def test_project_sequence_stats():
    cam = camera.lateral(f=1000.0, c=(640.0, 360.0))
    joints = _walk(1201, fps=120.0)
    kp, out = keypoints.project_sequence(jax.random.PRNGKey(1), joints, cam, 120.0, 60.0, 2.0, 0.3)
    assert kp.points.shape == (601, 15, 2) and out.shape == (601, 15, 3)
    np.testing.assert_array_equal(kp.frames, np.arange(601))
    np.testing.assert_allclose(out, joints[::2], atol=1e-12)  # 60 Hz = every other 120 Hz frame
    missing = kp.confidence == 0
    assert abs(missing.mean() - 0.3) < 0.02  # 9015 keypoints: 4 standard errors
    assert np.array_equal(np.isnan(kp.points).any(-1), missing)
    assert set(np.unique(kp.confidence)) == {0.0, 1.0}
    clean = np.asarray(camera.project(cam, jnp.asarray(out)))
    res = (kp.points - clean)[~missing]
    assert abs(res.std() / 2.0 - 1) < 0.03 and abs(res.mean()) < 0.1
    # the same key gives the same observations, the noise-free ones with noise_px = 0
    kp2, _ = keypoints.project_sequence(jax.random.PRNGKey(1), joints, cam, 120.0, 60.0, 2.0, 0.3)
    np.testing.assert_array_equal(kp2.points, kp.points)
    kp3, _ = keypoints.project_sequence(jax.random.PRNGKey(2), joints, cam, 120.0, 60.0, 2.0, 0.3)
    assert not np.array_equal(kp3.confidence, kp.confidence)
    kp0, _ = keypoints.project_sequence(1, joints, cam, 120.0, 60.0, 0.0, 0.0)
    np.testing.assert_allclose(kp0.points, clean, atol=1e-9)


def test_project_sequence_resampling_exact():
    T = 121
    t = np.arange(T) / 120.0
    a = np.random.default_rng(0).normal(size=(15, 3)) + [0, 1, 0]
    b = np.random.default_rng(1).normal(size=(15, 3))
    lin = a + b * t[:, None, None]
    cam = camera.lateral()
    for fps_out, n in ((50.0, 51), (30.0, 31), (120.0, 121), (200.0, 201), (7.0, 8)):
        kp, out = keypoints.project_sequence(0, lin, cam, 120.0, fps_out, 0.0, 0.0)
        assert out.shape == (n, 15, 3) and kp.points.shape == (n, 15, 2)
        tk = np.arange(n) / fps_out
        np.testing.assert_allclose(out, a + b * tk[:, None, None], atol=1e-12, rtol=0)
    one, _ = keypoints.project_sequence(0, lin[:1], cam, 120.0, 30.0, 0.0, 0.0)
    assert one.points.shape == (1, 15, 2)


def test_project_sequence_behind_camera_and_errors():
    cam = camera.lateral(distance=5.0)  # at z′ = +5 looking along −z′
    joints = _walk(10)
    joints[:, body.HEAD, 2] = 6.0  # behind the camera
    kp, _ = keypoints.project_sequence(0, joints, cam, 30.0, 30.0, 0.0, 0.0)
    assert np.all(kp.confidence[:, body.HEAD] == 0) and np.all(kp.confidence[:, body.NECK] == 1)
    for kw, match in (({"fps_out": 0.0}, "fps_out"), ({"drop": 1.5}, "drop"), ({"noise_px": -1.0}, "noise_px")):
        args = dict(fps_in=30.0, fps_out=30.0, noise_px=0.0, drop=0.0) | kw
        with pytest.raises(ValueError, match=match):
            keypoints.project_sequence(0, joints, cam, **args)
    with pytest.raises(ValueError, match="shape"):
        keypoints.project_sequence(0, joints[:, :14], cam, 30.0, 30.0, 0.0, 0.0)
