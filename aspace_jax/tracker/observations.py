"""Synthetic observations and contexts for the tracker (§6.3.4): the ground truth's
joints projected by a camera, the per-frame contexts the thesis takes from the ground
truth, and the padding that lets sequences of nearby lengths share one compiled program.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax.core import body
from aspace_jax.core import camera as camera_mod
from aspace_jax.tracker.state import Context, Observation


@jax.jit
def make_contexts(camera: camera_mod.Camera, roots, lengths):
    """Contexts for T frames: a fixed camera and limb lengths, per-frame roots (T,3)."""
    roots = jnp.asarray(roots)
    T = roots.shape[0]
    cam = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(jnp.asarray(a), (T,) + jnp.shape(a)), camera)
    lengths = jnp.asarray(lengths)
    return Context(camera=cam, root=roots, lengths=jnp.broadcast_to(lengths, (T,) + lengths.shape[-1:]))


def observe(
    camera: camera_mod.Camera, joints, joint_ids=None, unlabeled: bool = False, noise_px: float = 0.0, key=None
):
    """Observations by projecting 3D joints (T,15,3) with a camera (§6.3.4).

    joint_ids: the observed joints (default all 15).  Labeled: (T,15,2) points with a
    mask selecting joint_ids.  Unlabeled: only the observed joints' points, (T,J,2),
    all valid, order unknown to the tracker.  noise_px: std of Gaussian pixel noise
    added to the points (needs key).
    """
    joints = jnp.asarray(joints)
    ids = tuple(range(body.N_JOINTS)) if joint_ids is None else tuple(int(j) for j in joint_ids)
    pts = camera_mod.project(camera, joints)  # (T,15,2)
    if noise_px:
        if key is None:
            raise ValueError("observe: noise_px needs a key")
        pts = pts + noise_px * jax.random.normal(key, pts.shape, pts.dtype)
    T = joints.shape[0]
    if unlabeled:
        sel = pts[:, jnp.asarray(ids)]
        return Observation(points2d=sel, mask=jnp.ones(sel.shape[:2], bool))
    mask = np.zeros((body.N_JOINTS,), bool)
    mask[list(ids)] = True
    return Observation(points2d=pts, mask=jnp.broadcast_to(jnp.asarray(mask), (T, body.N_JOINTS)))


#: sequences are tracked padded to a multiple of this many frames (`pad_frames`)
PAD_FRAMES = 32


@partial(jax.jit, static_argnames=("multiple",))
def pad_frames(observations: Observation, contexts: Context, multiple: int = PAD_FRAMES):
    """Observations and contexts (leading T axis) padded at the end to a multiple of
    ``multiple`` frames: unobserved frames (mask False) with the last frame's context.
    The filter is causal and draws its randomness frame by frame, so the outputs of the
    real frames are those of the unpadded sequence, while sequences of nearby lengths
    share one compiled program (an experiment tracks dozens of lengths).
    -> (observations, contexts) of T' ≥ T frames."""
    T = observations.mask.shape[0]
    extra = -T % int(multiple)
    if extra == 0:
        return observations, contexts
    tail = lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], extra, axis=0)], axis=0)
    obs = Observation(
        points2d=tail(observations.points2d),
        mask=jnp.concatenate(
            [jnp.asarray(observations.mask, bool), jnp.zeros((extra,) + observations.mask.shape[1:], bool)], axis=0
        ),
    )
    return obs, jax.tree_util.tree_map(tail, contexts)
