"""The world's geometry: metres, Y up, the floor is the plane y = 0.  A body's heading θ
is its yaw about +y (θ = 0 faces world +x; its forward axis x′ points along
(cos θ, 0, −sin θ)); its size starts as the model's mean limb lengths times a scale s,
the person's `body_height` over the model body's; floor contact puts the lower heel joint
of each posture ``foot_height``·s above the floor, which sets the pelvis height."""

from __future__ import annotations

import jax.numpy as jnp

from aspace_jax.core import aspace as aspace_mod
from aspace_jax.core import body


def heading_matrix(theta):
    """Rotation about +y by θ: a body's (x′, y′, z′) into the world.  (…,) -> (…,3,3)."""
    c, s = jnp.cos(theta), jnp.sin(theta)
    z, o = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.stack([jnp.stack([c, z, s], -1), jnp.stack([z, o, z], -1), jnp.stack([-s, z, c], -1)], -2)


def body_height(lengths):
    """Height of an upright body, heel joint to head joint: shin + thigh + torso + neck
    (mean of both legs).  lengths (…,12) -> (…,)."""
    L = jnp.asarray(lengths)
    i = body.LIMB_INDEX
    leg = 0.5 * (L[..., i["l_thigh"]] + L[..., i["r_thigh"]] + L[..., i["l_leg"]] + L[..., i["r_leg"]])
    return leg + L[..., i["torso"]] + L[..., i["neck"]]


def world_joints(rel, ground, theta, foot_height):
    """Place body-frame joints in the world with the lower heel on the floor.

    rel (…,15,3) joints relative to the pelvis in the body frame (x′ forward, y′ up);
    ground (…,2) pelvis (x, z); theta (…,); foot_height (…,) or ().  -> (…,15,3).

    The yaw (`heading_matrix`) is written out elementwise: it broadcasts over the
    batch shapes of rel and theta alone, so a posture × heading is rotated once however
    many ground positions it is placed at (the start search's depths), and no batched
    3×3 product runs per placement (slow on CPU)."""
    th = jnp.asarray(theta)[..., None]
    c, s = jnp.cos(th), jnp.sin(th)
    x, y, z = rel[..., 0], rel[..., 1], rel[..., 2]
    w = jnp.stack([c * x + s * z, jnp.broadcast_to(y, jnp.broadcast_shapes(x.shape, c.shape)), c * z - s * x], -1)
    heel = jnp.minimum(w[..., body.L_HEEL, 1], w[..., body.R_HEEL, 1])
    shape = jnp.broadcast_shapes(w.shape[:-2], ground.shape[:-1])
    g = jnp.broadcast_to(ground, shape + (2,))
    root = jnp.stack([g[..., 0], jnp.broadcast_to(foot_height - heel, shape), g[..., 1]], -1)
    return w + root[..., None, :]


def posture_joints(space, phi, lengths):
    """aSpace postures (…,b) -> body-frame joints (…,15,3) about the pelvis, limbs of
    ``lengths`` (12,) (the body's, scale included)."""
    return body.forward(aspace_mod.reconstruct(space, phi), lengths, jnp.zeros(3, phi.dtype))
