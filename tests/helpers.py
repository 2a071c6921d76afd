"""Small helpers several test modules share."""

import functools


def walker_joints(seed: int, seconds: float, fps: float):
    """One synthetic walker (rigid limbs, Y up) for ``seconds`` at ``fps``: joints (T,15,3) m."""
    import numpy as np

    from aspace_jax.datasets import synthetic

    g = synthetic.subject_gait(np.random.default_rng(seed))
    lengths = {k: v * g.scale for k, v in synthetic._BASE.items()}
    t = np.arange(0, seconds, 1 / fps)
    return synthetic.joints_from_phase(t / g.cycle_s, t, g, lengths)


# ----------------------------------------------------------------------------- a walk of known gait

#: the construction of `planted_walk`: frames per second, frames per stride, first heel
#: strike and stance frames of each foot (left, right), stride length and step width (m),
#: the right foot's plant as a share of the stride after the left's, walking heading (rad)
PLANTED = dict(fps=100.0, stride=110, first=(20, 72), stance=(60, 64), S=1.3, W=0.14, share=0.45, heading=0.5)


def planted_contacts(T: int, first=PLANTED["first"], stance=PLANTED["stance"], stride=PLANTED["stride"]):
    """The contacts of `planted_walk` by construction: foot s is on the floor in frame t when
    (t − first[s]) mod stride < stance[s].  -> (T,2) bool."""
    import numpy as np

    t = np.arange(T)
    return np.stack([(t - f) % stride < st for f, st in zip(first, stance)], axis=-1)


def planted_walk(T: int = 400, swing_height: float = 0.3, hold: int = 3, pause=None, blip=None):
    """A walk whose feet are planted at known places and times (`PLANTED`), y up.

    Foot s stands still on the floor (y = 0) during its contacts (`planted_contacts`) and
    swings at ``swing_height`` between them, standing still over the floor for the first
    and last ``hold`` swing frames and moving from one plant to the next in between.  The
    left foot's k-th contact is k strides of S along the heading, W/2 to its left; the
    right foot's is ``share`` of a stride further, W/2 to the right.  The pelvis moves at
    S per stride along the heading, swaying 2 cm sideways and 2 cm up and down; the thighs
    swing ±25° about the vertical.  pause: (side, swing frame, frames) the swing foot stops
    in the air; blip: (side, frame) a contact frame in which the foot is lifted by 0.3 m.
    -> (joints (T,15,3), d (3,) heading, n (3,) the left-pointing lateral axis)."""
    import numpy as np

    from aspace_jax.core import body

    P = PLANTED
    stride, S, W = P["stride"], P["S"], P["W"]
    d = np.array([np.cos(P["heading"]), 0.0, np.sin(P["heading"])])
    n = np.cross([0.0, 1.0, 0.0], d)
    up = np.array([0.0, 1.0, 0.0])
    t = np.arange(T)
    contact = planted_contacts(T)
    J = np.zeros((T, body.N_JOINTS, 3))
    phase = 2 * np.pi * (t - P["first"][0]) / stride
    pelvis = (
        np.outer(S * t / stride, d) + np.outer(0.02 * np.sin(phase), n) + np.outer(0.95 + 0.02 * np.cos(2 * phase), up)
    )
    J[:, body.PELVIS] = pelvis
    for s, (hip, knee, foot, side) in enumerate(
        ((body.L_HIP, body.L_KNEE, body.L_HEEL, 1.0), (body.R_HIP, body.R_KNEE, body.R_HEEL, -1.0))
    ):
        J[:, hip] = pelvis + side * 0.1 * n
        a = np.radians(25.0) * np.cos(phase + s * np.pi)
        J[:, knee] = J[:, hip] + 0.45 * (np.outer(np.sin(a), d) - np.outer(np.cos(a), up)) + side * 0.01 * n
        # plant k: the contact that starts at first + k·stride (k < 0: before the first)
        k = np.floor((t - P["first"][s]) / stride).astype(int)
        plant = lambda k: np.outer((k + s * P["share"]) * S, d) + side * 0.5 * W * n  # noqa: E731
        u = (t - P["first"][s]) % stride - P["stance"][s]  # swing frame (< 0: in contact)
        swing = stride - P["stance"][s]
        f = np.clip((u - hold) / (swing - 1 - 2 * hold), 0.0, 1.0)[:, None]
        pos = np.where(contact[:, s : s + 1], plant(k), (1 - f) * plant(k) + f * plant(k + 1))
        pos = pos + np.outer(np.where(contact[:, s], 0.0, swing_height), up)
        if pause is not None and pause[0] == s:
            # the swing foot stops where it is at swing frame pause[1] for pause[2] frames,
            # then goes on where it would have been
            for start in t[u == pause[1]]:
                pos[start : start + pause[2]] = pos[start]
        if blip is not None and blip[0] == s:
            pos[blip[1]] = pos[blip[1]] + 0.3 * up
        J[:, foot] = pos
    for j, off in ((body.NECK, 0.5), (body.HEAD, 0.7)):
        J[:, j] = pelvis + off * up
    for j, (base, side) in {
        body.L_SHOULDER: (body.NECK, 1),
        body.R_SHOULDER: (body.NECK, -1),
        body.L_ELBOW: (body.L_SHOULDER, 0),
        body.R_ELBOW: (body.R_SHOULDER, 0),
        body.L_WRIST: (body.L_ELBOW, 0),
        body.R_WRIST: (body.R_ELBOW, 0),
    }.items():
        J[:, j] = J[:, base] + side * 0.18 * n - (side == 0) * 0.28 * up
    return J, d, n


