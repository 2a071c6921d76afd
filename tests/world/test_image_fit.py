"""The image fit of a track's joints (`world.image_fit`): its objective against a NumPy
reference written here (loops over frames, joints and limbs), what it holds fixed, and
what it moves: a knee bent across a side camera's line of sight is brought back to the
keypoints, a limb turned along it is left to the track."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax import world
from aspace_jax.core import body, camera
from aspace_jax.datasets import synthetic
from tests.reference import body_ref

# ----------------------------------------------------------------------------- NumPy reference


def np_energy(u, u0, lengths, root, x, w, R, t, f, c, cfg):
    """E of `world.image_fit` with loops: evidence over frames × joints, the track term
    over frames × limbs split along / across the line of sight from the camera's centre
    to the limb's midpoint in the track (u0 placed with the same lengths and root),
    smoothness over second differences."""
    T = u.shape[0]
    un = u / np.linalg.norm(u, axis=-1, keepdims=True)
    J = np.stack([body_ref.forward(un[i].reshape(1, 36), lengths[i], root[i : i + 1])[0] for i in range(T)])
    e = 0.0
    for i in range(T):
        for j in range(15):
            pc = R @ J[i, j] + t
            uv = f * pc[:2] / pc[2] + c
            e += w[i, j] * np.sum((uv - x[i, j]) ** 2) / cfg.obs_std_px**2
    centre = -R.T @ t
    for i in range(T):
        J0 = body_ref.forward(u0[i].reshape(1, 36), lengths[i], root[i : i + 1])[0]
        for limb, (start, end) in enumerate(body_ref.LIMBS):
            a = 0.5 * (J0[start] + J0[end]) - centre
            a = a / np.linalg.norm(a)
            dv = un[i, limb] - u0[i, limb]
            along = dv @ a
            e += (dv @ dv - along**2) / cfg.across_sd**2 + along**2 / cfg.along_sd**2
    for i in range(1, T - 1):
        acc = un[i + 1] - 2 * un[i] + un[i - 1]
        e += np.sum(acc**2) / cfg.accel_sd**2
    return 0.5 * e


def _knee_angle(J, side):
    hip, knee, foot = (body.L_HIP, body.L_KNEE, body.L_HEEL) if side == 0 else (body.R_HIP, body.R_KNEE, body.R_HEEL)
    a, b = J[..., knee, :] - J[..., hip, :], J[..., foot, :] - J[..., knee, :]
    cos = np.sum(a * b, -1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def _rotate_shank(J, axis, deg):
    """J with the left shank (knee -> heel) turned by deg about ``axis`` at the knee."""
    th = np.radians(deg)
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    Rot = np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K
    out = J.copy()
    out[:, body.L_HEEL] = J[:, body.L_KNEE] + (J[:, body.L_HEEL] - J[:, body.L_KNEE]) @ Rot.T
    return out


@pytest.fixture(scope="module")
def scene():
    """A synthetic walker's 12 frames at 30 fps, seen from the side; its keypoints exact."""
    J = np.asarray(synthetic.walker(seed=5, n_subjects=1, n_cycles=1)[0].joints, float)[::4][:12]
    J = J - [0.0, J[:, [body.L_HEEL, body.R_HEEL], 1].min() - 0.05, 0.0]
    cam = camera.lateral(J[:, body.PELVIS], distance=4.0, height=1.0, c=(640.0, 360.0))
    x = np.asarray(camera.project(cam, J))
    return J, cam, x


def test_energy_equals_the_numpy_reference(scene):
    J, cam, x = scene
    rng = np.random.default_rng(0)
    cfg = world.ImageFitConfig(obs_std_px=3.0, across_sd=0.2, along_sd=0.03, accel_sd=0.07)
    T = len(J)
    u0 = np.asarray(body.limb_vectors(J))
    u0 = u0 / np.linalg.norm(u0, axis=-1, keepdims=True)
    u = u0 * rng.uniform(0.5, 2.0, (T, 12, 1)) + rng.normal(0, 0.05, u0.shape)
    lengths = np.linalg.norm(np.asarray(body.limb_vectors(J)), axis=-1) * rng.uniform(0.9, 1.1, (T, 12))
    root = J[:, body.PELVIS] + rng.normal(0, 0.01, (T, 3))
    w = rng.uniform(0, 1, (T, 15))
    xx = x + rng.normal(0, 2.0, x.shape)
    R, t, f, c = (np.asarray(a, float) for a in (cam.R, cam.t, cam.f, cam.c))
    want = np_energy(u, u0, lengths, root, xx, w, R, t, f, c, cfg)
    J0 = np.asarray(body.forward(u0.reshape(T, 36), lengths, root))
    sight = world.image_fit.lines_of_sight(jnp.asarray(J0), cam)
    args = (u, u0, sight, lengths, root, xx, w)
    got = world.image_fit.energy(*(jnp.asarray(a) for a in args), cam, cfg)
    assert float(got) == pytest.approx(want, rel=1e-10)


