import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax.core import body
from aspace_jax.datasets import catalogued as datasets
from aspace_jax.datasets import synthetic
from aspace_jax.io import mocap
from aspace_jax.io.mocap import bvh
from aspace_jax.io.mocap.bvh_write import write_bvh
from aspace_jax.io.mocap.frames import to_performance_frame
from tests.reference import bvh_ref

LENGTHS = np.array([0.24, 0.52, 0.36, 0.22, 0.44, 0.45, 0.43, 0.42, 0.29, 0.30, 0.27, 0.26])


def _random_postures(seed=0, T=60):
    """body.forward of random unit limb directions (every orientation, fixed lengths)."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(T, body.N_LIMBS, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    root = rng.normal(scale=2.0, size=(T, 3))
    return np.asarray(body.forward(u.reshape(T, -1), LENGTHS, root))


def _channels6(path):
    return sum("CHANNELS 6" in line for line in open(path))


def test_random_postures_read_back(tmp_path):
    J = _random_postures()
    p = tmp_path / "random.bvh"
    write_bvh(p, J, fps=60.0)
    m = mocap.load_world(p)
    assert m.fps == 60.0 and m.joints.shape == J.shape
    np.testing.assert_allclose(m.joints, J, atol=1e-6, rtol=0)
    assert _channels6(p) == 1  # rigid limbs: only the root has position channels
    # the performance-frame reader agrees too
    np.testing.assert_allclose(mocap.load(p).joints, to_performance_frame(J), atol=1e-6, rtol=0)


def test_synthetic_walker_read_back(tmp_path):
    rng = np.random.default_rng(3)
    g = synthetic.subject_gait(rng)
    lengths = {k: v * g.scale for k, v in synthetic._BASE.items()}
    t = np.arange(0, 2.0, 1 / 120)
    J = synthetic.joints_from_phase(t / g.cycle_s, t, g, lengths)  # no noise: rigid limbs
    p = tmp_path / "walk.bvh"
    write_bvh(p, J, fps=120)
    m = mocap.load_world(p)
    assert m.fps == 120.0
    np.testing.assert_allclose(m.joints, J, atol=1e-6, rtol=0)


def _tpose():
    """The writer's rest pose (T-pose, facing +Z, the subject's left along +X), pelvis at 1 m."""
    L = {name: LENGTHS[i] for i, name in enumerate(body.LIMB_NAMES)}
    X, Y = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    J = np.zeros((15, 3))
    J[body.PELVIS] = [0, 1, 0]
    J[body.L_HIP], J[body.R_HIP] = J[body.PELVIS] + X * L["hip"] / 2, J[body.PELVIS] - X * L["hip"] / 2
    J[body.L_KNEE], J[body.R_KNEE] = J[body.L_HIP] - Y * L["l_thigh"], J[body.R_HIP] - Y * L["r_thigh"]
    J[body.L_HEEL], J[body.R_HEEL] = J[body.L_KNEE] - Y * L["l_leg"], J[body.R_KNEE] - Y * L["r_leg"]
    J[body.NECK] = J[body.PELVIS] + Y * L["torso"]
    J[body.HEAD] = J[body.NECK] + Y * L["neck"]
    J[body.L_SHOULDER] = J[body.NECK] + X * L["shoulder"] / 2
    J[body.R_SHOULDER] = J[body.NECK] - X * L["shoulder"] / 2
    J[body.L_ELBOW], J[body.R_ELBOW] = J[body.L_SHOULDER] + X * L["l_arm"], J[body.R_SHOULDER] - X * L["r_arm"]
    J[body.L_WRIST], J[body.R_WRIST] = J[body.L_ELBOW] + X * L["l_forearm"], J[body.R_ELBOW] - X * L["r_forearm"]
    return J, L


def test_special_postures(tmp_path):
    """The rest pose (all rotations zero), limbs opposite their rest offset (a half turn)
    and arms along ±Z (a ±90° turn about Y: Euler gimbal lock) all read back."""
    J0, L = _tpose()
    J = np.stack([J0, J0, J0])
    up = np.array([0, 1.0, 0])
    J[1, body.L_KNEE] = J[1, body.L_HIP] + up * L["l_thigh"]  # thigh straight up
    J[1, body.L_HEEL] = J[1, body.L_KNEE] + up * L["l_leg"]
    J[1, body.R_HEEL] = J[1, body.R_KNEE] + up * L["r_leg"]  # shank folded onto the thigh
    fwd = np.array([0, 0, 1.0])
    J[2, body.L_ELBOW] = J[2, body.L_SHOULDER] + fwd * L["l_arm"]
    J[2, body.L_WRIST] = J[2, body.L_ELBOW] + fwd * L["l_forearm"]
    J[2, body.R_ELBOW] = J[2, body.R_SHOULDER] - fwd * L["r_arm"]
    J[2, body.R_WRIST] = J[2, body.R_ELBOW] - fwd * L["r_forearm"]
    p = tmp_path / "special.bvh"
    write_bvh(p, J, fps=30)
    assert _channels6(p) == 1
    b = bvh.read_bvh(p)
    np.testing.assert_allclose(b.frames[0, :3] * bvh.CGSPEED_SCALE, [0, 1, 0], atol=1e-9)
    np.testing.assert_allclose(b.frames[0, 3:], 0.0, atol=1e-9)  # the rest pose: no rotation
    names = b.hierarchy.names
    col = b.hierarchy.first_channel[names.index("LeftArm")]
    assert abs(abs(b.frames[2, col + 1]) - 90.0) < 1e-6  # Y angle ±90°: the gimbal-lock branch
    np.testing.assert_allclose(mocap.load_world(p).joints, J, atol=1e-6, rtol=0)


def test_changing_limb_lengths(tmp_path):
    """Noisy joints (limbs stretch): exact by default via position channels; rigid=True
    keeps the first frame's lengths and every limb direction."""
    rng = np.random.default_rng(5)
    J = _random_postures(1, T=20) + rng.normal(scale=0.01, size=(20, 15, 3))
    # keep pelvis and neck at the midpoints, as the reader defines them
    J[:, body.PELVIS] = 0.5 * (J[:, body.L_HIP] + J[:, body.R_HIP])
    J[:, body.NECK] = 0.5 * (J[:, body.L_SHOULDER] + J[:, body.R_SHOULDER])
    p = tmp_path / "stretch.bvh"
    write_bvh(p, J, fps=100)
    assert _channels6(p) > 1
    np.testing.assert_allclose(mocap.load_world(p).joints, J, atol=1e-6, rtol=0)
    write_bvh(p, J, fps=100, rigid=True)
    assert _channels6(p) == 1
    R = mocap.load_world(p).joints
    Ln = np.linalg.norm(np.asarray(body.limb_vectors(R)), axis=-1)
    L0 = np.linalg.norm(np.asarray(body.limb_vectors(J[:1])), axis=-1)
    np.testing.assert_allclose(Ln, np.broadcast_to(L0, Ln.shape), atol=1e-6)
    np.testing.assert_allclose(np.asarray(body.directions(R)), np.asarray(body.directions(J)), atol=1e-6)
    assert np.abs(R - J).max() > 1e-3  # the stretch is really lost without the channels


