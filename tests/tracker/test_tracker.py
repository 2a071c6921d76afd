import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aspace_jax import tracker
from aspace_jax.core import aspace, body, camera
from aspace_jax.prior import matching
from aspace_jax.tracker import (
    Context,
    Observation,
    TrackerConfig,
    TrackerParams,
    batch,
    dynamics,
    likelihood,
    observations,
    posture_filter,
    proposals,
    rejection,
    resampling,
    sequence,
)
from aspace_jax.tracker import filter as filter_
from aspace_jax.tracker.rejection import redraw_budgets
from tests.helpers import walking_case
from tests.reference import tracker_ref as ref

D = 10

# Compilation dominates these tests (every distinct config, shape and static argument is
# one XLA compile of the whole step or scan), so they share a few programs:
#: the PFT config of the step, run, batch and robustness tests: 6 particles, one redraw
#: stage of 3 (round_stages=1: with 200 particles one stage too, a smaller program), at
#: most 12 rounds of predictions per frame
CFG = TrackerConfig.defaults("pft", n_particles=6, max_rounds=12, round_fraction=0.5, round_stages=1)
#: the accuracy test's PFT: CFG with 200 particles (its bound is never reached at k=3)
WALK = CFG.replace(n_particles=200)
#: the sequence (frames of the held-out trial: 60 tracked, padded to 64) and the runs
#: of every track_sequence and run_batch call below; run_batch is called on 64 tracked
#: frames (D + 64 frames, no padding): the program of track_sequence on SEQ frames
SEQ, RUNS, T64 = 70, 3, 64


@functools.partial(jax.jit, static_argnames=("config",))
def jstep(state, obs, ctx, model, config, params):
    """The default tracker's step, compiled once per config (model, params traced)."""
    return tracker.build(model, config, params).step(state, obs, ctx)


@functools.partial(jax.jit, static_argnames=("config",))
def jrun(state, obs, ctxs, model, config, params):
    """The default tracker's run from a state, compiled once per config."""
    return tracker.build(model, config, params).run(state, obs, ctxs)


@pytest.fixture(scope="module")
def setup():
    """A walking model from synthetic trials and a held-out trial of a training subject
    (`helpers.walking_case`, the model test_differentiable uses)."""
    model, motions = walking_case()
    gt = jnp.asarray(motions[1].joints)
    roots = gt[:, body.PELVIS]
    # float64 leaves, as `protocol` makes them: a frame's context then has the avals of
    # protocol's contexts, and CFG's step compiles once for the step and run tests
    cam = jax.tree_util.tree_map(lambda a: jnp.asarray(a, gt.dtype), camera.lateral(np.asarray(roots)))
    x = aspace.project(model.space, body.directions(gt))
    return model, gt, cam, x


#: the match table, compiled once for the kernel tests below (all on 9 particles)
jmatch = jax.jit(dynamics.match_weights, static_argnames=("fast",))


def _frame(setup, t, ids=None, unlabeled=False):
    model, gt, cam, x = setup
    obs = jax.tree_util.tree_map(lambda a: a[t], tracker.observe(cam, gt, ids, unlabeled))
    ctx = Context(camera=cam, root=gt[t, 0], lengths=body.limb_lengths(gt))
    return obs, ctx


def _state(setup, t, N, key=0, spread=0.02, completed=False):
    """A state made by hand at frame t: N particles around the ground truth's posture,
    random weights.  completed: with the PFT's cache and aux filled in as `init` (or step
    itself) fills them, so that CFG's step is the one program run_is_a_scan steps
    through; else None, for step to complete."""
    model, gt, cam, x = setup
    parts = x[t] + spread * jax.random.normal(jax.random.key(key + 100), (N, x.shape[1]))
    lw = -jnp.abs(jax.random.normal(jax.random.key(key + 200), (N,)))
    st = tracker.TrackerState(
        particles=parts, log_weights=lw, history=x[t - D + 1 : t], estimate=x[t], key=jax.random.key(key)
    )
    if completed:
        st = filter_.complete(st, proposals.pft(model, TrackerParams.defaults()))
    return st


# ----------------------------------------------------------------------------- kernels