def test_a_knee_bent_across_the_line_of_sight_comes_back_to_the_keypoints(scene):
    """Side camera: the left shank turned 15° in the sagittal plane (about the camera's
    optical axis, so across the image) is fitted back to within 3° (the track term keeps
    ~1 px of it at σ_px = 2.5); the pelvis and every limb length stay the track's to 1e-9 m."""
    J, cam, x = scene
    axis = np.asarray(cam.R, float)[2]
    start = _rotate_shank(J, axis, 15.0)
    assert np.abs(_knee_angle(start, 0) - _knee_angle(J, 0)).mean() > 10.0  # the perturbation is there
    fitted, s, values = world.fit_joints(
        start, x, np.ones(x.shape[:2]), cam, world.ImageFitConfig(steps=600, root=False)
    )
    assert float(s) == 1.0  # the body is held without root
    fitted = np.asarray(fitted)
    assert np.abs(_knee_angle(fitted, 0) - _knee_angle(J, 0)).mean() < 3.0
    assert values[-1] < 0.1 * values[0]
    np.testing.assert_allclose(fitted[:, body.PELVIS], start[:, body.PELVIS], atol=1e-12)
    lengths = lambda a: np.linalg.norm(np.asarray(body.limb_vectors(a)), axis=-1)  # noqa: E731
    np.testing.assert_allclose(lengths(fitted), lengths(start), atol=1e-9)


def test_a_limb_turned_along_the_line_of_sight_stays_the_track_s(scene):
    """The same 15° about the camera's horizontal image axis tilts the (near vertical)
    shank towards the camera, which the keypoints see only as a few per cent of
    foreshortening: the fit keeps most of the track's angle (the along-sight term,
    σ_a = 0.02, against σ_u = 0.1 across)."""
    J, cam, x = scene
    axis = np.asarray(cam.R, float)[0]
    start = _rotate_shank(J, axis, 15.0)
    cfg = world.ImageFitConfig(steps=600, root=False)
    fitted = np.asarray(world.fit_joints(start, x, np.ones(x.shape[:2]), cam, cfg)[0])
    limb = [i for i, (_, s, e) in enumerate(body.LIMBS) if (s, e) == (body.L_KNEE, body.L_HEEL)][0]

    def moved(a):  # the left shank's angle to the true one, per frame (degrees)
        va, vj = np.asarray(body.limb_vectors(a))[:, limb], np.asarray(body.limb_vectors(J))[:, limb]
        cos = np.sum(va * vj, -1) / np.linalg.norm(va, axis=-1) / np.linalg.norm(vj, axis=-1)
        return np.degrees(np.arccos(np.clip(cos, -1, 1)))

    assert moved(start).mean() > 14.0
    assert moved(fitted).mean() > 0.6 * moved(start).mean()


