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