def test_resampling_exact_and_frequencies():
    lw = jnp.log(jnp.asarray([0.1, 0.0, 0.5, 0.25, 0.15])) - 3.0
    u = jax.random.uniform(jax.random.key(0), (64,))
    np.testing.assert_array_equal(
        resampling.multinomial_from_uniforms(lw, u), ref.multinomial(np.asarray(lw), np.asarray(u))
    )
    np.testing.assert_array_equal(
        resampling.systematic_from_uniform(lw, 0.37, 20), ref.systematic(np.asarray(lw), 0.37, 20)
    )
    p = np.array([0.1, 0.0, 0.5, 0.25, 0.15])
    n = 20000
    resample = jax.jit(resampling.resample, static_argnums=(2, 3))
    for scheme in ("multinomial", "systematic"):
        counts = np.zeros(5)
        for s in range(5):
            idx = resample(jax.random.key(s), lw, n, scheme)
            counts += np.bincount(np.asarray(idx), minlength=5)
        freq = counts / (5 * n)
        se = np.sqrt(p * (1 - p) / (5 * n))
        assert np.all(np.abs(freq - p) <= 4 * se + 1e-12), (scheme, freq)
    # all weights −inf / NaN -> uniform, no NaN
    bad = jnp.asarray([-jnp.inf, jnp.nan, -jnp.inf])
    np.testing.assert_allclose(resampling.normalise(bad), 1 / 3)
    assert np.all(np.asarray(resampling.multinomial(jax.random.key(1), bad, 10)) < 3)


def test_match_table_agrees_with_primitive_and_reference(setup):
    """The fast match table (`dynamics.match_weights`, both batching paths) is eq. 5.4's
    primitive `matching.log_similarity_split` in another layout, and both equal the
    NumPy reference."""
    model, gt, cam, x = setup
    st = _state(setup, 40, 9)
    F = model.mean.shape[0]
    log_s = jax.jit(lambda m, h, p: matching.log_similarity_split(m, matching.window_terms(m, h), h, p, 30.0))(
        model, st.history, st.particles
    )
    want = np.asarray(jax.nn.softmax(log_s, axis=-1))
    for fast in (True, False):
        w, _ = jmatch(model, st.history, st.particles, 30.0, fast=fast)
        p = np.asarray(w[:, :F]) / np.asarray(w[:, :F]).sum(1, keepdims=True)
        np.testing.assert_allclose(p, want, rtol=1e-9, atol=1e-12)
    for n in range(3):
        np.testing.assert_allclose(
            want[n], ref.match_probs(model, np.asarray(st.history), np.asarray(st.particles[n]), 30.0), atol=1e-10
        )


def test_propagate_and_filter_match_reference(setup):
    model = setup[0]
    F, b = model.mean.shape
    rng = np.random.default_rng(1)
    phi = jnp.asarray(np.asarray(model.mean)[rng.integers(0, F, 9)] + 0.03 * rng.normal(size=(9, b)))
    i = jnp.asarray(rng.integers(0, F, 9))
    z = jnp.asarray(rng.normal(size=(9, b)))
    new, nxt = dynamics.propagate(model, phi, i, z, 0.7)
    ok = posture_filter.accept(model, new, nxt, 3.0, 3)
    for n in range(9):
        p, nx = ref.propagate(model, np.asarray(phi[n]), int(i[n]), np.asarray(z[n]), 0.7)
        np.testing.assert_allclose(new[n], p, atol=1e-12)
        assert int(nxt[n]) == nx
        assert bool(ok[n]) == ref.accept(model, p, nx, 3.0, 3)
    assert bool(jnp.all(posture_filter.accept(model, new, nxt, 3.0, 0)))


@functools.partial(jax.jit, static_argnames=("unlabeled", "reduction"))
def _likelihoods(space, parts, obs, ctx, unlabeled, reduction):
    """eq. 5.10 on aSpace particles, and its joints form (`log_likelihood_joints`)."""
    return (
        likelihood.log_likelihood(space, parts, obs, ctx, 80.0, unlabeled, reduction),
        likelihood.log_likelihood_joints(
            likelihood.particle_joints(space, parts, ctx), obs, ctx, 80.0, unlabeled, reduction
        ),
    )