def test_missing_keypoints_and_no_steps(scene):
    """Frames with no keypoint (NaN, weight 0) stay finite and near the track; steps = 0
    returns the track itself; bad settings and shapes are refused by name.  (The tests
    share one number of steps, so each setting compiles once.)"""
    J, cam, x = scene
    xm = x.copy()
    xm[3:6] = np.nan
    w = np.ones(x.shape[:2])
    w[3:6] = 0.0
    fitted = np.asarray(world.fit_joints(J, xm, w, cam, world.ImageFitConfig(steps=600, root=False))[0])
    assert np.isfinite(fitted).all()
    assert np.isfinite(np.asarray(world.fit_joints(J, xm, w, cam, world.ImageFitConfig(steps=600))[0])).all()
    assert np.abs(fitted - J).max() < 0.01  # the track fits the keypoints it has: nothing to move
    res = world.WorldResult(
        joints=J, root=J[:, 0], heading=np.zeros(len(J)), estimate=np.zeros((len(J), 5)), log_lik=np.zeros(len(J)),
        ess=np.zeros(len(J)), rate=np.ones(len(J)), scale=1.0, lengths=np.ones(12), fps=30.0, search=None, d=3,
    )  # fmt: skip
    assert world.image_fit.fit(res, xm, w, cam, world.ImageFitConfig(steps=0)) is res
    moved = world.image_fit.fit(res, x, w, cam, world.ImageFitConfig(steps=600, root=False))
    assert moved.joints.shape == J.shape and moved.root is res.root
    with pytest.raises(ValueError, match="ImageFitConfig.along_sd"):
        world.image_fit.fit(res, x, w, cam, world.ImageFitConfig(along_sd=0.0))
    with pytest.raises(ValueError, match="ImageFitConfig.steps"):
        world.image_fit.fit(res, x, w, cam, world.ImageFitConfig(steps=-1))
    with pytest.raises(ValueError, match="ImageFitConfig.lengths_sd: expected a number >= 0"):
        world.image_fit.fit(res, x, w, cam, world.ImageFitConfig(lengths_sd=-0.1))
    with pytest.raises(ValueError, match="points2d, weight: expected shapes"):
        world.image_fit.fit(res, x[:-1], w[:-1], cam)


def test_fit_joints_is_traceable(scene):
    """Inside another jit, under vmap over two keypoint sets, it equals the calls one by
    one (to a micrometre: the batched program may round differently, and 600 steps carry
    it)."""
    J, cam, x = scene
    cfg = world.ImageFitConfig(steps=600, root=False)
    w = np.ones(x.shape[:2])
    x2 = np.stack([x, x + 3.0])
    many = jax.jit(jax.vmap(lambda xx: world.fit_joints(J, xx, w, cam, cfg)[0]))(x2)
    for i in range(2):
        np.testing.assert_allclose(
            np.asarray(many[i]), np.asarray(world.fit_joints(J, x2[i], w, cam, cfg)[0]), rtol=0, atol=1e-6
        )


# ----------------------------------------------------------------------------- root and scale


def np_root_energy(r, log_s, J, h, cfg, rho=()):
    """The terms ``root`` adds, with loops: the lower heel about h·s, second differences
    of the pelvis's move, its size, log s and the log length ratios rho."""
    e = 0.0
    for t in range(len(J)):
        e += (min(J[t, body.L_HEEL, 1], J[t, body.R_HEEL, 1]) - h * np.exp(log_s)) ** 2 / cfg.floor_sd**2
        e += r[t] @ r[t] / cfg.root_sd**2
    for t in range(1, len(J) - 1):
        a = r[t + 1] - 2 * r[t] + r[t - 1]
        e += a @ a / cfg.root_accel_sd**2
    for v in rho:
        e += v**2 / cfg.lengths_sd**2
    return 0.5 * (e + log_s**2 / cfg.scale_sd**2)


def test_root_terms_equal_the_numpy_reference(scene):
    J, _, _ = scene
    rng = np.random.default_rng(1)
    cfg = world.ImageFitConfig(root=True, floor_sd=0.03, root_sd=0.4, root_accel_sd=0.02, scale_sd=0.07)
    r = rng.normal(0, 0.05, (len(J), 3))
    want = np_root_energy(r, 0.03, J, 0.07, cfg)
    got = world.image_fit.root_energy(jnp.asarray(r), jnp.asarray(0.03), jnp.asarray(J), 0.07, cfg)
    assert float(got) == pytest.approx(want, rel=1e-12)
    rho = rng.normal(0, 0.05, world.image_fit.N_RATIOS)
    cfg = cfg._replace(lengths_sd=0.06)
    got = world.image_fit.root_energy(jnp.asarray(r), jnp.asarray(0.03), jnp.asarray(J), 0.07, cfg, jnp.asarray(rho))
    assert float(got) == pytest.approx(np_root_energy(r, 0.03, J, 0.07, cfg, rho), rel=1e-12)


