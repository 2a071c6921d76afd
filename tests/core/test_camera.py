import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax.core import camera


def test_project_pinhole_formula():
    cam = camera.Camera(
        f=jnp.asarray(800.0), c=jnp.asarray([320.0, 240.0]), R=jnp.eye(3), t=jnp.asarray([0.0, 0.0, 4.0])
    )
    X = jnp.asarray([[0.5, -0.25, 1.0], [0.0, 0.0, 0.0]])
    uv = np.asarray(camera.project(cam, X))
    np.testing.assert_allclose(uv[0], [320 + 800 * 0.5 / 5.0, 240 - 800 * 0.25 / 5.0])
    np.testing.assert_allclose(uv[1], [320.0, 240.0])
    assert float(camera.metres_per_pixel(cam, jnp.zeros(3))) == pytest.approx(4.0 / 800.0)


def test_points_behind_camera_stay_finite():
    cam = camera.Camera(f=jnp.asarray(800.0), c=jnp.zeros(2), R=jnp.eye(3), t=jnp.zeros(3))
    uv = camera.project(cam, jnp.asarray([[1.0, 1.0, -2.0], [0.0, 0.0, 0.0]]))
    assert np.all(np.isfinite(np.asarray(uv)))


def _walk(T=50):
    x = np.linspace(0.0, 3.0, T)
    return np.stack([x, 0.9 + 0.0 * x, 0.02 * np.sin(x)], axis=-1)


def test_lateral_subject_walks_across_image():
    root = _walk()
    cam = camera.lateral(root, distance=5.0)
    R = np.asarray(cam.R)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(R[2], [0, 0, -1], atol=1e-12)  # looks along −z′
    uv = np.asarray(camera.project(cam, root))
    assert np.all(np.diff(uv[:, 0]) > 0)  # walking forward = moving right
    np.testing.assert_allclose(uv[len(root) // 2], np.asarray(cam.c), atol=10.0)  # centred
    up = np.asarray(camera.project(cam, root + [0, 1.0, 0]))
    assert np.all(up[:, 1] < uv[:, 1])  # y′ up appears up in the image
    left = camera.lateral(root, side=-1)
    np.testing.assert_allclose(np.asarray(left.R)[2], [0, 0, 1], atol=1e-12)


def test_frontal_subject_walks_towards_camera():
    root = _walk()
    cam = camera.frontal(root, distance=4.0)
    np.testing.assert_allclose(np.asarray(cam.R)[2], [-1, 0, 0], atol=1e-12)
    z = np.asarray(camera.depth(cam, root))
    assert np.all(np.diff(z) < 0)
    assert z[-1] == pytest.approx(4.0, abs=1e-9)
    uv = np.asarray(camera.project(cam, root))
    assert np.all(np.abs(uv[:, 0] - 500.0) < 20.0)


def test_viewpoint_errors_name_the_argument():
    with pytest.raises(ValueError, match="viewpoint"):
        camera.viewpoint("top")
    with pytest.raises(ValueError, match="side"):
        camera.lateral(side=2)
