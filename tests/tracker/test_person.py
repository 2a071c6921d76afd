"""The person's posture offset: the population prior, offset-free training, the extended
Kalman update (against a NumPy reference written here, with finite-difference Jacobians,
and against the exact Kalman filter on a linear problem), and online tracking that
recovers an offset put into a synthetic walker."""

import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax.core import body, camera
from aspace_jax.datasets import synthetic
from aspace_jax.io import mocap
from aspace_jax.prior import from_motions, model_file, population
from aspace_jax.tracker import Observation, TrackerConfig, TrackerParams, person, track_sequence

# ----------------------------------------------------------------------------- NumPy references


def np_normalise_limbs(psi):
    u = psi.reshape(12, 3)
    return (u / np.linalg.norm(u, axis=1, keepdims=True)).reshape(36)


# the 15-joint stick figure written out by hand: (limb, start joint, end joint) in the
# body's order, hips and shoulders centred on pelvis and neck
def np_forward(psi, lengths, root):
    u = psi.reshape(12, 3) * lengths[:, None]
    J = np.zeros((15, 3))
    J[body.PELVIS] = root
    J[body.L_HIP] = root - 0.5 * u[0]
    J[body.R_HIP] = root + 0.5 * u[0]
    J[body.NECK] = root + u[1]
    J[body.L_SHOULDER] = J[body.NECK] - 0.5 * u[2]
    J[body.R_SHOULDER] = J[body.NECK] + 0.5 * u[2]
    for limb, (_, a, b) in enumerate(body.LIMBS):
        if limb >= 3:
            J[b] = J[a] + u[limb]
    return J


def np_project(R, t, f, c, X):
    Xc = X @ R.T + t
    return f * Xc[:, :2] / Xc[:, 2:3] + c


def np_ekf(m, P, space_mean, U, est, y, valid, lengths, root, R, t, f, c, obs_std):
    def h(d):
        return np_project(R, t, f, c, np_forward(np_normalise_limbs(space_mean + d + U @ est), lengths, root)).ravel()

    eps = 1e-6
    H = np.stack([(h(m + eps * e) - h(m - eps * e)) / (2 * eps) for e in np.eye(36)], axis=1)
    depth = (R @ root + t)[2]
    s = depth / f
    rows = np.repeat(valid, 2)
    H, r = H[rows] * s, (y.ravel() - h(m))[rows] * s
    S = H @ P @ H.T + obs_std**2 * np.eye(len(r))
    K = P @ H.T @ np.linalg.inv(S)
    return m + K @ r, P - K @ H @ P


# ----------------------------------------------------------------------------- the prior


def test_subject_offsets_by_hand():
    rng = np.random.default_rng(0)
    a1, a2, b1 = (rng.normal(size=(n, 36)) for n in (4, 6, 5))
    offs = population.subject_offsets([a1, a2, b1], ["a", "a", "b"])
    ma = 0.5 * (a1.mean(0) + a2.mean(0))  # each cycle counts once
    mb = b1.mean(0)
    pop = 0.5 * (ma + mb)
    np.testing.assert_allclose(offs["a"], ma - pop, atol=1e-12)
    np.testing.assert_allclose(offs["b"], mb - pop, atol=1e-12)


def test_prior_cov_shrinks_towards_the_identity():
    rng = np.random.default_rng(1)
    o = rng.normal(size=(4, 36))
    C = o.T @ o / 4
    got = population.prior_cov(o, 0.25)
    np.testing.assert_allclose(got, 0.75 * C + 0.25 * np.trace(C) / 36 * np.eye(36), atol=1e-12)
    assert np.linalg.matrix_rank(C) == 4 and np.min(np.linalg.eigvalsh(got)) > 0  # every direction open
    with pytest.raises(ValueError, match="at least 2 subjects"):
        population.prior_cov(o[:1])
    with pytest.raises(ValueError, match="shrinkage"):
        population.prior_cov(o, 1.5)