def test_root_fit_undoes_the_trade_of_scale_and_depth(scene):
    """A track whose body is 4 % small and 4 % nearer the camera (the truth scaled about
    the camera's centre) projects exactly where the truth does; only the floor tells them
    apart, its heels 4 cm too high.  With ``root`` the fit finds the body's size: the
    scale to 1 % with the proportions held; with them, every limb along the body to
    1.5 % (the hip's and shoulders' widths, held, follow the scale alone) and brings the pelvis from ~16 cm
    off to within 4 cm; without it the pelvis stays put."""
    J, cam, x = scene
    centre = -np.asarray(cam.t) @ np.asarray(cam.R)
    track = centre + 0.96 * (J - centre)
    np.testing.assert_allclose(np.asarray(camera.project(cam, track)), x, atol=1e-9)
    h = 0.96 * float(np.median(J[:, [body.L_HEEL, body.R_HEEL], 1].min(1)))  # the track's body's stance height
    w = np.ones(x.shape[:2])
    cfg = world.ImageFitConfig(steps=600, root=True)
    off = lambda a: 1000 * np.linalg.norm(a[:, body.PELVIS] - J[:, body.PELVIS], axis=-1).mean()  # noqa: E731
    assert off(track) > 150.0
    scale_only, s_held, _ = world.fit_joints(track, x, w, cam, cfg._replace(lengths_sd=0.0), h)
    assert float(s_held) == pytest.approx(1 / 0.96, rel=0.01) and off(np.asarray(scale_only)) < 40.0
    fitted, s, _ = world.fit_joints(track, x, w, cam, cfg, h)
    fitted = np.asarray(fitted)
    ratio = _lengths(fitted) / _lengths(J)
    np.testing.assert_allclose(ratio[ALONG], 1.0, atol=0.015)
    np.testing.assert_allclose(ratio[WIDTHS], 0.96 * float(s), rtol=1e-9)  # held: the scale alone
    assert off(fitted) < 40.0
    held = np.asarray(world.fit_joints(track, x, w, cam, cfg._replace(root=False), h)[0])
    np.testing.assert_allclose(held[:, body.PELVIS], track[:, body.PELVIS], atol=1e-12)
    # fit() carries the scale into the result: root, lengths and scale are the fit's
    res = world.WorldResult(
        joints=track, root=track[:, 0], heading=np.zeros(len(J)), estimate=np.zeros((len(J), 5)),
        log_lik=np.zeros(len(J)), ess=np.zeros(len(J)), rate=np.ones(len(J)), scale=0.96, lengths=np.ones(12),
        fps=30.0, search=None, d=3,
    )  # fmt: skip
    out = world.image_fit.fit(res, x, w, cam, cfg, world.WorldParams(foot_height=h / 0.96))
    # fit() pads the 12 frames to 16 (`padded_length`); exact keypoints leave the
    # optimum a flat valley, where the sums' other rounding moves the joints by < 1 mm
    n = world.image_fit.padded_length(len(J)) - len(J)
    fitted, s, _ = world.fit_joints(_padded(track, n), _padded(x, n, np.nan), _padded(w, n, 0.0), cam, cfg, h, len(J))
    fitted = np.asarray(fitted)[: len(J)]
    np.testing.assert_allclose(out.joints, fitted, atol=1e-9)
    np.testing.assert_allclose(out.root, fitted[:, body.PELVIS])
    assert out.scale == pytest.approx(0.96 * float(s)) and out.lengths == pytest.approx(
        _lengths(fitted) / _lengths(track)
    )


def _padded(a, n, fill=None):
    """a (T,...) with n frames after it: its last frame repeated, or ``fill``."""
    tail = np.repeat(a[-1:], n, axis=0) if fill is None else np.full((n,) + a.shape[1:], fill)
    return np.concatenate([a, tail])