@pytest.mark.parametrize("unlabeled,reduction", [(False, "sum"), (True, "sum"), (False, "mean")])
def test_likelihood_matches_reference(setup, unlabeled, reduction):
    model, gt, cam, x = setup
    ids = body.JOINT_SETS["3"] if unlabeled else None
    obs, ctx = _frame(setup, 30, ids, unlabeled)
    if not unlabeled:  # one missing joint and one NaN observation
        mask = np.asarray(obs.mask).copy()
        mask[2] = False
        pts = np.asarray(obs.points2d).copy()
        pts[7] = np.nan
        obs = Observation(points2d=jnp.asarray(pts), mask=jnp.asarray(mask))
    parts = _state(setup, 30, 6, spread=0.1).particles
    got, on_joints = _likelihoods(model.space, parts, obs, ctx, unlabeled, reduction)
    want = ref.log_likelihood(model.space, np.asarray(parts), obs, ctx, 80.0, unlabeled, reduction)
    np.testing.assert_allclose(got, want, rtol=1e-10)
    # the joints form of the same likelihood (what a user part receives) agrees
    np.testing.assert_allclose(on_joints, want, rtol=1e-9)
    if reduction == "mean":  # the mean is the sum over the 13 points seen
        total, _ = _likelihoods(model.space, parts, obs, ctx, unlabeled, "sum")
        np.testing.assert_allclose(np.asarray(got) * 13, total, rtol=1e-10)


def test_weighted_mean_matches_reference():
    rng = np.random.default_rng(2)
    p = rng.normal(size=(8, 5))
    lw = rng.normal(size=8) * 5
    np.testing.assert_allclose(
        tracker.weighted_mean(jnp.asarray(p), jnp.asarray(lw)), ref.weighted_mean(p, lw), atol=1e-12
    )
    np.testing.assert_allclose(tracker.weighted_mean(jnp.asarray(p), jnp.full(8, -jnp.inf)), p.mean(0), atol=1e-12)


# ----------------------------------------------------------------------------- whole step


