"""Plug-in Gait's joint centres (`joint_centres.davis_hip`, `joint_centres.chord_joint`,
`joint_centres.pig_arm`) against the published construction on made-up points, and
against Vicon's own joint centres in the Plug-in Gait C3D files of the data folder; and
the C3D parameters they read (`markers.read_c3d`)."""

import warnings

import numpy as np
import pytest

from aspace_jax.core import body
from aspace_jax.io.mocap import conventions, joint_centres, marker_joints, markers

RNG = np.random.default_rng(3)


def test_chord_joint_is_the_right_angle_point_at_the_width_away_from_the_wand():
    """The chord function's three conditions, checked on random triangles: |J − K| = δ,
    the angle H-J-K is right, J lies in the plane of wand, hip and marker, on the other
    side of the hip-marker line from the wand."""
    H = RNG.normal(size=(50, 3))
    K = H + RNG.normal(size=(50, 3)) * 0.4 + [0.0, -0.4, 0.0]
    W = K + RNG.normal(size=(50, 3)) * 0.1
    delta = 0.05
    J = joint_centres.chord_joint(W, H, K, delta)
    np.testing.assert_allclose(np.linalg.norm(J - K, axis=-1), delta, rtol=1e-12)
    np.testing.assert_allclose(np.sum((J - K) * (J - H), axis=-1), 0.0, atol=1e-12)
    normal = np.cross(W - K, H - K)
    np.testing.assert_allclose(np.sum((J - K) * normal, axis=-1), 0.0, atol=1e-12)
    # the wand and J on opposite sides of the line H-K: their cross products with it point opposite ways
    side = np.sum(np.cross(H - K, J - K) * np.cross(H - K, W - K), axis=-1)
    assert np.all(side < 0)
    # no such point when the joint is wider than the hip is far: NaN, not a guess
    assert np.isnan(joint_centres.chord_joint(W[:1], K[:1] + [0.0, 0.01, 0.0], K[:1], delta)).all()


def test_davis_hip_by_hand():
    """Davis et al. 1991 as Plug-in Gait writes it, on a level pelvis facing +x with the
    left ASIS at +y, z up (mm): x = C cos θ sin β − (A + r) cos β, y = ±(C sin θ − d/2),
    z = −C cos θ cos β − (A + r) sin β, from the leg lengths alone and with the subject's
    ASIS distance and ASIS-trochanter distances."""
    ar, al, back = np.array([[0.0, -0.12, 1.0]]), np.array([[0.0, 0.12, 1.0]]), np.array([[-0.15, 0.0, 1.02]])
    origin = np.array([0.0, 0.0, 1.0])
    lengths = {"LLEGLENGTH": 880.0, "RLEGLENGTH": 860.0}
    for extra in ({}, {"INTERASISDISTANCE": 250.0, "LASISTROCANTERDISTANCE": 60.0, "RASISTROCANTERDISTANCE": 70.0}):
        params = lengths | extra
        L = 870.0
        C = 0.115 * L - 15.3
        d = extra.get("INTERASISDISTANCE", 240.0)
        for side, s, leg in (("left", 1.0, 880.0), ("right", -1.0, 860.0)):
            A = extra.get(f"{side[0].upper()}ASISTROCANTERDISTANCE", 0.1288 * leg - 48.56)
            x = C * np.cos(0.5) * np.sin(0.314) - (A + 7.0) * np.cos(0.314)
            y = s * (-(C * np.sin(0.5) - d / 2))
            z = -C * np.cos(0.5) * np.cos(0.314) - (A + 7.0) * np.sin(0.314)
            got = joint_centres.davis_hip(ar, al, back, side, params)
            # the back marker is 2 cm up, so the pelvis tilts forward: x points 0.02/0.15
            # down, z as far back
            c, sn = np.cos(np.arctan2(0.02, 0.15)), np.sin(np.arctan2(0.02, 0.15))
            ex, ey, ez = np.array([c, 0, -sn]), np.array([0, 1.0, 0]), np.array([sn, 0, c])
            np.testing.assert_allclose(got[0], origin + (x * ex + y * ey + z * ez) / 1000, atol=1e-12)