def test_padding_frames_add_nothing_to_the_energy(scene):
    """Frames after ``frames`` (padding, here 4 of random content with keypoints and
    weights) leave E and the root's terms as those of the unpadded sequence, which the
    NumPy references above check; counted, they change both."""
    J, cam, x = scene
    rng = np.random.default_rng(2)
    cfg = world.ImageFitConfig(root=True, floor_sd=0.03, root_sd=0.4, root_accel_sd=0.02, scale_sd=0.07)
    T, n = len(J), 4
    u0 = np.asarray(body.limb_vectors(J))
    u0 = u0 / np.linalg.norm(u0, axis=-1, keepdims=True)
    u = u0 + rng.normal(0, 0.05, u0.shape)
    lengths = np.linalg.norm(np.asarray(body.limb_vectors(J)), axis=-1)
    root, r = J[:, body.PELVIS], rng.normal(0, 0.05, (T, 3))
    w = rng.uniform(0, 1, (T, 15))
    sight = np.asarray(world.image_fit.lines_of_sight(jnp.asarray(J), cam))
    args = (u, u0, sight, lengths, root, x, w)
    padded = [np.concatenate([a, a[-1:] + rng.normal(0, 0.1, (n,) + a.shape[1:])]) for a in args]
    e = lambda a, frames=None: float(world.image_fit.energy(*map(jnp.asarray, a), cam, cfg, frames))  # noqa: E731
    assert e(padded, T) == pytest.approx(e(args), rel=1e-12)
    assert abs(e(padded) - e(args)) > 1.0
    rp, Jp = (np.concatenate([a, a[-1:] + rng.normal(0, 0.1, (n,) + a.shape[1:])]) for a in (r, J))
    re = lambda r_, J_, frames=None: float(  # noqa: E731
        world.image_fit.root_energy(jnp.asarray(r_), jnp.asarray(0.03), jnp.asarray(J_), 0.07, cfg, None, frames)
    )
    assert re(rp, Jp, T) == pytest.approx(np_root_energy(r, 0.03, J, 0.07, cfg), rel=1e-12)
    assert abs(re(rp, Jp) - re(r, J)) > 1.0


def test_a_padded_fit_equals_the_unpadded_one_and_a_bucket_compiles_once(scene):
    """`fit_joints` of the sequence padded (its last frame repeated, no keypoints) with
    ``frames`` = T moves the first T frames as the unpadded fit does (float64, to 1e-9 m);
    `fit` pads every length of a bucket
    (`padded_length`: 12 and 16 frames to 16) to one compiled program."""
    J, cam, x = scene
    T, n = len(J), 4
    rng = np.random.default_rng(3)
    xn = x + rng.normal(0, 2.0, x.shape)
    w = np.ones(x.shape[:2])
    h = float(np.median(J[:, [body.L_HEEL, body.R_HEEL], 1].min(1)))
    cfg = world.ImageFitConfig(steps=150, root=True)
    start = _rotate_shank(J, np.asarray(cam.R, float)[2], 10.0)
    plain, s, _ = world.fit_joints(start, xn, w, cam, cfg, h)
    padded, s_pad, _ = world.fit_joints(_padded(start, n), _padded(xn, n, np.nan), _padded(w, n, 0.0), cam, cfg, h, T)
    assert np.abs(np.asarray(plain) - start).max() > 0.005  # the fit moved the joints
    np.testing.assert_allclose(np.asarray(padded)[:T], np.asarray(plain), rtol=0, atol=1e-9)
    assert float(s_pad) == pytest.approx(float(s), rel=1e-12)

    assert [world.image_fit.padded_length(t) for t in (1, 12, 16, 17, 64, 65, 129, 1000)] == [
        16, 16, 16, 32, 64, 80, 160, 1024,
    ]  # fmt: skip
    with pytest.raises(ValueError, match="padded_length: expected at least 1 frame"):
        world.image_fit.padded_length(0)

    def result(joints):
        k = len(joints)
        return world.WorldResult(
            joints=joints, root=joints[:, 0], heading=np.zeros(k), estimate=np.zeros((k, 5)), log_lik=np.zeros(k),
            ess=np.zeros(k), rate=np.ones(k), scale=1.0, lengths=np.ones(12), fps=30.0, search=None, d=3,
        )  # fmt: skip

    longer = np.concatenate([J, J[-4:] + [0.1, 0.0, 0.0]])  # 16 frames
    xl = np.asarray(camera.project(cam, longer))
    world.image_fit.fit(result(J), x, w, cam, cfg)
    compiled = world.image_fit._compiled_fit()._cache_size()
    out = world.image_fit.fit(result(longer), xl, np.ones(xl.shape[:2]), cam, cfg)
    assert world.image_fit._compiled_fit()._cache_size() == compiled and out.joints.shape == longer.shape