def test_other_unit(tmp_path):
    J = _random_postures(2, T=5)
    p = tmp_path / "cm.bvh"
    write_bvh(p, J, fps=24, scale=0.01)
    np.testing.assert_allclose(mocap.load_world(p, scale=0.01).joints, J, atol=1e-6, rtol=0)
    assert mocap.load_world(p, scale=0.01).fps == 24.0
    # the offsets really are centimetres: the left thigh's rest offset
    text = open(p).read()
    assert f"{-LENGTHS[body.LIMB_INDEX['l_thigh']] * 100:.8f}" in text


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((3, 14, 3)), "shape"),
        (np.zeros((0, 15, 3)), "shape"),
    ],
)
def test_bad_shapes(tmp_path, bad, match):
    with pytest.raises(ValueError, match=match):
        write_bvh(tmp_path / "x.bvh", bad, fps=30)


def test_bad_values(tmp_path):
    J = _random_postures(T=4)
    out = tmp_path / "x.bvh"
    K = J.copy()
    K[2, 5, 1] = np.nan
    with pytest.raises(ValueError, match="frame 2"):
        write_bvh(out, K, fps=30)
    for fps in (0, -1.0, float("nan"), True):
        with pytest.raises(ValueError, match="fps"):
            write_bvh(out, J, fps=fps)
    K = J.copy()
    K[3, body.L_WRIST] = K[3, body.L_ELBOW]
    with pytest.raises(ValueError, match="frame 3: limb l_forearm has zero length"):
        write_bvh(out, K, fps=30)
    assert not out.exists()  # nothing written on failure


@pytest.mark.realdata
@pytest.mark.parametrize("tid", ["16_15", "35_01"])
def test_cmu_trial_read_back(data_root, tmp_path, tid):
    m = mocap.load_world(datasets.trial_path(data_root, tid))
    J = m.joints[:120]
    p = tmp_path / f"{tid}.bvh"
    write_bvh(p, J, fps=m.fps)
    b = mocap.load_world(p)
    assert b.fps == m.fps == 120.0
    np.testing.assert_allclose(b.joints, J, atol=1e-6, rtol=0)
    # the spine flexes: its joints' position channels hold their whole translation, which
    # a reader taking them in place of the OFFSET reads to the same joints
    assert len(_position_channels(p)) > 1
    np.testing.assert_allclose(_reference_joints(p), J, atol=1e-6, rtol=0)