def world_result(J, fps=30.0):
    """A `world.WorldResult` of the joints J (T,15,3): root the pelvis, no likelihoods
    (NaN), no search; for the tests of what is done with a world track's output."""
    import numpy as np

    from aspace_jax.core import body
    from aspace_jax.world.results import WorldResult

    T = len(J)
    nan = np.full(T, np.nan)
    return WorldResult(
        joints=J,
        root=J[:, body.PELVIS],
        heading=np.zeros(T),
        estimate=np.zeros((T, 3)),
        log_lik=nan,
        ess=nan,
        rate=nan,
        scale=1.0,
        lengths=np.asarray(body.limb_lengths(J)),
        fps=fps,
        search=None,
        d=0,
    )


@functools.lru_cache(maxsize=None)
def walking_case():
    """(model, motions): a b=5, d=10 walking model learnt from synthetic subjects 0 and 2
    (``synthetic.walker(seed=0, n_subjects=3, n_cycles=3, trials_per_subject=2)``, trials
    0, 2, 4); motions[1] is a held-out trial of a training subject.  Learnt once per
    process: the tracker's tests share it (learning it compiles many small programs)."""
    from aspace_jax.datasets import synthetic
    from aspace_jax.prior import from_motions

    motions = synthetic.walker(seed=0, n_subjects=3, n_cycles=3, trials_per_subject=2)
    model, _ = from_motions.learn_from_motions(motions[0::2], b=5, d=10)
    return model, motions


# ----------------------------------------------------------------------------- small models of actions

#: the aSpace dimensions and the history length of `two_actions`
B, DWIN = 3, 4


def make_space(b, seed=0, low=0.3):
    """A random aSpace of b dimensions (orthonormal basis, decreasing eigenvalues drawn
    uniformly from [low, 2))."""
    import jax.numpy as jnp
    import numpy as np

    from aspace_jax.core.aspace import ASpace

    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(36, 36)))
    w = np.sort(rng.uniform(low, 2.0, size=36))[::-1]
    return ASpace(
        mean=jnp.asarray(rng.normal(size=36)),
        basis=jnp.asarray(Q[:, :b]),
        eigvals=jnp.asarray(w[:b]),
        explained=jnp.asarray(w[:b].sum() / w.sum()),
        all_eigvals=jnp.asarray(w),
    )


def make_model(F, b, d, cyclic, space, seed, fps=120.0, scale=1.0):
    """An ActionModel of one action with random (but valid) fields."""
    import jax.numpy as jnp
    import numpy as np

    from aspace_jax import prior

    rng = np.random.default_rng(seed)
    mean = scale * rng.normal(size=(F, b))
    sigma = rng.uniform(0.2, 0.6, size=(F, b))
    direction = rng.normal(size=(F, b))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    A = 0.3 * rng.normal(size=(F, b, b))
    noise_cov = A @ np.swapaxes(A, -1, -2) + 0.05 * np.eye(b)
    G = 0.2 * rng.normal(size=(b, b))
    return prior.ActionModel(
        mean=jnp.asarray(mean),
        sigma=jnp.asarray(sigma),
        direction=jnp.asarray(direction),
        noise_cov=jnp.asarray(noise_cov),
        noise_chol=jnp.asarray(np.linalg.cholesky(noise_cov)),
        generic_cov=jnp.asarray(G @ G.T + 0.1 * np.eye(b)),
        cyclic=jnp.asarray(bool(cyclic)),
        d=jnp.asarray(int(d)),
        space=space,
        lengths=jnp.asarray(rng.uniform(0.2, 0.5, size=12)),
        fps=jnp.asarray(float(fps)),
    )


def two_actions():
    """A cyclic action (F=7) and a non-cyclic one (F=5) in one aSpace (b=B, d=DWIN), and
    their model.  -> (walk, reach, combined model, segments as `actions_ref.segs_of`)."""
    from aspace_jax import prior
    from tests.reference.actions_ref import segs_of

    space = make_space(B)
    walk = make_model(7, B, DWIN, True, space, seed=1)
    reach = make_model(5, B, DWIN, False, space, seed=2)
    return walk, reach, prior.combine([walk, reach], ["walk", "reach"]), segs_of([7, 5], [True, False])
