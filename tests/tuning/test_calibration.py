"""Subject calibration (`calibration`) and mirrored training cycles (`mocap.mirror`)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax import tracker
from aspace_jax.core import aspace, body, camera
from aspace_jax.datasets import synthetic
from aspace_jax.io import mocap
from aspace_jax.prior import from_motions
from aspace_jax.tracker import TrackerConfig, TrackerParams
from aspace_jax.tuning import calibration

D = 10


@functools.lru_cache(maxsize=None)
def _case():
    walks = synthetic.walker(seed=0, n_subjects=3, n_cycles=3, trials_per_subject=2)
    model, _ = from_motions.learn_from_motions(walks[0::2], b=5, d=D)
    return model, walks


def _rotate_x(v, deg):
    a = np.deg2rad(deg)
    R = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    return v @ R.T


def _rotated_cycle(joints, deg=15.0):
    """The cycle with its neck and shoulder-line directions rolled by ``deg`` about the
    walking direction (x′): another body's head and shoulder carriage."""
    psi = np.asarray(body.directions(joints)).reshape(len(joints), 12, 3).copy()
    for limb in ("neck", "shoulder"):
        i = body.LIMB_INDEX[limb]
        psi[:, i] = _rotate_x(psi[:, i], deg)
    psi = jnp.asarray(psi.reshape(len(joints), 36))
    return body.forward(psi, body.limb_lengths(joints), joints[:, body.PELVIS])


def _error(space, psi, gt):
    L, root = body.limb_lengths(gt), gt[:, body.PELVIS]
    rec = body.forward(aspace.reconstruct(space, aspace.project(space, psi)), L, root)
    return float(1000 * jnp.mean(jnp.linalg.norm(rec - gt, axis=-1)))


def test_calibration_recovers_a_rotated_neck_and_shoulder():
    """A training cycle with neck and shoulder rotated by 15° is far outside the aSpace;
    the offset fitted from its frontal 2D joints brings its reconstruction back to
    within the training floor (the same cycle unrotated)."""
    model, walks = _case()
    gt = jnp.asarray(walks[0].joints[:80])
    floor = _error(model.space, body.directions(gt), gt)
    rot = _rotated_cycle(gt)
    psi = body.directions(rot)
    before = _error(model.space, psi, rot)
    assert before > floor + 5.0, (before, floor)
    cam = camera.viewpoint("frontal", np.asarray(rot[:, body.PELVIS]))
    obs = tracker.observe(cam, rot)
    ctx = tracker.make_contexts(cam, rot[:, body.PELVIS], body.limb_lengths(rot))
    est = aspace.project(model.space, psi)  # the best the filter can do inside the aSpace
    adapt = calibration.AdaptConfig(steps=300, lr=0.01, prior_std=0.3)
    delta = jax.jit(
        lambda: calibration.fit_offset(
            jnp.zeros(36), model, est, jnp.ones(len(rot), bool), obs, ctx, jnp.asarray(80.0), adapt
        )
    )()
    assert float(jnp.max(jnp.abs(delta @ model.space.basis))) < 1e-9  # orthogonal to the aSpace
    after = _error(calibration.with_offset(model, delta).space, psi, rot)
    assert after <= floor + 0.5, (before, after, floor)
    # the fitted offset is in the limbs that were rotated
    per_limb = np.linalg.norm(np.asarray(delta).reshape(12, 3), axis=-1)
    top2 = set(np.argsort(per_limb)[-2:])
    assert top2 == {body.LIMB_INDEX["neck"], body.LIMB_INDEX["shoulder"]}, per_limb


@functools.partial(jax.jit, static_argnames=("config", "adapt"))
def _adaptive(keys, model, ip, obs, ctx, config, adapt):
    return jax.vmap(
        lambda k: calibration.track_adaptive(k, model, ip, obs, ctx, config, TrackerParams.defaults(), adapt)
    )(keys)


