"""Tracking from keypoints without ground truth (aspace_jax.world), the frame-rate
resampling of a model (frame_rate.resample_rate) and the body fields of model files.

NumPy references are written here from the definitions, independently of the code."""

import json
import logging

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax import world
from aspace_jax.cli import main
from aspace_jax.core import body, camera
from aspace_jax.datasets import synthetic
from aspace_jax.io import keypoints
from aspace_jax.prior import frame_rate, from_motions, model_file
from aspace_jax.tracker import TrackerConfig, TrackerParams
from aspace_jax.world import search as search_mod
from tests.reference import bvh_ref


def yaw_ref(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def test_heading_matrix_turns_forward_to_the_heading():
    for th in (0.0, 0.7, -2.0, np.pi):
        R = np.asarray(world.heading_matrix(jnp.asarray(th)))
        np.testing.assert_allclose(R, yaw_ref(th), atol=1e-12)
        # forward x′ -> (cos θ, 0, −sin θ); a rotation
        np.testing.assert_allclose(R @ [1, 0, 0], [np.cos(th), 0, -np.sin(th)], atol=1e-12)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_world_joints_put_the_lower_heel_on_the_floor():
    rng = np.random.default_rng(0)
    rel = rng.normal(size=(4, 15, 3))
    rel[:, body.PELVIS] = 0.0
    ground = rng.normal(size=(4, 2))
    theta = rng.uniform(-3, 3, size=4)
    foot = 0.08
    J = np.asarray(world.world_joints(jnp.asarray(rel), jnp.asarray(ground), jnp.asarray(theta), foot))
    for i in range(4):
        w = rel[i] @ yaw_ref(theta[i]).T
        root_y = foot - min(w[body.L_HEEL, 1], w[body.R_HEEL, 1])
        ref = w + np.array([ground[i, 0], root_y, ground[i, 1]])
        np.testing.assert_allclose(J[i], ref, atol=1e-12)
        assert min(J[i, body.L_HEEL, 1], J[i, body.R_HEEL, 1]) == pytest.approx(foot)


def test_weighted_log_lik_matches_the_definition():
    rng = np.random.default_rng(1)
    cam = camera.look_at([0.0, 1.2, 6.0], [0.0, 0.9, 0.0])
    J = rng.normal(scale=0.3, size=(3, 15, 3)) + [0, 0.9, 0]
    pts = np.asarray(camera.project(cam, J[0])) + rng.normal(scale=4, size=(15, 2))
    w = rng.uniform(0, 1, size=15)
    w[[2, 5]] = 0.0
    pts[5] = np.nan
    obs = world.WorldObservation(jnp.asarray(pts), jnp.asarray(w))
    gamma = 80.0
    got = np.asarray(world.weighted_log_lik(jnp.asarray(J), obs, cam, gamma))
    mean = np.asarray(world.weighted_log_lik(jnp.asarray(J), obs, cam, gamma, "mean"))
    R, t, f, c = (np.asarray(a) for a in (cam.R, cam.t, cam.f, cam.c))
    for n in range(3):
        Xc = J[n] @ R.T + t
        uv = f * Xc[:, :2] / Xc[:, 2:3] + c
        ok = w > 0
        d = np.linalg.norm(uv[ok] - pts[ok], axis=1)
        ref = -gamma * (Xc[body.PELVIS, 2] / f) * np.sum(w[ok] * d)  # summed over the points
        assert got[n] == pytest.approx(ref, rel=1e-10)
        assert mean[n] == pytest.approx(ref / np.sum(w[ok]), rel=1e-10)
    empty = world.WorldObservation(jnp.asarray(pts), jnp.zeros(15))
    assert np.all(np.asarray(world.weighted_log_lik(jnp.asarray(J), empty, cam, gamma)) == 0.0)


def test_leg_swap_likelihood_is_the_mixture_over_the_detectors_labels():
    """With leg_swap p: log((1 − p) L(keypoints) + p L(keypoints with the legs' hips,
    knees and heels exchanged)), from the definition; p = 0 is eq. 5.10 to the bit; at
    p = 1/2 the labels do not matter; a bad p is refused."""
    rng = np.random.default_rng(2)
    cam = camera.look_at([0.0, 1.2, 6.0], [0.0, 0.9, 0.0])
    J = rng.normal(scale=0.3, size=(4, 15, 3)) + [0, 0.9, 0]
    pts = np.asarray(camera.project(cam, J[0])) + rng.normal(scale=4, size=(15, 2))
    w = rng.uniform(0.2, 1, size=15)
    obs = world.WorldObservation(jnp.asarray(pts), jnp.asarray(w))
    names = list(body.JOINTS)
    twin = [names.index(body.twin(n)) if n[2:] in ("hip", "knee", "heel") else i for i, n in enumerate(names)]
    assert twin != list(range(15)) and sorted(twin) == list(range(15))
    swapped = world.WorldObservation(jnp.asarray(pts[twin]), jnp.asarray(w[twin]))
    gamma, p = 80.0, 0.2
    for red in ("sum", "mean"):
        plain = np.asarray(world.weighted_log_lik(jnp.asarray(J), obs, cam, gamma, red))
        other = np.asarray(world.weighted_log_lik(jnp.asarray(J), swapped, cam, gamma, red))
        got = np.asarray(world.weighted_log_lik(jnp.asarray(J), obs, cam, gamma, red, leg_swap=p))
        ref = np.log((1 - p) * np.exp(plain) + p * np.exp(other))
        np.testing.assert_allclose(got, ref, rtol=1e-10)
        same = np.asarray(world.weighted_log_lik(jnp.asarray(J), obs, cam, gamma, red, leg_swap=0.0))
        assert np.array_equal(same, plain)
        half = [
            np.asarray(world.weighted_log_lik(jnp.asarray(J), o, cam, gamma, red, leg_swap=0.5)) for o in (obs, swapped)
        ]
        np.testing.assert_allclose(half[0], half[1], rtol=1e-12)
    for bad in (-0.1, 1.0):
        with pytest.raises(ValueError, match="leg_swap"):
            world.weighted_log_lik(jnp.asarray(J), obs, cam, gamma, "mean", leg_swap=bad)


@pytest.fixture(scope="module")
def walk_model():
    """A walking model of synthetic subjects 0, 2, 4 at 120 fps, and a held-out trial of
    subject 1 in a world frame (floor y = 0, its heel joint 0.08 m above it in stance)."""
    motions = synthetic.walker(seed=3, n_subjects=5, n_cycles=4)
    model, _ = from_motions.learn_from_motions(motions[0::2], b=5, d=10)
    J = np.asarray(motions[1].joints, float)
    J = J - [0.0, J[:, [body.L_HEEL, body.R_HEEL], 1].min() - 0.08, 0.0]
    return model, J


def test_model_records_body_and_rate(walk_model, tmp_path):
    model, _ = walk_model
    assert float(model.fps) == 120.0
    motions = synthetic.walker(seed=3, n_subjects=5, n_cycles=4)[0::2]
    cyc = [
        np.asarray(action_model_cycles)
        for m in motions
        for action_model_cycles in __import__(
            "aspace_jax.io.mocap", fromlist=["cycle_performances"]
        ).cycle_performances(m)[0]
    ]
    ref = np.mean([np.linalg.norm(c[:, body.LIMB_END] - c[:, body.LIMB_START], axis=-1).mean(0) for c in cyc], 0)
    np.testing.assert_allclose(np.asarray(model.lengths), ref, rtol=1e-9)
    path = tmp_path / "m.npz"
    model_file.save(model, path)
    back = model_file.load(path)
    np.testing.assert_allclose(np.asarray(back.lengths), np.asarray(model.lengths))
    assert float(back.fps) == 120.0
    # a file without the body fields (older) loads with None; a bad one is named
    z = dict(np.load(path))
    old = tmp_path / "old.npz"
    np.savez(old, **{k: v for k, v in z.items() if k not in ("lengths", "fps")})
    assert model_file.load(old).lengths is None
    bad = tmp_path / "bad.npz"
    np.savez(bad, **{**z, "lengths": -z["lengths"]})
    with pytest.raises(ValueError, match=r"bad\.npz.*'lengths'"):
        model_file.load(bad)


def test_resample_rate_against_reference(walk_model):
    model, _ = walk_model
    m = frame_rate.resample_rate(model, 30.0)
    F = model.F
    Fn = int(round(F * 30 / 120))
    assert m.F == Fn and int(m.d) == max(3, round(10 * 30 / 120)) and float(m.fps) == 30.0
    mean = np.asarray(model.mean)
    for j in (0, 1, Fn // 2, Fn - 1):
        t = j * F / Fn
        i0, w = int(np.floor(t)), t - np.floor(t)
        ref = (1 - w) * mean[i0 % F] + w * mean[(i0 + 1) % F]
        np.testing.assert_allclose(np.asarray(m.mean[j]), ref, atol=1e-12)
        covr = 4.0 * ((1 - w) * np.asarray(model.noise_cov[i0 % F]) + w * np.asarray(model.noise_cov[(i0 + 1) % F]))
        np.testing.assert_allclose(np.asarray(m.noise_cov[j]), covr, atol=1e-12)
        L = np.asarray(m.noise_chol[j])
        np.testing.assert_allclose(L @ L.T, covr, atol=1e-10)
    # v_t on the new mean: the unit mean of the unit steps over the last d frames
    steps = np.diff(np.concatenate([np.asarray(m.mean)[-1:], np.asarray(m.mean)]), axis=0)
    steps /= np.linalg.norm(steps, axis=1, keepdims=True)
    d = int(m.d)
    v = np.mean([steps[(5 - k) % Fn] for k in range(d)], axis=0)
    np.testing.assert_allclose(np.asarray(m.direction[5]), v / np.linalg.norm(v), atol=1e-9)
    assert frame_rate.resample_rate(model, 120.0) is model
    with pytest.raises(ValueError, match="frame rate is unknown"):
        frame_rate.resample_rate(model._replace(fps=None), 30.0)


def _scene(J):
    """A lateral camera 6 m from the middle of the path, 1.3 m high; keypoints at 30 fps
    with 2 px noise and 10 % dropped."""
    root = J[:, body.PELVIS]
    centre = root.mean(0)
    fwd = root[-1] - root[0]
    fwd[1] = 0
    fwd /= np.linalg.norm(fwd)
    side = np.cross(fwd, [0, 1, 0])
    cam = camera.look_at(centre * [1, 0, 1] + [0, 1.3, 0] + 6.0 * side, centre, c=(640.0, 360.0))
    kp, truth = keypoints.project_sequence(jax.random.key(0), J, cam, 120.0, 30.0, noise_px=2.0, drop=0.1)
    return cam, kp, truth


def _truth_heading(J):
    z = J[:, body.R_HIP] - J[:, body.L_HIP]
    z[:, 1] = 0
    x = np.cross([0, 1, 0], z / np.linalg.norm(z, axis=1, keepdims=True))
    return np.arctan2(-x[:, 2], x[:, 0])


#: particles of the PFT the tracking tests below share (and give the CLI)
N_WORLD = 200


def _world_config(d, rates=(1.0,)):
    """The PFT of the tracking tests: `track`'s (and the CLI's) likelihood, the mean over
    the keypoints (`world.REDUCTION`), N = `N_WORLD`, at the playback ``rates``."""
    return TrackerConfig.defaults("pft", n_particles=N_WORLD, d=d, reduction=world.REDUCTION, rates=rates)


@pytest.fixture(scope="module")
def fast_walker(walk_model):
    """The held-out walker replayed 1.25x faster (linear between its frames) and its
    scene; chunk: the frames its filter runs over (after the search's d, plus the lag's
    readout), which `track` takes in one chunk.  Every world track in this module runs
    its filter in chunks of that length, so the PFT at one rate and at three compiles
    once each for the held-out walker, the faster one and the CLI alike."""
    model, J = walk_model
    t = np.arange(0.0, len(J) - 1, 1.25)
    i0 = np.floor(t).astype(int)
    w = (t - i0)[:, None, None]
    fast = (1 - w) * J[i0] + w * J[i0 + 1]
    cam, kp, truth = _scene(fast)
    d = int(frame_rate.resample_rate(model, 30.0).d)
    chunk = len(truth) - d + world.lag_frames(world.WorldParams(), 30.0) - 1
    return {"cam": cam, "kp": kp, "truth": truth, "d": d, "chunk": chunk}


def test_tracks_a_held_out_walker_with_nothing_but_the_camera(walk_model, fast_walker):
    """`track`'s own likelihood (the mean over the keypoints), N = 200, the filter in
    chunks (the last one padded), the limb proportions estimated (the default).
    Measured over keys 0-2: 27-29 mm relative joint error, 160-269 mm pelvis error,
    2.1-3.2° heading error, scale 0.046 off, the pelvis error 6-10 % of the frozen
    root's (with the model's proportions: 28-31 mm, 207-215 mm, 2.1-2.4°, 8 %)."""
    model, J = walk_model
    cam, kp, truth = _scene(J)
    cfg = _world_config(fast_walker["d"])
    res = world.track(
        jax.random.key(0),
        model,
        kp.points,
        kp.confidence,
        cam,
        30.0,
        cfg,
        TrackerParams.defaults(),
        chunk_frames=fast_walker["chunk"],
    )
    assert res.joints.shape == truth.shape and np.all(np.isfinite(res.joints))
    # one range for the heading, the search's frames (its grid is [0, 2π)) and the filter's
    h0 = float(res.search.heading)
    np.testing.assert_allclose(res.heading[: fast_walker["d"]], np.arctan2(np.sin(h0), np.cos(h0)), atol=1e-12)
    assert np.all(np.abs(res.heading) <= np.pi)
    rel = lambda X: X - X[:, body.PELVIS : body.PELVIS + 1]  # noqa: E731
    mpjpe = 1000 * np.linalg.norm(rel(res.joints) - rel(truth), axis=-1).mean()
    pelvis = 1000 * np.linalg.norm(res.root - truth[:, body.PELVIS], axis=-1).mean()
    head_err = np.degrees(np.abs(np.angle(np.exp(1j * (res.heading - _truth_heading(truth))))))
    scale_true = float(world.body_height(body.limb_lengths(truth)) / world.body_height(model.lengths))
    assert mpjpe < 45.0, mpjpe
    # the synthetic walker's lowest heel moves up and down by ~0.1 m (it is not grounded
    # as a real walker is), which the floor contact cannot follow: real walks do far
    # better (the keypoints experiment), this bounds a broken depth or scale
    assert pelvis < 300.0, pelvis
    assert head_err.mean() < 10.0, head_err.mean()
    assert abs(res.scale - scale_true) < 0.08
    # the particles' spread of the root: none on the search's frames, then finite and
    # (a single camera) wider along its line of sight than across it on most frames
    d = fast_walker["d"]
    assert res.root_std.shape == (len(truth), 2) and np.isnan(res.root_std[:d]).all()
    assert np.isfinite(res.root_std[d:]).all() and (res.root_std[d:] > 0).all() and res.root_std[d:].max() < 0.5
    assert np.mean(res.root_std[d:, 0] > res.root_std[d:, 1]) > 0.5, res.root_std[d:].mean(0)
    # the same walker with the root held at the first frame's search is far worse: the
    # global pose is tracked, not fixed
    frozen = (
        1000 * np.linalg.norm(np.broadcast_to(res.root[:1], res.root.shape) - truth[:, body.PELVIS], axis=-1).mean()
    )
    assert pelvis < 0.3 * frozen


def test_initial_search_finds_heading_and_phase(walk_model):
    model, J = walk_model
    cam, kp, truth = _scene(J)
    m30 = frame_rate.resample_rate(model, 30.0)
    obs = world.WorldObservation(jnp.asarray(kp.points), jnp.asarray(kp.confidence))
    s = world.initial_search(m30, obs, cam, m30.lengths, 80.0, world.WorldParams(), 30.0)
    err = np.degrees(np.abs(np.angle(np.exp(1j * (float(s.heading) - _truth_heading(truth)[0])))))
    assert err < 15.0
    pel = np.linalg.norm(np.asarray(s.ground[0]) - truth[0, body.PELVIS, [0, 2]])
    assert pel < 0.25
    speed = np.linalg.norm(np.diff(truth[:, body.PELVIS, [0, 2]], axis=0), axis=1).mean() * 30
    assert abs(float(s.speed) - speed) < 0.5
    # stage 3 refines stage 2's scale (grid 2.5 % apart) on a grid 0.5 % apart within one
    # step of it, and the score it keeps is no lower
    s2 = world.initial_search(m30, obs, cam, m30.lengths, 80.0, world.WorldParams(), 30.0, n_refine=0)
    assert float(s2.scale) == pytest.approx(0.85 + 0.025 * round((float(s2.scale) - 0.85) / 0.025), abs=1e-12)
    steps = (float(s.scale) - float(s2.scale)) / 0.005
    assert abs(steps) <= 5 + 1e-9 and steps == pytest.approx(round(steps), abs=1e-9)
    assert float(s.score) >= float(s2.score) and int(s.phase) == int(s2.phase)


def test_root_spread_is_the_covariance_along_and_across_the_line_of_sight():
    from aspace_jax.world.pipeline import root_spread

    C = np.array([[[0.04, 0.0], [0.0, 0.09]], [[0.01, 0.0], [0.0, 0.01]]])
    # looking along −z: the depth is z, across is x
    along_z = camera.look_at(np.array([0.0, 1.0, 6.0]), np.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(root_spread(C, along_z), [[0.3, 0.2], [0.1, 0.1]], atol=1e-12)
    # looking along +x (and pitched down, which changes nothing on the floor): depth is x
    along_x = camera.look_at(np.array([-6.0, 2.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(root_spread(C, along_x), [[0.2, 0.3], [0.1, 0.1]], atol=1e-9)
    # a rotated covariance: variance along the line u is uᵀ C u
    th = 0.4
    u = np.array([np.cos(th), np.sin(th)])
    Q = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    Cr = Q @ np.diag([0.16, 0.01]) @ Q.T
    diag = camera.look_at(np.array([-6.0 * u[0], 1.0, -6.0 * u[1]]), np.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(root_spread(Cr[None], diag), [[0.4, 0.1]], atol=1e-9)


def test_search_edges_are_named():
    """`edge_notes`: a body scale at or past the scale range's ends, unless the height was
    given, and a depth within 10 % of the depth range's ends; nothing inside."""
    from aspace_jax.world.search import DEPTH_RANGE, SCALE_RANGE, Search, edge_notes

    cam = camera.look_at(np.array([0.0, 1.0, 6.0]), np.array([0.0, 1.0, 0.0]), c=(640.0, 360.0))

    def found(scale, z):  # the pelvis ground path 0.5 m long, depth z from the camera
        g = np.stack([np.linspace(-0.25, 0.25, 5), np.full(5, 6.0 - z)], axis=1)
        return Search(*(np.asarray(v) for v in (3, 0.0, scale, g, 1.2, -5.0)))

    assert edge_notes(found(1.0, 6.0), cam, False) == []
    lo, hi = SCALE_RANGE
    for sc in (lo, lo - 0.01, hi, hi + 0.02):
        (note,) = edge_notes(found(sc, 6.0), cam, False)
        assert f"body scale {sc:.3f} is at the edge" in note and ("smaller" if sc <= lo else "larger") in note
        assert edge_notes(found(sc, 6.0), cam, True) == []  # the height given: no scale search
    assert edge_notes(found(lo + 0.01, 6.0), cam, False) == []
    near, far = DEPTH_RANGE
    for z, edge in ((1.05 * near, True), (1.2 * near, False), (far / 1.05, True), (far / 1.2, False)):
        notes = edge_notes(found(1.0, z), cam, False)
        assert bool(notes) == edge and (not edge or "depth from the camera" in notes[0]), (z, notes)
    # a given height the keypoints fit best at the edge of its ±2 sd window fits badly
    (note,) = edge_notes(found(0.97 * 1.06, 6.0), cam, True, given_scale=0.97, height_sd=0.03)
    assert "the given height fits badly" in note and "+6.0 %" in note and "±6 %" in note
    assert edge_notes(found(0.97 * 1.05, 6.0), cam, True, given_scale=0.97, height_sd=0.03) == []
    assert edge_notes(found(0.97 * 0.94, 6.0), cam, True, given_scale=0.97, height_sd=0.0) == []


def test_a_given_height_is_a_prior_the_search_moves_within(walk_model):
    """With the height given, the start search scores body scales within ±2 sd of it
    (`WorldParams.height_sd`) under a Gaussian prior: given 6 % too tall, the scale found
    moves towards the truth (the free search's) and stays inside the window; with sd 0
    the height is held exactly."""
    model, J = walk_model
    cam, kp, truth = _scene(J)
    m30 = frame_rate.resample_rate(model, 30.0)
    obs = world.WorldObservation(jnp.asarray(kp.points), jnp.asarray(kp.confidence))
    free = float(world.initial_search(m30, obs, cam, m30.lengths, 80.0, world.WorldParams(), 30.0).scale)
    h_model = float(world.body_height(m30.lengths))
    given = 1.06 * free
    held = world.initial_search(
        m30, obs, cam, m30.lengths, 80.0, world.WorldParams(height_sd=0.0), 30.0, height=given * h_model
    )
    assert float(held.scale) == pytest.approx(given, rel=1e-12)
    moved = world.initial_search(m30, obs, cam, m30.lengths, 80.0, world.WorldParams(), 30.0, height=given * h_model)
    s = float(moved.scale)
    assert given * (1 - 0.06 - 1e-9) <= s < given - 0.02 * given, (free, given, s)
    assert abs(s - free) < abs(given - free)


def test_search_hypotheses_equal_placing_each_body_and_scoring_it():
    """The search's shortcut (rotate each posture once per heading, translate per depth)
    gives what placing every hypothesis by the definition gives: the centroid of the
    observed joints on the ray through the keypoints' centroid, the lower heel on the
    floor, eq. 5.10 with confidence weights."""
    rng = np.random.default_rng(4)
    cam = camera.look_at([0.5, 1.3, 7.0], [0.0, 0.9, 0.0], f=900.0, c=(640.0, 360.0))
    rel = rng.normal(scale=0.3, size=(3, 15, 3))
    rel[:, body.PELVIS] = 0.0
    pts = rng.uniform(500, 800, size=(15, 2))
    w = rng.uniform(0.2, 1.0, size=15)
    w[[4, 9]] = 0.0
    pts[9] = np.nan
    headings, depths, sc, gamma, foot = np.array([0.3, -1.2]), np.array([5.0, 7.5, 9.0, 12.0]), 1.04, 80.0, 0.08
    obs = world.WorldObservation(jnp.asarray(pts), jnp.asarray(w))
    args = (cam, jnp.asarray(headings), jnp.asarray(depths), sc, gamma, foot)
    ll, ground = world.hypotheses(jnp.asarray(rel), obs, *args)
    # the stages' fast layout (posture x heading x depth, depth minor) scores the same
    fast = search_mod.depth_scores(jnp.asarray(rel), obs, *args)
    assert fast.shape == (3, 2, 4)
    none = world.WorldObservation(jnp.asarray(pts), jnp.zeros(15))  # a frame with no keypoint scores 0
    np.testing.assert_array_equal(np.asarray(search_mod.depth_scores(jnp.asarray(rel), none, *args)), 0.0)
    np.testing.assert_array_equal(np.asarray(world.hypotheses(jnp.asarray(rel), none, *args)[0]), 0.0)
    R, t, f, c = (np.asarray(a, float) for a in (cam.R, cam.t, cam.f, cam.c))
    ok = w > 0
    uv = (w[ok, None] * pts[ok]).sum(0) / w[ok].sum()
    ray = R.T @ np.append((uv - c) / f, 1.0)
    centre = -R.T @ t
    for z, Z in enumerate(depths):
        for p in range(3):
            for k, th in enumerate(headings):
                body_w = (sc * rel[p]) @ yaw_ref(th).T
                cen = (w[:, None] * body_w).sum(0) / w.sum()
                g = (centre + Z * ray - cen)[[0, 2]]
                y = foot * sc - min(body_w[body.L_HEEL, 1], body_w[body.R_HEEL, 1])
                Jw = body_w + [g[0], y, g[1]]
                xc = Jw @ R.T + t
                proj = f * xc[:, :2] / xc[:, 2:] + c
                dist = np.linalg.norm(proj[ok] - pts[ok], axis=-1)
                ref = -gamma * (xc[body.PELVIS, 2] / f) * (w[ok] * dist).sum() / w[ok].sum()
                np.testing.assert_allclose(np.asarray(ground)[z, p, k], g, atol=1e-9)
                np.testing.assert_allclose(float(ll[z, p, k]), ref, rtol=1e-9)
                np.testing.assert_allclose(float(fast[p, k, z]), ref, rtol=1e-9)


def test_search_depth_windows_find_what_a_full_grid_finds(walk_model):
    """Stages 2-3 score each frame's depths only within ×/÷ 1.3 of its stage-1 best:
    the same phase, heading and scale, ground positions within a step of the depth grids
    (about 1.1 % of the 6-7 m: 7 cm) and as high a score as a window wide enough to hold
    almost the whole stage-1 range at the same resolution."""
    model, J = walk_model
    cam, kp, _ = _scene(J)
    m30 = frame_rate.resample_rate(model, 30.0)
    obs = world.WorldObservation(jnp.asarray(kp.points), jnp.asarray(kp.confidence))
    a = world.initial_search(m30, obs, cam, m30.lengths, 80.0, world.WorldParams(), 30.0)
    b = world.initial_search(
        m30, obs, cam, m30.lengths, 80.0, world.WorldParams(), 30.0, depth_window=4.0, n_window=265
    )
    assert int(a.phase) == int(b.phase) and float(a.heading) == pytest.approx(float(b.heading), abs=1e-9)
    assert float(a.scale) == pytest.approx(float(b.scale), abs=1e-9)
    assert np.linalg.norm(np.asarray(a.ground) - np.asarray(b.ground), axis=-1).max() < 0.07
    assert float(a.score) >= float(b.score) - 0.05


def test_track_refuses_bad_input(walk_model):
    model, J = walk_model
    cam, kp, _ = _scene(J)
    with pytest.raises(ValueError, match="points2d"):
        world.track(jax.random.key(0), model, kp.points[:, :14], kp.confidence, cam, 30.0)
    with pytest.raises(ValueError, match="weight"):
        world.track(jax.random.key(0), model, kp.points, kp.confidence * 2, cam, 30.0)
    with pytest.raises(ValueError, match="lengths"):
        world.track(jax.random.key(0), model._replace(lengths=None), kp.points, kp.confidence, cam, 30.0)
    with pytest.raises(ValueError, match="more than d"):
        world.track(jax.random.key(0), model, kp.points[:3], kp.confidence[:3], cam, 30.0)


def test_cli_keypoints_to_json_csv_bvh(walk_model, fast_walker, tmp_path, capsys):
    """`track --keypoints` (in this process: the command's files and messages are what
    is tested here, tests/cli crosses the process boundary) on the faster walker's
    keypoints, with the tracker of the tracking tests above (N = 200)."""
    from aspace_jax.io import mocap

    model, _ = walk_model
    cam, kp, truth = fast_walker["cam"], fast_walker["kp"], fast_walker["truth"]
    model_file.save(model, tmp_path / "walk.npz")
    camera.save_toml(tmp_path / "cam.toml", camera.CameraSpec(cam, 1280.0, 720.0, 1.0))
    keypoints.write_csv(tmp_path / "kp.csv", kp)
    keypoints.write_coco(tmp_path / "kp.json", kp)
    common = [
        "track",
        "--model",
        tmp_path / "walk.npz",
        "--camera",
        tmp_path / "cam.toml",
        "--particles",
        N_WORLD,
        "--min-confidence",
        0.0,
    ]

    def cli(*args):
        capsys.readouterr()
        code = main([str(a) for a in (*common, *args)])
        return code, capsys.readouterr()

    code, cap = cli(
        "--keypoints",
        tmp_path / "kp.csv",
        "-o",
        tmp_path / "out.json",
        "--csv",
        tmp_path / "out.csv",
        "--bvh",
        tmp_path / "out.bvh",
        "--plot",
        tmp_path / "fit.png",
        "--json",
        "--rates",
        "0.8,1,1.25",
    )
    assert code == 0, cap.err
    summary = json.loads(cap.out.strip().splitlines()[-1])
    assert summary["frames"] == len(truth)
    assert (tmp_path / "fit.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = json.loads((tmp_path / "out.json").read_text())
    joints = np.asarray(out["joints"])
    assert joints.shape == truth.shape and out["joint_names"] == list(body.JOINTS) and out["fps"] == 30.0
    # the proportions estimated (the default): their final log ratios, and the lengths theirs
    rho = np.asarray(out["proportions_log_ratios"])
    assert out["proportions"] is True and rho.shape == (8,) and np.any(rho != 0)
    assert np.all(np.abs(rho) <= 3 * 0.08 + 1e-6)  # held within the prior's 3 sd
    assert len(out["heading"]) == len(truth) and out["log_likelihood"][0] is None
    # the playback rates reach the tracker: the mean rate of each tracked frame is theirs
    rate = [r for r in out["rate"] if r is not None]
    assert out["rates"] == [0.8, 1.0, 1.25] and out["rate"][0] is None
    assert len(rate) == len(truth) - out["initial_frames"]
    assert 0.8 <= min(rate) and max(rate) <= 1.25 and np.ptp(rate) > 0.01
    rows = (tmp_path / "out.csv").read_text().splitlines()
    assert rows[0] == "frame,joint,x,y,z" and len(rows) == 1 + 15 * len(truth)
    back = mocap.load_world(tmp_path / "out.bvh").joints
    assert np.abs(back - joints).max() < 1e-3
    # the estimated proportions (the default) change the limbs' lengths as the belief
    # moves: besides the root, the joints ending a limb that stretches have position
    # channels, and a reader taking them in place of the OFFSETs reads the same joints
    assert (tmp_path / "out.bvh").read_text().count("CHANNELS 6") > 1
    assert np.abs(bvh_ref.joints15(tmp_path / "out.bvh", scale=0.0254 / 0.45) - joints).max() < 1e-3
    assert "start search" not in cap.err  # the right camera: the search ends inside its ranges
    # the joints, path and scale were fitted to the keypoints (world.image_fit, the
    # default): --no-image-fit gives the same track (same key) before the fit, whose
    # pelvis is a few cm away and whose keypoints reproject further off
    code, cap = cli(
        "--keypoints", tmp_path / "kp.csv", "-o", tmp_path / "raw.json", "--rates", "0.8,1,1.25", "--no-image-fit"
    )
    assert code == 0, cap.err
    raw = json.loads((tmp_path / "raw.json").read_text())
    assert raw["image_fit"] is False and out["image_fit"] is True
    J_raw = np.asarray(raw["joints"])
    assert 0.0 < np.linalg.norm(J_raw[:, body.PELVIS] - joints[:, body.PELVIS], axis=-1).mean() < 0.1
    reproj = lambda J: np.nanmean(np.linalg.norm(np.asarray(camera.project(cam, J)) - kp.points, axis=-1))  # noqa: E731
    assert reproj(joints) < 0.8 * reproj(J_raw), (reproj(joints), reproj(J_raw))
    # frames with no keypoint are no evidence: null log-likelihood and ESS, left out of
    # the summary's means; and a camera whose focal length is 0.6x the true one puts the
    # search's body at the edge of what it searches, which is said (the same program:
    # same frames, particles and rates, and the camera is traced)
    gap = slice(30, 40)
    pts, conf = np.array(kp.points, float), np.array(kp.confidence, float)
    pts[gap], conf[gap] = np.nan, 0.0
    pts[50:66, :, 0] += 250.0  # the detector jumps to someone else for half a second
    keypoints.write_csv(tmp_path / "gap.csv", kp._replace(points=pts, confidence=conf))
    camera.save_toml(tmp_path / "short.toml", camera.CameraSpec(cam._replace(f=0.6 * cam.f), 1280.0, 720.0, 1.0))
    code, cap = cli(
        "--keypoints",
        tmp_path / "gap.csv",
        "-o",
        tmp_path / "gap.json",
        "--json",
        "--rates",
        "0.8,1,1.25",
        "--camera",
        tmp_path / "short.toml",
    )
    assert code == 0, cap.err
    assert "warning: start search: the " in cap.err and "at the edge of the search's range" in cap.err, cap.err
    gap_out = json.loads((tmp_path / "gap.json").read_text())
    # the track left the person where the keypoints jumped, and never quite came back:
    # flagged there and after (most frames), not before; the right camera's track never is
    flags = gap_out["flagged"]
    assert not any(flags[:50]) and np.mean(flags[52:]) > 0.9, world.flagged_runs(flags)
    assert "of the tracked frames flagged (frames 5" in cap.err
    assert out["flagged"] == [False] * len(truth) and summary["flagged_share"] == 0.0
    assert 0.03 < summary["median_fit_distance_m"] < 0.1
    summary = json.loads(cap.out.strip().splitlines()[-1])
    ll = json.loads((tmp_path / "gap.json").read_text())["log_likelihood"]
    ess = json.loads((tmp_path / "gap.json").read_text())["ess"]
    tracked = range(out["initial_frames"], len(truth))
    assert all(ll[t] is None and ess[t] is None for t in range(30, 40))
    assert all(ll[t] is not None for t in tracked if not 30 <= t < 40)
    assert summary["frames_unobserved"] == 10 and "10 of" in cap.err
    assert summary["mean_log_likelihood"] == pytest.approx(np.mean([v for v in ll if v is not None]), rel=1e-12)
    # a COCO file and the CSV of what it holds (pelvis and neck re-derived from the hips
    # and shoulders) give the same motion
    keypoints.write_csv(tmp_path / "coco.csv", keypoints.read(tmp_path / "kp.json"))
    assert (
        cli("--keypoints", tmp_path / "kp.json", "-o", tmp_path / "coco.json", "--animate", tmp_path / "c.gif")[0] == 0
    )
    # the animation over the keypoints: every second frame at 30 fps (`animation.MAX_GIF_FPS`)
    from PIL import Image

    gif = Image.open(tmp_path / "c.gif")
    assert gif.n_frames == (len(truth) + 1) // 2 and gif.info["duration"] == 70
    assert cli("--keypoints", tmp_path / "coco.csv", "-o", tmp_path / "coco_csv.json")[0] == 0
    a, b = (np.asarray(json.loads((tmp_path / f).read_text())["joints"]) for f in ("coco.json", "coco_csv.json"))
    assert {r for r in json.loads((tmp_path / "coco.json").read_text())["rate"] if r is not None} == {1.0}
    assert 1000 * np.linalg.norm(a - b, axis=-1).max() < 5.0
    # an existing output is refused; a bad keypoint file is named, exit 2, nothing written
    code, cap = cli("--keypoints", tmp_path / "kp.csv", "-o", tmp_path / "out.json")
    assert code == 2 and "--force" in cap.err
    (tmp_path / "bad.csv").write_text("frame,joint,x,y,confidence\n0,nose,1,2,1\n")
    code, cap = cli("--keypoints", tmp_path / "bad.csv", "-o", tmp_path / "bad.json")
    assert code == 2 and "bad.csv" in cap.err and "Traceback" not in cap.err
    assert not (tmp_path / "bad.json").exists()
    # without a camera the image size is required, and keypoints well outside it are refused
    base = ["track", "--model", str(tmp_path / "walk.npz"), "--keypoints", str(tmp_path / "kp.csv")]
    base += ["-o", str(tmp_path / "nocam.json")]
    capsys.readouterr()
    assert main(base) == 2 and "--image-size: give the image's size" in capsys.readouterr().err
    assert main(base + ["--image-size", "320", "240"]) == 2
    err = capsys.readouterr().err
    assert "--image-size: the keypoints reach u " in err and "outside the 320x240 image" in err, err
    assert not (tmp_path / "nocam.json").exists()


def test_track_arrays_under_jit_and_vmap_equals_track(walk_model):
    """The traceable pipeline, jitted and vmapped with keys outside and sequences inside
    (2 keys × 2 noise draws of the held-out walker's first 24 frames at 30 fps), gives
    in every cell what `track` gives for that key and sequence: its checks, the same
    pieces in chunks of 8 frames (the last one padded).  A small NPFT (N = 64: the
    cheapest to compile; the PFT's redraw loop under vmap is `run_batch`'s, tested with
    the tracker).  One batched program stands for the unbatched one: a cell of the
    vmapped function is that function on the cell's inputs."""
    from functools import partial

    model, J = walk_model
    cam, kp, _ = _scene(J)
    kp2, _ = keypoints.project_sequence(jax.random.key(7), J, cam, 120.0, 30.0, noise_px=2.0, drop=0.1)
    m30 = frame_rate.resample_rate(model, 30.0)
    cfg = TrackerConfig.defaults("npft", n_particles=64, d=int(m30.d))
    params = TrackerParams.defaults()
    seqs = (kp, kp2)

    def obs(k):
        pts, w = np.asarray(k.points[:24], float), np.asarray(k.confidence[:24], float)
        # what `track` feeds the pipeline: a missing point weighs 0
        return world.WorldObservation(jnp.asarray(pts), jnp.asarray(np.where(np.isfinite(pts).all(-1), w, 0.0)))

    fn = partial(world.track_arrays, model=m30, fps=30.0, config=cfg, params=params)
    keys = jax.random.split(jax.random.key(5), 2)
    batch = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), *(obs(k) for k in seqs))
    # keys outside, sequences inside: (2 keys, 2 sequences, …)
    over_seqs = jax.vmap(fn, in_axes=(None, 0, None))
    grid = jax.jit(jax.vmap(over_seqs, in_axes=(0, None, None)))(keys, batch, cam)
    assert grid.joints.shape == (2, 2, 24, 15, 3) and grid.estimate.shape == (2, 2, 24, 5)
    assert grid.scale.shape == (2, 2) and np.all(np.isfinite(np.asarray(grid.joints)))
    for i in range(2):
        for j in range(2):
            ref = world.track(
                keys[i], model, seqs[j].points[:24], seqs[j].confidence[:24], cam, 30.0, cfg, params, chunk_frames=8
            )
            for name in ("joints", "root", "heading", "estimate", "log_lik", "ess", "rate", "lengths"):
                np.testing.assert_allclose(
                    np.asarray(getattr(grid, name))[i, j],
                    getattr(ref, name),
                    rtol=0,
                    atol=1e-9,
                    err_msg=f"{name} key {i} sequence {j}",
                )
            assert float(grid.scale[i, j]) == ref.scale and float(grid.search.scale[i, j]) == float(ref.search.scale)
            assert int(grid.search.phase[i, j]) == int(ref.search.phase)
            assert float(grid.search.heading[i, j]) == float(ref.search.heading)
            ll = np.asarray(grid.log_lik)[i, j]
            assert np.all(np.isnan(ll[: ref.d])) and np.all(np.isfinite(ll[ref.d :]))
    # two keys, two filters after the same search
    assert np.abs(np.asarray(grid.joints[0, 0]) - np.asarray(grid.joints[1, 0])).max() > 1e-3


def test_clips_of_any_length_run_the_filter_in_chunks_of_one_length(walk_model, monkeypatch, caplog):
    """`track` pads every clip to whole chunks of ``chunk_frames`` (the last padded with
    empty frames), so clips of different lengths, shorter than a chunk or not, call one
    compiled filter; each frame's output is read from its own chunk, none from the padding;
    a clip of yet another length then compiles nothing."""
    from aspace_jax.world import pipeline

    model, J = walk_model
    cam, kp, _ = _scene(J)
    m30 = frame_rate.resample_rate(model, 30.0)
    cfg = TrackerConfig.defaults("npft", n_particles=32, d=int(m30.d))
    seen = []
    real = pipeline._chunk_jit

    def spy(carry, model, params, initial, obs, *args, **kw):
        seen.append(obs.weight.shape[0])
        return real(carry, model, params, initial, obs, *args, **kw)

    monkeypatch.setattr(pipeline, "_chunk_jit", spy)
    calls = [(8, {}), (14, {}), (30, {})]
    for T, kw in calls:
        res = world.track(
            jax.random.key(1), model, kp.points[:T], kp.confidence[:T], cam, 30.0, cfg, TrackerParams.defaults(), **kw
        )
        assert res.joints.shape == (T, 15, 3) and np.all(np.isfinite(res.joints))
        assert np.all(np.isfinite(res.log_lik[m30.d :]))
    # each clip steps T - d frames and lag - 1 more to read the last ones out of the lag window
    lag = pipeline.lag_frames(world.WorldParams(), 30.0)
    steps = [(T - int(m30.d) + lag - 1, kw.get("chunk_frames", pipeline.CHUNK_FRAMES)) for T, kw in calls]
    assert seen == [c for k, c in steps for _ in range(-(-k // c))], (steps, seen)
    assert steps[0][0] < pipeline.CHUNK_FRAMES  # shorter than one chunk, and still a whole one
    # nor does anything else compile for a length of its own: the host slices and joins
    # the frames in NumPy (an eager JAX operation compiles for every new shape)
    with jax.log_compiles(), caplog.at_level(logging.WARNING):
        world.track(jax.random.key(1), model, kp.points[:23], kp.confidence[:23], cam, 30.0, cfg)
    assert not [r.getMessage()[:80] for r in caplog.records if "ompil" in r.getMessage()]
    with pytest.raises(ValueError, match="chunk_frames: expected an int >= 1, got 0"):
        world.track(jax.random.key(1), model, kp.points[:11], kp.confidence[:11], cam, 30.0, cfg, chunk_frames=0)


def test_lag_window_follows_each_particle_s_parent():
    """The fixed-lag smoother's memory (`world.proposal` with lag L): each prediction's
    window is its parent's shifted by one frame, its own new ground position, heading
    and posture appended; the readout is the weighted mean of the oldest entry."""
    from types import SimpleNamespace

    from aspace_jax.tracker import proposals

    N, L, b = 5, 4, 3
    rng = np.random.default_rng(0)
    base = proposals.from_function(lambda key, st, par, ctx: (st.particles[par] + 1.0, jnp.ones(par.shape, bool), {}))
    initial = {
        "ground": rng.normal(size=(N, 2)),
        "heading": rng.normal(size=N),
        "turn": np.zeros(N),
        "speed": np.ones(N),
    }
    prop = world.proposal(base, initial, 1 / 30, world.WorldParams(), lag=L)
    state = SimpleNamespace(particles=jnp.asarray(rng.normal(size=(N, b))), aux=None)
    aux0 = prop.initial_aux(state)
    np.testing.assert_array_equal(np.asarray(aux0["lag_heading"]), np.repeat(initial["heading"][:, None], L, 1))
    hist = {
        "lag_ground": rng.normal(size=(N, L, 2)),
        "lag_heading": rng.normal(size=(N, L)),
        "lag_phi": rng.normal(size=(N, L, b)),
    }
    state.aux = {**{k: jnp.asarray(v) for k, v in aux0.items()}, **{k: jnp.asarray(v) for k, v in hist.items()}}
    parents = jnp.asarray([3, 3, 0, 4, 1])
    phi, _, aux = prop.sample(jax.random.PRNGKey(1), state, parents, None, None)
    p = np.asarray(parents)
    now = {"lag_ground": aux["ground"], "lag_heading": aux["heading"], "lag_phi": phi}
    for k, h in hist.items():
        want = np.concatenate([h[p][:, 1:], np.asarray(now[k])[:, None]], axis=1)
        np.testing.assert_allclose(np.asarray(aux[k]), want, rtol=0, atol=0)
    logw = jnp.log(jnp.asarray([0.1, 0.2, 0.3, 0.15, 0.25]))
    est, ground, theta = world.lagged_estimate(SimpleNamespace(log_weights=logw, aux=aux), 0)
    w = np.array([0.1, 0.2, 0.3, 0.15, 0.25])
    np.testing.assert_allclose(np.asarray(est), w @ np.asarray(aux["lag_phi"])[:, 0], atol=1e-12)
    np.testing.assert_allclose(np.asarray(ground), w @ np.asarray(aux["lag_ground"])[:, 0], atol=1e-12)
    h0 = np.asarray(aux["lag_heading"])[:, 0]
    assert float(theta) == pytest.approx(np.arctan2(w @ np.sin(h0), w @ np.cos(h0)), abs=1e-12)
    assert world.lag_frames(world.WorldParams(lag_s=0.0), 30.0) == 1
    assert world.lag_frames(world.WorldParams(), 30.0) == 9  # 0.25 s at 30 fps, plus the frame itself


def test_playback_rates_follow_a_faster_walker(walk_model, fast_walker):
    """The held-out walker replayed 1.25x faster: with rates 0.8, 1, 1.25 the particles'
    mean rate moves to the fast one and the posture error falls; with the one rate the
    output rate is 1 on every tracked frame (and NaN on the search's)."""
    model, _ = walk_model
    cam, kp, truth, d = fast_walker["cam"], fast_walker["kp"], fast_walker["truth"], fast_walker["d"]
    rel = lambda X: X - X[:, body.PELVIS : body.PELVIS + 1]  # noqa: E731
    out = {}
    for rates in ((1.0,), (0.8, 1.0, 1.25)):
        res = world.track(
            jax.random.key(1),
            model,
            kp.points,
            kp.confidence,
            cam,
            30.0,
            _world_config(d, rates),
            TrackerParams.defaults(),
        )
        assert np.all(np.isnan(res.rate[:d])) and np.all(np.isfinite(res.rate[d:]))
        out[rates] = (res.rate[d:], 1000 * np.linalg.norm(rel(res.joints) - rel(truth), axis=-1).mean())
    one, several = out[(1.0,)], out[(0.8, 1.0, 1.25)]
    np.testing.assert_array_equal(one[0], 1.0)
    # measured over keys 0-2: a mean rate of 1.19-1.20 with the three
    assert several[0].mean() > 1.1, several[0].mean()
    # measured over keys 0-2: 104-106 mm at the one rate, 46-78 mm with the three (key
    # 0: the estimated proportions took up misfit of the lagging postures; with the
    # model's proportions 101-110 and 35-43 mm)
    assert several[1] < 0.8 * one[1], (several[1], one[1])
