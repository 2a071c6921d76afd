"""Action model Γ (eq. 4.25-4.30) against the NumPy twin, and its file format."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax.core.aspace import ASpace
from aspace_jax.prior import action_model as am
from tests.reference import model_ref as ref


def make_space(b, seed=0):
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(36, 36)))
    w = np.sort(rng.uniform(0.1, 2.0, size=36))[::-1]
    return ASpace(
        mean=jnp.asarray(rng.normal(size=36)),
        basis=jnp.asarray(Q[:, :b]),
        eigvals=jnp.asarray(w[:b]),
        explained=jnp.asarray(w[:b].sum() / w.sum()),
        all_eigvals=jnp.asarray(w),
    )


def performances(P=7, F=40, b=4, seed=1):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, F, endpoint=False)
    base = np.stack([np.cos((j + 1) * t + j) for j in range(b)], axis=-1)
    return base[None] + 0.1 * rng.normal(size=(P, F, b))


@pytest.mark.parametrize("cyclic", [True, False])
def test_learn_matches_reference(cyclic):
    X = performances()
    space = make_space(X.shape[-1])
    d = 5
    m = am.learn(X, space, d=d, cyclic=cyclic, junction=0)
    floor = 1e-12 * float(np.mean(space.eigvals))
    np.testing.assert_allclose(m.mean, ref.mean_perf(X), atol=1e-10, rtol=0)
    np.testing.assert_allclose(m.sigma, ref.sigma(X), atol=1e-10, rtol=0)
    np.testing.assert_allclose(m.direction, ref.direction(ref.mean_perf(X), d, cyclic), atol=1e-10, rtol=0)
    np.testing.assert_allclose(m.noise_cov, ref.noise_cov(X, cyclic, floor=floor), atol=1e-10, rtol=0)
    np.testing.assert_allclose(m.generic_cov, ref.generic_cov(list(X), floor=floor), atol=1e-10, rtol=0)
    np.testing.assert_allclose(
        np.asarray(m.noise_chol) @ np.swapaxes(np.asarray(m.noise_chol), -1, -2), m.noise_cov, atol=1e-10
    )
    assert bool(m.cyclic) == cyclic and int(m.d) == d
    np.testing.assert_allclose(np.linalg.norm(m.direction, axis=-1), 1.0, atol=1e-12)


def test_generic_from_raw_sequences():
    X = performances()
    space = make_space(X.shape[-1])
    rng = np.random.default_rng(3)
    raw = [rng.normal(size=(n, X.shape[-1])) for n in (12, 20, 3)]
    m = am.learn(X, space, d=5, generic_from=raw)
    floor = 1e-12 * float(np.mean(space.eigvals))
    np.testing.assert_allclose(m.generic_cov, ref.generic_cov(raw, floor=floor), atol=1e-10, rtol=0)


def test_rank_deficient_is_positive_definite():
    # P = 2 and P = 1 performances in b = 6: the sample covariances have rank ≤ 1 and 0
    for P in (1, 2):
        X = performances(P=P, F=30, b=6)
        m = am.learn(X, make_space(6), d=10)
        assert np.all(np.linalg.eigvalsh(np.asarray(m.noise_cov)) > 0)
        assert np.all(np.linalg.eigvalsh(np.asarray(m.generic_cov)) > 0)
        assert np.all(np.isfinite(m.noise_chol))


def test_junction_smoothing():
    X = performances(P=5, F=60, b=3)
    X[:, -3:] += 0.5  # a step at the junction
    m0 = am.learn(X, make_space(3), d=5, junction=0)
    m = am.learn(X, make_space(3), d=5, junction=4)
    changed = np.any(np.abs(np.asarray(m.mean) - np.asarray(m0.mean)) > 0, axis=-1)
    assert set(np.flatnonzero(changed)) <= set(range(4)) | set(range(56, 60))
    # the wrap step ψ̄_0 − ψ̄_{F−1} is no longer a jump
    jump0 = np.linalg.norm(np.asarray(m0.mean)[0] - np.asarray(m0.mean)[-1])
    jump = np.linalg.norm(np.asarray(m.mean)[0] - np.asarray(m.mean)[-1])
    assert jump < 0.5 * jump0
    # sigma is the std around the plain mean, unaffected by smoothing
    np.testing.assert_allclose(m.sigma, m0.sigma)
    # a smooth periodic sequence barely changes
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    mean = np.stack([np.sin(t), np.cos(2 * t)], -1)
    np.testing.assert_allclose(am.smooth_junction(mean, 5), mean, atol=1e-3)


@pytest.mark.parametrize("k", [1, 2, 4, 15])
def test_smooth_junction_matches_scipy(k):
    X = performances(P=5, F=60, b=3)
    X[:, -3:] += 0.5
    mean = ref.mean_perf(X)
    np.testing.assert_allclose(am.smooth_junction(mean, k), ref.smooth_junction(mean, k), rtol=1e-12, atol=1e-12)
    m = am.learn(X, make_space(3), d=5, junction=k)
    smoothed = ref.smooth_junction(mean, k)
    np.testing.assert_allclose(m.mean, smoothed, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(m.direction, ref.direction(smoothed, 5, True), atol=1e-10, rtol=0)


def test_smooth_junction_float64_without_x64():
    # learn is float64 NumPy throughout; the spline must not drop to JAX's float32 default
    mean = ref.mean_perf(performances(P=3, F=40, b=2))
    with jax.enable_x64(False):
        out = am.smooth_junction(mean, 5)
    assert out.dtype == np.float64
    np.testing.assert_allclose(out, ref.smooth_junction(mean, 5), rtol=1e-12, atol=1e-12)


def test_successor_predecessor():
    X = performances(F=10)
    mc = am.learn(X, make_space(4), d=3, cyclic=True)
    mn = am.learn(X, make_space(4), d=3, cyclic=False)
    i = jnp.arange(10)
    assert list(am.successor(mc, i)) == [1, 2, 3, 4, 5, 6, 7, 8, 9, 0]
    assert list(am.successor(mn, i)) == [1, 2, 3, 4, 5, 6, 7, 8, 9, 9]
    assert list(am.predecessor(mc, i)) == [9, 0, 1, 2, 3, 4, 5, 6, 7, 8]
    assert list(am.predecessor(mn, i)) == [0, 0, 1, 2, 3, 4, 5, 6, 7, 8]


def test_learn_errors():
    space = make_space(4)
    with pytest.raises(ValueError, match="b=3"):
        am.learn(performances(b=3), space)
    with pytest.raises(ValueError, match="performances"):
        am.learn(np.zeros((5, 4)), space)


def test_save_load_round_trip(tmp_path):
    m = am.learn(performances(), make_space(4), d=5)
    path = tmp_path / "walk.npz"
    am.save(m, path)
    m2 = am.load(path)
    for name in am.ActionModel._fields:
        if name != "space":
            a, b_ = getattr(m, name), getattr(m2, name)
            assert (a is None) == (b_ is None), name  # learn() knows no body: lengths and fps stay None
            if a is not None:
                np.testing.assert_array_equal(a, b_)
    for a, b_ in zip(m.space, m2.space):
        np.testing.assert_array_equal(a, b_)
    assert bool(m2.cyclic) and int(m2.d) == 5


def test_load_foreign_and_mismatched(tmp_path):
    m = am.learn(performances(), make_space(4), d=5)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, kind=np.array("aspace"), format_version=np.array(1))
    with pytest.raises(ValueError, match=r"foreign\.npz.*'kind'"):
        am.load(foreign)
    arrays = {k: np.asarray(v) for k, v in m._asdict().items() if k != "space" and v is not None}
    space = {"space_" + k: np.asarray(v) for k, v in m.space._asdict().items()}
    bad = tmp_path / "bad_sigma.npz"
    np.savez(
        bad,
        kind=np.array("action_model"),
        format_version=np.array(1),
        **{**arrays, "sigma": arrays["sigma"][:-1]},
        **space,
    )
    with pytest.raises(ValueError, match=r"bad_sigma\.npz.*'sigma'"):
        am.load(bad)
    missing = tmp_path / "missing.npz"
    np.savez(
        missing,
        kind=np.array("action_model"),
        format_version=np.array(1),
        **{k: v for k, v in arrays.items() if k != "noise_chol"},
        **space,
    )
    with pytest.raises(ValueError, match=r"missing\.npz.*'noise_chol'"):
        am.load(missing)
    nospace = tmp_path / "nospace.npz"
    np.savez(nospace, kind=np.array("action_model"), format_version=np.array(1), **arrays)
    with pytest.raises(ValueError, match=r"nospace\.npz.*space_mean"):
        am.load(nospace)
    version = tmp_path / "version.npz"
    np.savez(version, kind=np.array("action_model"), format_version=np.array(99), **arrays, **space)
    with pytest.raises(ValueError, match=r"version\.npz.*'format_version'"):
        am.load(version)


def test_train_cli_synthetic(tmp_path, capsys):
    import json

    from aspace_jax.cli import main

    out, png = tmp_path / "walk.npz", tmp_path / "walk.png"
    assert main(["train", "--synthetic", "--b", "5", "-o", str(out), "--plot", str(png), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    m = am.load(out)
    assert summary["F"] == m.mean.shape[0] and summary["b"] == m.mean.shape[1] == 5
    assert summary["cycles"] >= 8 and 0.5 < summary["explained"] <= 1.0
    assert png.stat().st_size > 10_000
    assert np.all(np.linalg.eigvalsh(np.asarray(m.noise_cov)) > 0)


def test_cli_user_errors(capsys):
    from aspace_jax.cli import main

    assert main(["train", "--synthetic", "--b", "0", "-o", "x.npz"]) == 2
    assert "--b" in capsys.readouterr().err
    assert main(["gait-id", "--d", "1"]) == 2
    assert "d >= 2" in capsys.readouterr().err