def test_track_adaptive_off_is_the_tracker_and_on_helps_a_new_body():
    """With no calibration steps, chunked tracking is the tracker itself (same draws);
    on the rotated body, online calibration lowers the tracking error."""
    model, walks = _case()
    gt = _rotated_cycle(jnp.asarray(walks[1].joints[:90]), 20.0)
    cam = camera.viewpoint("frontal", np.asarray(gt[:, body.PELVIS]))
    obs = tracker.observe(cam, gt[D:])
    ctx = tracker.make_contexts(cam, gt[D:, body.PELVIS], body.limb_lengths(gt))
    ip = aspace.project(model.space, body.directions(gt[:D]))
    cfg = TrackerConfig.defaults("pft", n_particles=100)
    keys = jax.random.split(jax.random.key(0), 3)
    off = _adaptive(keys, model, ip, obs, ctx, cfg, calibration.AdaptConfig(chunk=16, steps=0))
    trk = tracker.build(model, cfg)
    _, plain = jax.jit(jax.vmap(lambda k: trk.run(trk.init(k, ip), obs, ctx)))(keys)
    np.testing.assert_allclose(off.outputs.estimate, plain.estimate, atol=1e-9)
    assert off.outputs.joints.shape == (3, 80, 15, 3) and float(jnp.max(jnp.abs(off.final_offset))) == 0.0
    on = _adaptive(keys, model, ip, obs, ctx, cfg, calibration.AdaptConfig(chunk=16, steps=20, lr=0.02, prior_std=0.3))
    err = lambda o: float(1000 * jnp.mean(jnp.linalg.norm(o.outputs.joints - gt[D:][None], axis=-1)))
    assert err(on) < err(off) - 2.0, (err(on), err(off))


def test_mirrored_cycles_are_walks():
    """A mirrored walk keeps its limb lengths with left and right exchanged, mirrors
    back to itself, and its cycles (left leg behind at the start) begin about half a
    cycle after the original's."""
    walk = synthetic.walker(seed=1, n_subjects=1, n_cycles=4, trials_per_subject=1)[0]
    m = mocap.mirror(walk.joints)
    np.testing.assert_allclose(mocap.mirror(m), walk.joints, atol=1e-12)
    L, Lm = np.asarray(body.limb_lengths(walk.joints)), np.asarray(body.limb_lengths(m))
    for a, b in (("l_thigh", "r_thigh"), ("l_leg", "r_leg"), ("l_arm", "r_arm"), ("l_forearm", "r_forearm")):
        assert Lm[body.LIMB_INDEX[a]] == pytest.approx(L[body.LIMB_INDEX[b]], abs=1e-9)
    for limb in ("hip", "torso", "shoulder", "neck"):
        assert Lm[body.LIMB_INDEX[limb]] == pytest.approx(L[body.LIMB_INDEX[limb]], abs=1e-9)
    starts = [a for a, _ in mocap.cycles(walk.joints, walk.fps)]
    mstarts = [a for a, _ in mocap.cycles(mocap.to_performance_frame(m), walk.fps)]
    assert len(starts) >= 2 and len(mstarts) >= 2
    period = float(np.mean(np.diff(starts)))
    shift = min(abs(((s - starts[0]) % period) - period / 2) for s in mstarts)
    assert shift < 0.15 * period, (starts, mstarts)
    # the mirror image is a walk the model of the original accepts as one: the same
    # reconstruction floor as the original, within 20 %
    model, _ = _case()
    e = lambda j: _error(model.space, body.directions(jnp.asarray(j)), jnp.asarray(j))
    assert e(mocap.to_performance_frame(m)) < 1.2 * e(walk.joints) + 1.0


def test_symmetric_offsets_are_mirror_invariant():
    """The mirror map of direction cosines is the one of `mocap.mirror` (an involution);
    `symmetric` keeps exactly the mirror-invariant part."""
    walk = synthetic.walker(seed=2, n_subjects=1, n_cycles=1, trials_per_subject=1)[0].joints[:20]
    M = body.mirror_matrix()
    np.testing.assert_allclose(
        np.asarray(body.directions(mocap.mirror(walk))), np.asarray(body.directions(walk)) @ M.T, atol=1e-12
    )
    np.testing.assert_allclose(M @ M, np.eye(36), atol=0)
    d = jnp.asarray(np.random.default_rng(0).normal(size=36))
    s = calibration.symmetric(d)
    np.testing.assert_allclose(s @ M.T, s, atol=1e-12)
    np.testing.assert_allclose(calibration.symmetric(s), s, atol=1e-12)
    # an offset of the left forearm alone is half kept, mirrored onto the right one
    one = jnp.zeros(36).at[3 * body.LIMB_INDEX["l_forearm"]].set(1.0)
    s1 = np.asarray(calibration.symmetric(one)).reshape(12, 3)
    assert s1[body.LIMB_INDEX["l_forearm"], 0] == 0.5 and s1[body.LIMB_INDEX["r_forearm"], 0] == 0.5