def test_prior_cov_towards_the_mirror_target():
    """The "mirror" target against a reference built another way: the mirror map fitted
    by least squares to random postures and their mirror images (`mocap.mirror`), its
    ±1 eigenvectors, and each part's mean variance under Ĉ on them."""
    rng = np.random.default_rng(2)
    joints = rng.normal(size=(200, 15, 3))
    psi = np.asarray(body.directions(joints))
    mirrored = np.asarray(body.directions(mocap.mirror(joints)))
    M = np.linalg.lstsq(psi, mirrored, rcond=None)[0].T  # ψ' = M ψ
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    parts = [V[:, w > 0], V[:, w < 0]]
    assert sum(p.shape[1] for p in parts) == 36 and np.allclose(np.abs(w), 1.0, atol=1e-8)
    o = rng.normal(size=(5, 36))
    o = o + 2.0 * o @ M.T  # mostly mirror-invariant people
    C = o.T @ o / 5
    T = sum(np.mean(np.diag(Vp.T @ C @ Vp)) * Vp @ Vp.T for Vp in parts)
    got = population.prior_cov(o, 0.4, target="mirror")
    np.testing.assert_allclose(got, 0.6 * C + 0.4 * T, atol=1e-9)
    assert np.trace(got) == pytest.approx(np.trace(C)) and np.min(np.linalg.eigvalsh(got)) > 0
    # the target ties each limb to its twin: the left forearm's x with the right one's
    a, b = (3 * body.LIMB_INDEX[n] for n in ("l_forearm", "r_forearm"))
    plus, minus = (np.mean(np.diag(Vp.T @ C @ Vp)) for Vp in parts)
    assert T[a, b] / T[a, a] == pytest.approx((plus - minus) / (plus + minus)) and plus > 3 * minus
    assert population.prior_cov(o, 0.4) == pytest.approx(population.prior_cov(o, 0.4, "identity"))
    with pytest.raises(ValueError, match=r"target: expected one of \['identity', 'mirror'\], got 'mirrored'"):
        population.prior_cov(o, 0.4, target="mirrored")


@pytest.fixture(scope="module")
def walkers():
    return synthetic.walker(seed=3, n_subjects=3, n_cycles=3, trials_per_subject=2)


@pytest.fixture(scope="module")
def free_model(walkers):
    train = walkers[:4]  # subjects 0 and 1, two trials each
    subjects = [m.name.split("_")[1] for m in train]
    return from_motions.learn_from_motions(train, b=5, d=10, subjects=subjects)


def test_offset_free_training(free_model, walkers):
    model, info = free_model
    offs = info["person_offsets"]
    assert sorted(offs) == ["00", "01"] and model.person_cov.shape == (36, 36)
    np.testing.assert_allclose(offs["00"] + offs["01"], 0.0, atol=1e-12)
    # the aSpace is fitted on postures freed of their subject's offset: its mean is the
    # mean of the subjects' means, and each subject's freed postures centre on it
    from aspace_jax.io.mocap import cycle_performances

    means = []
    for s in ("00", "01"):
        cyc = [
            np.asarray(body.directions(j))
            for m in walkers[:4]
            if m.name.split("_")[1] == s
            for j in cycle_performances(m)[0]
        ]
        means.append(np.mean([c.mean(0) for c in cyc], axis=0))
    # the two subjects differ (else this test would prove nothing)
    assert np.linalg.norm(means[0] - means[1]) > 0.05
    plain, _ = from_motions.learn_from_motions(walkers[:4], b=5, d=10)
    assert not np.allclose(np.asarray(plain.space.basis), np.asarray(model.space.basis), atol=1e-3)
    assert plain.person_cov is None


def test_person_cov_saved_and_refused_when_bad(free_model, tmp_path):
    model, _ = free_model
    p = tmp_path / "m.npz"
    model_file.save(model, p)
    back = model_file.load(p)
    np.testing.assert_array_equal(np.asarray(back.person_cov), np.asarray(model.person_cov))
    arrays = dict(np.load(p))
    arrays["person_cov"] = -np.eye(36)
    with pytest.raises(ValueError, match="person_cov"):
        model_file.from_arrays(arrays)


def test_init_needs_a_person_prior(walkers):
    plain, _ = from_motions.learn_from_motions(walkers[:4], b=5, d=10)
    with pytest.raises(ValueError, match="person prior"):
        person.init(plain)


# ----------------------------------------------------------------------------- the update