def test_thorax_frame_is_right_handed_with_z_down_and_the_origin_behind_clav():
    """On an upright trunk facing +x (y left, z up in the lab): the frame's x is forward,
    z down, y = z × x (to the right), and the origin a marker radius behind CLAV."""
    clav, strn = np.array([[0.10, 0.0, 1.40]]), np.array([[0.12, 0.0, 1.25]])
    c7, t10 = np.array([[-0.05, 0.0, 1.45]]), np.array([[-0.08, 0.0, 1.20]])
    origin, x, y, z = joint_centres.thorax_frame(clav, c7, strn, t10, 0.007)
    axes = np.stack([x[0], y[0], z[0]])
    np.testing.assert_allclose(axes @ axes.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(np.cross(z[0], x[0]), y[0], atol=1e-12)
    assert x[0, 0] > 0.9 and z[0, 2] < -0.9 and y[0, 1] < -0.99
    np.testing.assert_allclose(origin[0], clav[0] - 0.007 * x[0], atol=1e-15)


# ---------------------------------------------------------------- Vicon's own joint centres

#: the Plug-in Gait walks of the data folder and Vicon's segment origins in them:
#: femur proximal (hip), femur origin (knee), tibia origin (ankle), clavicle origin
#: (shoulder), humerus origin (elbow), radius origin (wrist)
PIG_FILES = ("btk_pig/BELT_C_walk.c3d", "pycgm_sample/pyCGM_Test_walk.c3d")
ORACLE = {"hip": "FEP", "knee": "FEO", "heel": "TIO", "shoulder": "CLO", "elbow": "HUO", "wrist": "RAO"}


@pytest.mark.realdata
@pytest.mark.parametrize("name", PIG_FILES)
def test_joint_centres_match_vicons(data_root, name):
    """Hips, knees, ankles, shoulders, elbows and wrists from the markers and the
    subject's measurements in the file, against the FEP/FEO/TIO/CLO/HUO/RAO points
    Vicon's Plug-in Gait wrote into it: within 2 mm, mean over frames, each joint
    (BELT_C's constant 1 mm is what 16 mm markers give against Plug-in Gait's default
    14, which the code assumes; pyCGM's sample agrees to its float32)."""
    path = data_root / "other" / name
    if not path.is_file():
        pytest.fail(f"{path}: missing from the data folder")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # BELT_C writes its subject parameters twice
        mk = markers.unprefixed(markers.read_c3d(path))
    assert mk.params["LKNEEWIDTH"] > 0 and mk.params["RANKLEWIDTH"] > 0
    res = marker_joints.solve_joints(mk, "plugin_gait")
    assert res.methods["l_knee"].startswith("chord") and res.methods["r_hip"].startswith("davis1991")
    assert res.methods["r_elbow"].startswith("Plug-in Gait elbow") and res.missing == ()
    for joint, tag in ORACLE.items():
        for s in "lr":
            vicon = conventions.to_y_up(mk.positions[:, mk.names.index(f"{s.upper()}{tag}")], res.up)
            err = np.linalg.norm(res.joints[:, body.JOINT_INDEX[f"{s}_{joint}"]] - vicon, axis=-1)
            assert np.isfinite(err).mean() > 0.9, (joint, s)
            assert np.nanmean(err) * 1000 < 2.0, (name, joint, s, np.nanmean(err) * 1000)


@pytest.mark.realdata
def test_parameters_written_twice_keep_the_first_value(data_root):
    """Vicon Nexus writes BELT_C_static's subject parameters twice, some with two values;
    the file reads, the warning says so, and the first value is kept."""
    path = data_root / "other" / "btk_pig" / "BELT_C_static.c3d"
    said = r"34 parameter\(s\) written twice .*the second differs for .*RSTATICPLANTFLEX"
    with pytest.warns(UserWarning, match=said):
        mk = markers.read_c3d(path)
    assert mk.positions.shape[0] == 94
    import pickle  # a record of plain types: it pickles (multiprocessing, deepcopy)

    assert pickle.loads(pickle.dumps(mk)).params == mk.params
    np.testing.assert_allclose(mk.params["RSTATICPLANTFLEX"], 0.16275457, rtol=1e-6)
    np.testing.assert_allclose(mk.params["PELVISLENGTH"], 126.358116, rtol=1e-6)