def test_the_fit_compiles_plainly_where_xla_lacks_its_options(scene, monkeypatch):
    """`fit` compiles with `image_fit.COMPILER_OPTIONS`; an XLA that does not know them
    (here a made-up option) gets the plain jit instead of an error."""
    J, cam, x = scene
    monkeypatch.setattr(world.image_fit, "COMPILER_OPTIONS", {"xla_no_such_option_here": True})
    world.image_fit._compiled_fit.cache_clear()
    try:
        with pytest.raises(Exception, match="xla_no_such_option_here"):
            jax.jit(lambda v: v + 1.0, compiler_options=world.image_fit.COMPILER_OPTIONS).lower(1.0).compile()
        res = world.WorldResult(
            joints=J, root=J[:, 0], heading=np.zeros(len(J)), estimate=np.zeros((len(J), 5)), log_lik=np.zeros(len(J)),
            ess=np.zeros(len(J)), rate=np.ones(len(J)), scale=1.0, lengths=np.ones(12), fps=30.0, search=None, d=3,
        )  # fmt: skip
        out = world.image_fit.fit(res, x, np.ones(x.shape[:2]), cam, world.ImageFitConfig(steps=5))
        assert out.joints.shape == J.shape and np.all(np.isfinite(out.joints))
    finally:
        world.image_fit._compiled_fit.cache_clear()


#: limbs along the body, whose ratios the fit moves, and the two widths it holds
WIDTHS = np.array([body.LIMB_INDEX["hip"], body.LIMB_INDEX["shoulder"]])
ALONG = np.setdiff1d(np.arange(12), WIDTHS)


def _lengths(J):
    """(12,) limb lengths of joints (T,15,3) at frame 0."""
    return np.linalg.norm(np.asarray(body.limb_vectors(J))[0], axis=-1)


def test_root_fit_finds_limbs_longer_than_the_track_s(scene):
    """The truth's shanks and forearms 10 % longer than the track's (the same directions
    and pelvis): with the proportions free the fitted ones come within 3 % of the truth,
    the other limbs along the body within 2 %; held (lengths_sd = 0), the scale alone cannot
    lengthen two pairs of limbs and leave the rest, and they stay over 4 % short."""
    J, cam, x = scene
    long = np.array([body.LIMB_INDEX[n] for n in ("l_leg", "r_leg", "l_forearm", "r_forearm")])
    k = np.ones(12)
    k[long] = 1 / 1.1
    u = np.asarray(body.limb_vectors(J))
    L = np.linalg.norm(u, axis=-1)
    track = np.asarray(body.forward((u / L[..., None]).reshape(len(J), 36), L * k, J[:, body.PELVIS]))
    h = float(np.median(J[:, [body.L_HEEL, body.R_HEEL], 1].min(1)))  # the stance height, as WorldParams gives it
    w = np.ones(x.shape[:2])
    cfg = world.ImageFitConfig(steps=600, root=True)
    rest = np.setdiff1d(ALONG, long)
    fitted = _lengths(np.asarray(world.fit_joints(track, x, w, cam, cfg, h)[0])) / _lengths(J)
    np.testing.assert_allclose(fitted[long], 1.0, atol=0.03)
    np.testing.assert_allclose(fitted[rest], 1.0, atol=0.02)
    held = _lengths(np.asarray(world.fit_joints(track, x, w, cam, cfg._replace(lengths_sd=0.0), h)[0])) / _lengths(J)
    assert np.all(held[long] < 0.96), held


def test_legs_swapped_by_the_detector_are_relabelled_with_leg_swap(scene):
    """Keypoints whose legs' labels are exchanged in three frames (as detectors do when
    the legs cross): taken as labelled, the fit drags the legs towards each other's
    places; with ``leg_swap`` those frames are relabelled as the track fits them, and
    the fit is the fit of the clean keypoints."""
    J, cam, x = scene
    swap = list(world.keypoint_likelihood.LEG_SWAP)
    assert sorted(swap) == list(range(15)) and swap[body.L_KNEE] == body.R_KNEE and swap[body.HEAD] == body.HEAD
    xs = x.copy()
    xs[3:6] = x[3:6][:, swap]
    w = np.ones(x.shape[:2])
    cfg = world.ImageFitConfig(steps=600, root=False)
    move = lambda a: 1000 * np.abs(np.asarray(a) - J)[3:6].max()  # noqa: E731
    assert move(world.fit_joints(J, xs, w, cam, cfg)[0]) > 20.0
    clean = np.asarray(world.fit_joints(J, x, w, cam, cfg)[0])
    assert move(clean) < 5.0  # the smoothness term alone
    np.testing.assert_allclose(
        np.asarray(world.fit_joints(J, xs, w, cam, cfg._replace(leg_swap=True))[0]), clean, atol=1e-9
    )
    relabelled = np.asarray(world.image_fit.track_labelling(jnp.asarray(J), jnp.asarray(xs), jnp.asarray(w), cam)[0])
    np.testing.assert_allclose(relabelled, x, atol=1e-9)