def test_update_matches_a_numpy_extended_kalman_step(free_model):
    model, _ = free_model
    rng = np.random.default_rng(2)
    cam = camera.lateral(np.zeros((5, 3)), distance=5.0)
    lengths = np.asarray(model.lengths)
    root = np.array([0.1, 0.0, 0.05])
    est = rng.normal(scale=0.3, size=5) * np.sqrt(np.asarray(model.space.eigvals))
    m0 = rng.normal(scale=0.02, size=36)
    P0 = np.asarray(model.person_cov)
    true_d = m0 + rng.normal(scale=0.05, size=36)
    y = np.asarray(
        person.projected_joints(model.space, jnp.asarray(est), jnp.asarray(true_d), _ctx(cam, root, lengths))
    )
    valid = np.ones(15, bool)
    valid[[3, 9]] = False  # two points missing
    y_obs = np.where(valid[:, None], y, np.nan)
    obs = Observation(points2d=jnp.asarray(y_obs), mask=jnp.asarray(valid))
    cfg = person.PersonConfig(obs_std=0.03)
    got = person.update(
        person.PersonState(jnp.asarray(m0), jnp.asarray(P0)),
        model.space,
        jnp.asarray(est),
        obs,
        _ctx(cam, root, lengths),
        cfg,
    )
    R, t, f, c = (np.asarray(a) for a in (cam.R, cam.t, cam.f, cam.c))
    want_m, want_P = np_ekf(
        m0,
        P0,
        np.asarray(model.space.mean),
        np.asarray(model.space.basis),
        est,
        y,
        valid,
        lengths,
        root,
        R,
        t,
        float(f),
        c,
        0.03,
    )
    np.testing.assert_allclose(np.asarray(got.mean), want_m, atol=1e-6)
    np.testing.assert_allclose(np.asarray(got.cov), want_P, atol=1e-6)
    # the update moved the belief towards the truth (else the test proves little)
    assert np.linalg.norm(want_m - true_d) < np.linalg.norm(m0 - true_d)


def _ctx(cam, root, lengths):
    from aspace_jax.tracker import Context

    return Context(camera=cam, root=jnp.asarray(root), lengths=jnp.asarray(lengths))


def test_update_is_the_kalman_filter_on_a_linear_problem(free_model, monkeypatch):
    """With a linear measurement (y = A δ + noise) the extended step is the Kalman step,
    and a sequence of them is the batch Gaussian posterior of a static δ."""
    model, _ = free_model
    rng = np.random.default_rng(4)
    A = rng.normal(size=(30, 36))
    monkeypatch.setattr(person, "projected_joints", lambda space, est, d, ctx: (A @ d).reshape(15, 2))
    monkeypatch.setattr(person.camera_mod, "metres_per_pixel", lambda cam, root: jnp.asarray(1.0))
    P0 = np.asarray(model.person_cov)
    cfg = person.PersonConfig(obs_std=0.2)
    ps = person.PersonState(jnp.zeros(36), jnp.asarray(P0))
    dummy = types.SimpleNamespace(camera=None, root=None)
    delta = rng.normal(scale=0.1, size=36)
    ys = []
    for _ in range(5):
        y = A @ delta + rng.normal(scale=0.2, size=30)
        ys.append(y)
        ps = person.update(
            ps, model.space, jnp.zeros(5), Observation(jnp.asarray(y.reshape(15, 2)), jnp.ones(15, bool)), dummy, cfg
        )
    # batch posterior: precision P0⁻¹ + 5 AᵀA/σ², mean = cov · Aᵀ Σy / σ²
    prec = np.linalg.inv(P0) + 5 * A.T @ A / 0.04
    cov = np.linalg.inv(prec)
    mean = cov @ (A.T @ np.sum(ys, axis=0) / 0.04)
    np.testing.assert_allclose(np.asarray(ps.mean), mean, atol=1e-6)
    np.testing.assert_allclose(np.asarray(ps.cov), cov, atol=1e-8)


def test_a_frame_with_nothing_observed_changes_nothing(free_model):
    model, _ = free_model
    cam = camera.lateral(np.zeros((5, 3)), distance=5.0)
    ps = person.init(model)
    obs = Observation(jnp.full((15, 2), jnp.nan), jnp.zeros(15, bool))
    got = person.update(ps, model.space, jnp.zeros(5), obs, _ctx(cam, np.zeros(3), np.asarray(model.lengths)))
    np.testing.assert_array_equal(np.asarray(got.mean), np.asarray(ps.mean))
    np.testing.assert_allclose(np.asarray(got.cov), np.asarray(ps.cov), atol=1e-15)
    assert np.all(np.isfinite(np.asarray(got.cov)))


