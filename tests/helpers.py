"""Small helpers several test modules share."""


def walker_joints(seed: int, seconds: float, fps: float):
    """One synthetic walker (rigid limbs, Y up) for ``seconds`` at ``fps``: joints (T,15,3) m."""
    import numpy as np

    from aspace_jax.datasets import synthetic

    g = synthetic.subject_gait(np.random.default_rng(seed))
    lengths = {k: v * g.scale for k, v in synthetic._BASE.items()}
    t = np.arange(0, seconds, 1 / fps)
    return synthetic.joints_from_phase(t / g.cycle_s, t, g, lengths)