@pytest.mark.parametrize(
    "variant,resampling_,N,stages",
    [
        ("pft", "multinomial", 6, 1),
        ("pft", "systematic", 6, 1),
        ("npft", "multinomial", 6, 1),
        ("generic", "systematic", 6, 1),
        # budgets (64, 32): the last loop runs K = 2 of its stages at once
        ("pft", "multinomial", 128, 2),
    ],
)
def test_step_equals_reference(setup, variant, resampling_, N, stages):
    model = setup[0]
    cfg = TrackerConfig.defaults(
        variant, n_particles=N, resampling=resampling_, max_rounds=12, round_fraction=0.5, round_stages=stages
    )
    params = TrackerParams.defaults(k=1.0)  # tight filter: exercises the rejection rounds
    # CFG's state completed (its step is the robustness and run tests' program); the
    # others' states left for step to complete
    st = _state(setup, 40, N, spread=0.05, completed=cfg == CFG)
    obs, ctx = _frame(setup, 41)
    new, out = jstep(st, obs, ctx, model, cfg, params)
    phi, lw, hist, est, _, pred, hit = ref.step(st, obs, ctx, model, cfg, params)
    np.testing.assert_allclose(new.particles, phi, atol=1e-9)
    np.testing.assert_allclose(new.log_weights, lw, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(new.history, hist)
    np.testing.assert_allclose(new.estimate, est, atol=1e-9)
    assert float(out.draws_per_accept) == pytest.approx(pred)
    assert float(out.hit_bound) == pytest.approx(hit)
    if variant == "pft":
        assert float(out.draws_per_accept) > 1.0  # some predictions were rejected and redrawn
    if stages == 2:
        # the frame drew past the first round and the staged budget: into the last loop,
        # whose passes run K = 2 stages of 32 at once
        assert redraw_budgets(cfg) == (64, 32) and min(64, rejection.PASS_PREDICTIONS) // 32 == 2
        assert pred * N * (1.0 - hit) > N + 64


#: frames whose step the eq. 5.7 tests check (6 particles each: 36 accepted predictions)
EQ57_FRAMES = (50, 53, 56, 59, 62, 65)


def test_accepted_predictions_satisfy_eq_5_7(setup):
    """Every accepted prediction (k=2, the bound never reached) lies inside the eq. 5.7
    bounds of some successor ψ̄_{i+1}: 36 predictions, six frames of CFG's step."""
    model = setup[0]
    params = TrackerParams.defaults(k=2.0)
    mean, sigma = np.asarray(model.mean), np.asarray(model.sigma)
    for t in EQ57_FRAMES:
        st = _state(setup, t, 6, key=t, spread=0.02, completed=True)
        obs, ctx = _frame(setup, t + 1)
        new, out = jstep(st, obs, ctx, model, CFG, params)
        assert float(out.hit_bound) == 0.0
        dev = np.abs(np.asarray(new.particles)[:, None, :3] - mean[None, :, :3]) < 2.0 * sigma[None, :, :3]
        assert np.all(dev.all(-1).any(-1)), t  # each lies inside the bounds of some successor ψ̄_{i+1}


# ----------------------------------------------------------------------------- robustness


def _finite(tree):
    return all(
        bool(jnp.all(jnp.isfinite(a))) for a in jax.tree_util.tree_leaves(tree) if jnp.issubdtype(a.dtype, jnp.floating)
    )


def test_no_nan_when_every_prediction_is_rejected(setup):
    model = setup[0]
    st = _state(setup, 40, 6, completed=True)
    obs, ctx = _frame(setup, 41)
    new, out = jstep(st, obs, ctx, model, CFG, TrackerParams.defaults(k=1e-9))
    assert float(out.hit_bound) == 1.0
    assert float(out.draws_per_accept) == pytest.approx(6 * CFG.max_rounds)
    assert _finite(new.particles) and _finite(out)


@pytest.mark.parametrize("fallback", ["nearest", "keep"])
def test_slots_left_rejected_take_the_nearest_admissible_posture(setup, fallback):
    """A tight filter (k = 1) and a small budget (max_rounds = 2) leave slots rejected:
    under 'nearest' they hold the nearest posture inside eq. 5.7's band of the frame
    they reached, under 'keep' their last rejected prediction; both equal the NumPy
    reference's step draw for draw."""
    model = setup[0]
    cfg = CFG.replace(max_rounds=2, fallback=fallback)
    params = TrackerParams.defaults(k=1.0)
    st = _state(setup, 40, 6, spread=0.05, completed=True)
    obs, ctx = _frame(setup, 41)
    new, out = jstep(st, obs, ctx, model, cfg, params)
    phi, lw, _, est, _, pred, hit, win = ref.step(st, obs, ctx, model, cfg, params, return_windows=True)
    np.testing.assert_allclose(new.particles, phi, atol=1e-9)
    np.testing.assert_allclose(new.log_weights, lw, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(new.estimate, est, atol=1e-9)
    np.testing.assert_array_equal(new.aux["window"], win)
    assert float(out.hit_bound) == pytest.approx(hit) and 0 < hit < 1
    dev = np.abs(np.asarray(new.particles)[:, :3] - np.asarray(model.mean)[win, :3])
    inside = np.all(dev < 1.0 * np.asarray(model.sigma)[win, :3], axis=1)  # eq. 5.7, strict
    assert inside.all() if fallback == "nearest" else inside.mean() == pytest.approx(1 - hit)


def test_no_nan_when_nothing_is_observed(setup):
    """A frame with no valid observation: uniform weights, finite outputs, and the frame
    flagged as unobserved (`StepOutput.observed`); an observed frame is not."""
    model = setup[0]
    obs, ctx = _frame(setup, 41)
    st, cfg = _state(setup, 40, 6, completed=True), CFG
    new, out = jstep(st, obs._replace(mask=jnp.zeros(15, bool)), ctx, model, cfg, TrackerParams.defaults())
    assert float(out.log_lik) == 0.0 and float(out.ess) == pytest.approx(6.0)
    assert _finite(out) and _finite(new.log_weights)
    assert not bool(out.observed)
    _, seen = jstep(st, obs, ctx, model, cfg, TrackerParams.defaults())
    assert bool(seen.observed)
    _, nan_all = jstep(
        st, obs._replace(points2d=jnp.full_like(obs.points2d, jnp.nan)), ctx, model, cfg, TrackerParams.defaults()
    )
    assert not bool(nan_all.observed)


def test_no_nan_with_nan_observations(setup):
    model = setup[0]
    obs, ctx = _frame(setup, 41)
    st, cfg = _state(setup, 40, 6, completed=True), CFG
    nan_obs = obs._replace(points2d=obs.points2d.at[3].set(jnp.nan))
    new, out = jstep(st, nan_obs, ctx, model, cfg, TrackerParams.defaults())
    ref_new, ref_out = jstep(
        st, obs._replace(mask=obs.mask.at[3].set(False)), ctx, model, cfg, TrackerParams.defaults()
    )
    assert _finite(out)
    np.testing.assert_allclose(new.log_weights, ref_new.log_weights)
    all_nan = obs._replace(points2d=jnp.full_like(obs.points2d, jnp.nan))
    _, out2 = jstep(st, all_nan, ctx, model, cfg, TrackerParams.defaults())
    assert _finite(out2) and float(out2.log_lik) == 0.0


def test_no_nan_when_weights_underflow(setup):
    model = setup[0]
    obs, ctx = _frame(setup, 41)
    st = _state(setup, 40, 6, completed=True)
    for gamma in (1e6, 1e300):
        new, out = jstep(st, obs, ctx, model, CFG, TrackerParams.defaults(gamma=gamma))
        assert _finite(out.estimate) and _finite(out.joints) and _finite(out.ess)
        assert 1.0 <= float(out.ess) <= 6.0
    new, out = jstep(st, obs, ctx, model, CFG, TrackerParams.defaults(gamma=jnp.inf))  # every weight −inf
    assert _finite(out.estimate) and float(out.ess) == pytest.approx(6.0)


# ----------------------------------------------------------------------------- compilation, batching, accuracy


def test_n_is_static_one_compilation_per_n(setup):
    """track_sequence's compiled batch is reused for new params and keys; a new N
    compiles once.  (Its programs are the padding and accuracy tests': CFG and WALK,
    which differ in N only, on the walk's sequence and runs.)"""
    model, gt, cam, x = setup
    batch.default_batch.clear_cache()  # count from none, whatever this process traced before
    before = batch.trace_count()
    for N, seed in ((6, 0), (6, 1), (200, 0), (6, 2)):
        res = tracker.track_sequence(
            jax.random.key(seed),
            model,
            gt[:SEQ],
            "lateral",
            None,
            CFG.replace(n_particles=N),
            TrackerParams.defaults(gamma=80.0 + seed),
            runs=RUNS,
        )
        assert res.estimates.shape == (RUNS, SEQ - D, x.shape[1])
    assert batch.trace_count() - before == 2


def test_run_is_a_scan_of_step_and_batches(setup):
    """run(state, …) equals a Python loop of step; run_batch (as track_sequence calls it,
    `batch.batch_outputs`) equals single runs, over keys and over stacked sequences.
    64 tracked frames, CFG, RUNS runs: the batch over keys is the program track_sequence
    runs on the walk's sequence (padded to 64 frames)."""
    model, gt, cam, x = setup
    p = TrackerParams.defaults(k=1.5)
    inputs = sequence.protocol(jax.random.key(3), model, gt[: D + T64], "lateral", None, CFG, p, runs=RUNS)
    obs, ctxs, keys = inputs.observations, inputs.contexts, inputs.keys
    T = obs.mask.shape[0]
    trk = tracker.build(model, CFG, p)
    state0 = trk.init(jax.random.key(7), inputs.initial_postures)
    final, outs = jrun(state0, obs, ctxs, model, CFG, p)
    st = state0
    for t in range(T):
        st, out = jstep(st, *(jax.tree_util.tree_map(lambda a: a[t], v) for v in (obs, ctxs)), model, CFG, p)
        for f in out._fields:
            np.testing.assert_allclose(getattr(outs, f)[t], getattr(out, f), rtol=1e-12, atol=1e-12, err_msg=f)
    for a, b in zip(jax.tree_util.tree_leaves(final), jax.tree_util.tree_leaves(st)):
        if jnp.issubdtype(a.dtype, jnp.floating) or jnp.issubdtype(a.dtype, jnp.integer):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    assert float(outs.draws_per_accept.mean()) > 1.0  # rejections happened

    bouts = batch.batch_outputs(keys, model, p, inputs.initial_postures, obs, ctxs, CFG)
    assert bouts.joints.shape == (RUNS, T, 15, 3)
    _, single = jrun(trk.init(keys[1], inputs.initial_postures), obs, ctxs, model, CFG, p)
    np.testing.assert_allclose(bouts.estimate[1], single.estimate, atol=1e-9)
    stack = lambda t: jax.tree_util.tree_map(lambda a: jnp.stack([a] * RUNS), t)
    bouts2 = batch.batch_outputs(
        keys, model, p, stack(inputs.initial_postures), stack(obs), stack(ctxs), CFG, batch_sequences=True
    )
    np.testing.assert_allclose(bouts2.estimate, bouts.estimate, atol=1e-9)


def test_accepted_predictions_lie_in_their_matched_band(setup):
    """eq. 5.7 for the window each particle was matched to (state.aux['window']), and
    those windows are the reference's; the steps of the eq. 5.7 test (EQ57_FRAMES),
    where some predictions are rejected and redrawn."""
    model = setup[0]
    params = TrackerParams.defaults(k=2.0)
    mean, sigma = np.asarray(model.mean), np.asarray(model.sigma)
    draws = []
    for t in EQ57_FRAMES:
        st = _state(setup, t, 6, key=t, spread=0.02, completed=True)
        obs, ctx = _frame(setup, t + 1)
        new, out = jstep(st, obs, ctx, model, CFG, params)
        assert float(out.hit_bound) == 0.0
        draws.append(float(out.draws_per_accept))
        nxt = np.asarray(new.aux["window"])
        dev = np.abs(np.asarray(new.particles)[:, :3] - mean[nxt, :3])
        assert np.all(dev < 2.0 * sigma[nxt, :3]), t
        # and the matched windows are the reference's
        ref_nxt = ref.step(st, obs, ctx, model, CFG, params, return_windows=True)[-1]
        np.testing.assert_array_equal(nxt, ref_nxt)
    assert max(draws) > 1.0, draws  # rejected predictions were redrawn


def test_tracking_synthetic_walk_is_accurate_and_pft_beats_generic(setup):
    """200 particles, 3 runs, 60 frames of the held-out trial.  The PFT (WALK) redraws in
    one static stage (round_stages=1: the same in distribution as the default 3, a
    smaller program) and its bound of 12 rounds is never reached (asserted), so its
    runs are those of redrawing until accepted (the default bound of 100 gives the same
    numbers)."""
    model, gt, cam, x = setup
    seq = gt[:SEQ]
    errs = {}
    for variant, joints in (("pft", None), ("pft", "3"), ("generic", "3")):
        ids = None if joints is None else body.JOINT_SETS[joints]
        res = tracker.track_sequence(
            jax.random.key(0),
            model,
            seq,
            "lateral",
            ids,
            WALK if variant == "pft" else TrackerConfig.defaults(variant, n_particles=200),
            TrackerParams.defaults(),
            runs=RUNS,
        )
        assert res.errors.shape == (3, 60) and np.all(np.isfinite(res.errors))
        assert float(np.max(res.outputs.hit_bound)) == 0.0
        errs[variant, joints] = res.summary.mean
    # measured 6.2 mm (6.2-6.4 for keys 0-3); from 3 joints PFT 8.7, generic 30.8 mm
    assert errs["pft", None] < 10.0, errs
    # from 3 joints the learnt prior is what fills in the rest of the body
    assert errs["pft", "3"] <= errs["generic", "3"], errs


def test_config_errors_name_the_field(setup):
    with pytest.raises(ValueError, match="variant"):
        TrackerConfig(variant="kalman")
    with pytest.raises(ValueError, match="variant"):
        TrackerConfig.defaults("kalman")
    with pytest.raises(ValueError, match="resampling"):
        TrackerConfig.defaults(resampling="stratified")
    with pytest.raises(ValueError, match="round_fraction"):
        TrackerConfig.defaults(round_fraction=0.0)
    with pytest.raises(ValueError, match="round_stages"):
        TrackerConfig(round_stages=0)
    with pytest.raises(ValueError, match="reduction"):
        TrackerConfig(reduction="median")
    with pytest.raises(ValueError, match="n_particles"):
        TrackerConfig(n_particles=2.5)
    with pytest.raises(ValueError, match="n_particles"):
        TrackerConfig.defaults().replace(n_particles=0)
    assert TrackerConfig.defaults("npft").b_filt == 0 and TrackerConfig.defaults().n_particles == 500
    assert TrackerConfig(variant="npft").b_filt == 0 and TrackerConfig().b_filt == 3
    with pytest.raises(ValueError, match="b_filt"):
        TrackerConfig(variant="npft", b_filt=3)  # would silently run the PFT
    model = setup[0]
    with pytest.raises(ValueError, match="config.d"):
        tracker.build(model, TrackerConfig.defaults(d=8))
    with pytest.raises(ValueError, match="b_filt"):
        tracker.build(model, TrackerConfig.defaults(b_filt=9))


def test_redraw_budgets_halve_to_a_floor():
    assert redraw_budgets(TrackerConfig.defaults(n_particles=500)) == (250, 125, 63)
    assert redraw_budgets(TrackerConfig.defaults(n_particles=500, round_stages=9)) == (250, 125, 63, 32)
    assert redraw_budgets(TrackerConfig.defaults(n_particles=6, round_fraction=0.5)) == (3,)


def test_a_stage_drawn_larger_with_a_budget_is_the_stage_of_that_budget():
    """`rejection.redraw_stage` drawing D = 20 predictions of which a traced budget of 7
    take part is, bit for bit, the stage of D = 7 (what lets `redraw_until_accepted` run
    all its stages but the last in one body): JAX's partitionable threefry draws the
    first 7 of 20 as a draw of 7.  Without the budget the 20 fill more slots."""
    from aspace_jax.tracker import rejection, resampling

    def sample(key, parents):
        k_phi, k_ok = jax.random.split(key)
        phi = jax.random.normal(k_phi, (parents.shape[0], 2)) + parents[:, None]
        return phi, jax.random.uniform(k_ok, parents.shape) < 0.4, {"z": phi[:, 0] ** 2}

    N = 12
    ok = jnp.arange(N) % 6 == 0  # 10 slots pending
    slots = (jnp.zeros((N, 2)), {"z": jnp.zeros(N)}, jnp.arange(N), jnp.zeros(N, bool))
    cdf = resampling.cumulative(jnp.log(jnp.linspace(1.0, 2.0, N)))
    carry = (slots, ok, jnp.asarray(3, jnp.int32), jax.random.key(4))
    # both under jit, as in the filter (eager and fused arithmetic may differ in the last bit)
    small = jax.jit(lambda c: rejection.redraw_stage(c, 7, sample, cdf, 1000, False))(carry)
    large = jax.jit(lambda c, b: rejection.redraw_stage(c, 20, sample, cdf, 1000, False, budget=b))(carry, 7)
    for a, b in zip(jax.tree_util.tree_leaves(small), jax.tree_util.tree_leaves(large)):
        a, b = (jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else x for x in (a, b))
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert 0 < int(small[1].sum()) - int(ok.sum()) <= 7 and int(small[2]) == 3 + 7  # 7 drawn, slots left
    whole = jax.jit(lambda c: rejection.redraw_stage(c, 20, sample, cdf, 1000, False))(carry)
    assert int(whole[1].sum()) > int(small[1].sum())


def _toy_stage_inputs(n_ok_every: int = 6):
    def sample(key, parents):
        k_phi, k_ok = jax.random.split(key)
        phi = jax.random.normal(k_phi, (parents.shape[0], 2)) + parents[:, None]
        return phi, jax.random.uniform(k_ok, parents.shape) < 0.3, {"z": phi[:, 0] ** 2}

    N = 12
    ok = jnp.arange(N) % n_ok_every == 0
    slots = (jnp.zeros((N, 2)), {"z": jnp.zeros(N)}, jnp.arange(N), jnp.zeros(N, bool))
    cdf = resampling.cumulative(jnp.log(jnp.linspace(1.0, 2.0, N)))
    return sample, (slots, ok, jnp.asarray(3, jnp.int32), jax.random.key(4)), cdf


@pytest.mark.parametrize("limit", [1000, 3 + 4 + 2])
@pytest.mark.parametrize("n_ok_every", [6, 2, 1])
def test_stages_drawn_at_once_are_the_stages_in_turn(limit, n_ok_every):
    """`rejection.redraw_stages` (K = 3 stages of D = 4 drawn together) is three
    `redraw_stage` calls one after another: the same draws (which slot takes which
    prediction, the acceptances, the count and the key, bit for bit) and the same values
    to 1e-12 (the proposal vmapped over the stages' keys may round in the last bit); with
    10 slots pending, with 6, with none, and with the frame's bound reached in the second
    stage (limit 9: 3 drawn before, 4 in the first stage, 2 in the second)."""
    from aspace_jax.tracker import rejection

    sample, carry, cdf = _toy_stage_inputs(n_ok_every)
    at_once = jax.jit(lambda c: rejection.redraw_stages(c, 4, 3, sample, cdf, limit))(carry)

    def in_turn(c):
        for _ in range(3):
            # as the loop: a stage runs while a slot is pending and the bound is not spent
            run = jnp.any(~c[1]) & (c[2] < limit)
            new = rejection.redraw_stage(c, 4, sample, cdf, limit, False)
            c = jax.tree_util.tree_map(lambda a, b: jnp.where(run, a, b), new[:3], c[:3]) + (new[3],)
        return c

    turn = jax.jit(in_turn)(carry)
    for a, b in zip(jax.tree_util.tree_leaves(at_once), jax.tree_util.tree_leaves(turn)):
        a, b = (jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else x for x in (a, b))
        if jnp.issubdtype(a.dtype, jnp.floating):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=0)
        else:
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    filled = int(at_once[1].sum()) - int(carry[1].sum())
    if n_ok_every == 1:
        assert filled == 0 and int(at_once[2]) == 3
    elif limit == 9:
        assert int(at_once[2]) == 9 and not bool(at_once[1].all())
    else:
        assert filled > 0
    if n_ok_every == 6 and limit == 1000:
        # the case the test is for: the three stages fill slots past the first stage's
        one = jax.jit(lambda c: rejection.redraw_stage(c, 4, sample, cdf, limit, False))(carry)
        assert int(at_once[1].sum()) > int(one[1].sum())


def test_block_sampling_is_the_inverse_cdf(setup):
    """`sample_weights` (block sums) draws the smallest i with cdf_i > u·cdf_F (NumPy's
    searchsorted on the full row cumsum), for rows of the real table and for a row with
    zero weights outside one block; a NaN row draws uniformly."""
    model, gt, cam, x = setup
    st = _state(setup, 40, 9)
    F = model.mean.shape[0]
    w, bcum = jmatch(model, st.history, st.particles, 30.0)
    w = np.asarray(w).copy()
    w[8] = 0.0
    w[8, 20:23] = [0.2, 0.0, 0.5]  # mass in one block only
    w[7] = np.nan
    bcum = np.stack([w.reshape(9, -1, 16).sum(-1).cumsum(-1)[r] for r in range(9)])
    rows = np.random.default_rng(0).integers(0, 9, 4000)
    u = np.asarray(jax.random.uniform(jax.random.key(3), (4000,)))
    sample = jax.jit(dynamics.sample_weights, static_argnums=4)
    got = np.asarray(sample(jnp.asarray(w), jnp.asarray(bcum), jnp.asarray(rows), jnp.asarray(u), F))
    for r, uu, g in zip(rows, u, got):
        want = int(np.floor(uu * F)) if r == 7 else ref.sample_index(w[r, :F], uu)
        assert g == want, (r, uu, g, want)
    assert got.max() < F and set(got[rows == 8]) <= {20, 22}


def test_batched_match_weights_equal_unbatched(setup):
    """The flat batching rule of the match table (R runs at once) gives each run's table."""
    model, gt, cam, x = setup
    states = [_state(setup, 30 + 5 * r, 9, key=r) for r in range(3)]
    hist = jnp.stack([s.history for s in states])
    parts = jnp.stack([s.particles for s in states])
    wb, cb = jax.jit(jax.vmap(dynamics.match_weights, in_axes=(None, 0, 0, None)))(model, hist, parts, 30.0)
    for r in range(3):
        w1, c1 = jmatch(model, hist[r], parts[r], 30.0)
        np.testing.assert_allclose(wb[r], w1, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(cb[r], c1, rtol=1e-10, atol=1e-14)


def test_padded_frames_leave_the_real_frames_unchanged(setup):
    """track_sequence pads a sequence to a multiple of PAD_FRAMES unobserved frames (one
    compiled program for nearby lengths): the filter is causal, so the real frames'
    outputs are exactly those of a run without the padded frames, and so of a run that
    goes on past them: here the same 60 frames followed by 4 real ones (protocol's
    camera and limb lengths), 64 frames tracked unpadded by the same compiled program
    (CFG's, which the compilation and batching tests compile too)."""
    model, gt, cam, x = setup
    g = gt[:SEQ]  # 60 tracked frames: padded to 64
    config, params, ids = CFG, TrackerParams.defaults(), body.JOINT_SETS["3"]
    p = sequence.protocol(jax.random.key(3), model, g, "lateral", ids, config, params, runs=RUNS)
    obs, ctxs = observations.pad_frames(p.observations, p.contexts)
    assert obs.mask.shape[0] == T64 and not np.asarray(obs.mask[60:]).any()
    later = gt[SEQ : D + T64]
    more = (
        observations.observe(p.camera, later, ids),
        observations.make_contexts(p.camera, later[:, body.PELVIS], p.contexts.lengths[0]),
    )
    obs64, ctx64 = (
        jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), real, extra)
        for real, extra in zip((p.observations, p.contexts), more)
    )
    assert bool(obs64.mask[60:].any())  # the 4 later frames are observed
    full = batch.batch_outputs(p.keys, model, params, p.initial_postures, obs64, ctx64, config)
    res = tracker.track_sequence(jax.random.key(3), model, g, "lateral", ids, config, params, runs=RUNS)
    assert res.joints.shape[1] == 60
    np.testing.assert_array_equal(res.joints, np.asarray(full.joints[:, :60]))
    np.testing.assert_array_equal(res.outputs.log_lik, np.asarray(full.log_lik[:, :60]))
    assert not np.allclose(full.log_lik[:, 60:], 0.0)  # what the padded frames would not give