def test_out_of_span_estimate_stays_orthogonal_to_the_aspace(free_model):
    model, _ = free_model
    cfg = person.PersonConfig(in_span=False)
    ps = person.init(model, cfg)
    U = np.asarray(model.space.basis)
    np.testing.assert_allclose(U.T @ np.asarray(ps.cov) @ U, 0.0, atol=1e-12)


# ----------------------------------------------------------------------------- tracking


def test_tracking_recovers_an_offset_put_into_a_walker(free_model, walkers):
    """Subject 02 of the synthetic walkers (not trained on) with its arms carried further
    out: the online estimate lowers the 3D error against the model that ignores the
    person, and its offset points the way of the true one."""
    model, _ = free_model
    gt = np.asarray(walkers[4].joints[:150])
    psi = np.asarray(body.directions(gt))
    bend = np.zeros(36)
    for limb in (8, 9, 10, 11):  # arms and forearms: out and forward
        bend[3 * limb : 3 * limb + 3] = [0.15, 0.0, 0.25 if limb % 2 else -0.25]
    psi2 = np.stack([np_normalise_limbs(p + bend) for p in psi])
    lengths = np.asarray(body.limb_lengths(gt))
    gt2 = np.stack([np_forward(p, lengths, r) for p, r in zip(psi2, gt[:, body.PELVIS])])
    key = jax.random.PRNGKey(0)
    cfg = TrackerConfig.defaults("pft", n_particles=100)
    prm = TrackerParams.defaults()
    base = track_sequence(key, model, gt2, "lateral", None, cfg, prm, runs=2)
    # two training subjects spread by 0.06 in all; the bend is 0.5: a prior that admits it
    got, out = person.track_sequence(
        key, model, gt2, "lateral", None, cfg, prm, runs=2, cfg=person.PersonConfig(obs_std=0.02, prior_scale=10.0)
    )
    assert float(np.mean(got.errors)) < 0.4 * float(np.mean(base.errors))
    final = np.asarray(out.final.mean).mean(axis=0)
    true = person.oracle_offset(model, gt2)
    cos = final @ true / (np.linalg.norm(final) * np.linalg.norm(true))
    assert cos > 0.8
    # the offset in force at the first frame is the prior's mean (0): causal
    np.testing.assert_array_equal(np.asarray(out.offset)[:, 0], 0.0)


# ----------------------------------------------------------------------------- command line


def test_cli_train_person_and_track_auto(tmp_path, capsys):
    """train --person stores the prior; track --person auto estimates the offset with all
    joints seen and not with three; --person on needs a model with the prior."""
    import json

    from aspace_jax import cli

    model = tmp_path / "walk.npz"
    plain = tmp_path / "plain.npz"
    assert cli.main(["train", "--synthetic", "--person", "-o", str(model)]) == 0
    assert "person prior" in capsys.readouterr().out
    assert model_file.load(model).person_cov is not None
    assert cli.main(["train", "--synthetic", "-o", str(plain)]) == 0
    capsys.readouterr()
    base = [
        "track",
        "--model",
        str(model),
        "--test",
        "synthetic",
        "--runs",
        "1",
        "--particles",
        "40",
        "--json",
        "--cycles",
        "1",
    ]
    outs = {}
    for extra in ([], ["--joints", "3"], ["--person", "off"]):
        assert cli.main(base + extra) == 0
        outs[" ".join(extra)] = json.loads(capsys.readouterr().out.strip().split("\n")[-1])
    assert outs[""]["person"] is True and outs[""]["offset_norm"] > 0
    # three joints estimate the offset too (person.MIN_POINTS); off is off
    assert outs["--joints 3"]["person"] is True and outs["--person off"]["person"] is False
    assert outs[""]["mean_mm"] != outs["--person off"]["mean_mm"]
    assert cli.main(["track", "--model", str(plain), "--test", "synthetic", "--person", "on", "--runs", "1"]) == 2
    assert "train --person" in capsys.readouterr().err