# ---------------------------------------------------------------- read as other BVH readers do

CGSPEED_M = 0.0254 / 0.45  # metres per cgspeed unit


def _reference_joints(path):
    """The 15 joints (T,15,3) m of a written file (cmu names, cgspeed unit) by the
    independent reader `bvh_ref`, which takes position channels in place of the OFFSET."""
    return bvh_ref.joints15(path, scale=CGSPEED_M)


def _position_channels(path):
    """{joint: its position channels} of the joints that have any (`bvh_ref.parse`)."""
    b = bvh_ref.parse(path)
    return {
        n: [c for c in ch if c.endswith("position")]
        for n, ch in zip(b["names"], b["channels"])
        if "position" in "".join(ch)
    }


def test_independent_reader_reads_rigid_files(tmp_path):
    """Rigid limbs: the root alone has position channels (all three, first), every other
    joint rotation channels only, the OFFSETs carrying the bones; a reader that takes
    position channels in place of the OFFSET (`bvh_ref`) reads the joints to 1e-6 m, and
    so does the package's reader; float32 joints (what the tracker gives) too, to their
    own rounding."""
    J = _random_postures(4, T=30)
    p = tmp_path / "rigid.bvh"
    write_bvh(p, J, fps=30)
    assert _position_channels(p) == {"Hips": ["xposition", "yposition", "zposition"]}
    assert bvh_ref.parse(p)["channels"][0][:3] == ["xposition", "yposition", "zposition"]
    np.testing.assert_allclose(_reference_joints(p), J, atol=1e-6, rtol=0)
    np.testing.assert_allclose(mocap.load_world(p).joints, J, atol=1e-6, rtol=0)
    # float32 joints by float32 kinematics: lengths vary by their rounding (~1e-6 m at 5 m),
    # which is no stretch, so no position channels either
    u = np.random.default_rng(8).normal(size=(30, body.N_LIMBS, 3)).astype(np.float32)
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    root = np.random.default_rng(9).normal(scale=3.0, size=(30, 3)).astype(np.float32)
    J32 = np.asarray(body.forward(jnp.asarray(u.reshape(30, -1)), jnp.asarray(LENGTHS, jnp.float32), jnp.asarray(root)))
    assert (
        J32.dtype == np.float32 and np.ptp(np.linalg.norm(np.asarray(body.limb_vectors(J32)), axis=-1), 0).max() > 1e-7
    )
    write_bvh(p, J32, fps=30)
    assert list(_position_channels(p)) == ["Hips"]
    np.testing.assert_allclose(_reference_joints(p), J32, atol=1e-5, rtol=0)
    np.testing.assert_allclose(mocap.load_world(p).joints, J32, atol=1e-5, rtol=0)


def test_independent_reader_reads_stretching_limbs(tmp_path):
    """Limbs that change length: their end joints' position channels hold the whole
    translation from the parent (the offset plus the stretch), so the independent reader
    gets every joint to 1e-6 m, as the package's does; a channel holding only the
    change of length would make those bones about 0 m long there."""
    rng = np.random.default_rng(6)
    J = _random_postures(3, T=15) + rng.normal(scale=0.01, size=(15, 15, 3))
    J[:, body.PELVIS] = 0.5 * (J[:, body.L_HIP] + J[:, body.R_HIP])
    J[:, body.NECK] = 0.5 * (J[:, body.L_SHOULDER] + J[:, body.R_SHOULDER])
    p = tmp_path / "stretch.bvh"
    write_bvh(p, J, fps=100)
    assert len(_position_channels(p)) > 1
    np.testing.assert_allclose(_reference_joints(p), J, atol=1e-6, rtol=0)
    np.testing.assert_allclose(mocap.load_world(p).joints, J, atol=1e-6, rtol=0)
    # LeftLeg's position channels are the thigh vector (its length the thigh's), not its change
    b = bvh_ref.parse(p)
    k = b["names"].index("LeftLeg")
    col = sum(len(c) for c in b["channels"][:k])
    thigh = np.linalg.norm(b["frames"][:, col : col + 3], axis=-1) * CGSPEED_M
    np.testing.assert_allclose(thigh, np.linalg.norm(J[:, body.L_KNEE] - J[:, body.L_HIP], axis=-1), atol=1e-6)
