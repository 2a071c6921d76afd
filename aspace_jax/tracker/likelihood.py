"""The observation model (thesis §5.4, eq. 5.8-5.10).

log p(I_t | φ) = −γ · Σ over observed points of ‖x_j(φ) − x^DS‖ · (z_root / f)

x_j(φ): the particle's joints — reconstruct (unproject + limb renormalisation, §5.4),
forward kinematics with the context's limb lengths and root, pinhole projection
(eq. 5.8).  The pixel distance is converted to metres at the subject's depth by
z_root / f (the pelvis depth over the focal length, `camera.metres_per_pixel`), so γ is
in 1/m and does not depend on the image resolution or the camera distance.

The distances are summed over the observed points, as eq. 5.10 writes it: each point is
evidence of its own, so fifteen observed joints weigh more than three.  ``reduction=
"mean"`` averages them instead (γ then weighs a frame the same whatever the number of
points).  The sum is the default because, on people the model was not trained on, the
mean spreads one frame's evidence so thin over 15 joints that the weights hardly differ,
and a walker at another pace than the mean performance's slips half a cycle in the
frontal view, where a step forward and its mirror image project alike.

Missing observations (mask False, or any non-finite coordinate) are left out; a frame
with nothing observed gives log p = 0 for every particle (uniform weights).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax.numpy as jnp
import numpy as np

from aspace_jax.core import aspace as aspace_mod
from aspace_jax.core import body
from aspace_jax.core import camera as camera_mod
from aspace_jax.core.aspace import ASpace
from aspace_jax.tracker.state import LogLikelihood, StateLogLikelihood

# Squared distances are floored here before the square root so its gradient stays
# finite when a projected joint lands exactly on its observation.
_TINY2 = 1e-30


def particle_joints(space: ASpace, particles, ctx):
    """3D joints of particles: reconstruct (§5.4) + FK.  (N,b) -> (N,15,3)."""
    psi = aspace_mod.reconstruct(space, particles)
    return body.forward(psi, ctx.lengths, ctx.root)


def _fk_matrix():
    """A (15,12): joints = root + Σ_l A[j,l] · length_l · u_l, the linear form of
    `body.forward` (hips and shoulders centred on pelvis and neck, every other joint its
    parent plus its limb).  Built with NumPy so importing the tracker compiles nothing."""
    A = np.zeros((body.N_JOINTS, body.N_LIMBS))
    A[body.L_HIP, 0], A[body.R_HIP, 0] = -0.5, 0.5
    A[body.NECK, 1] = 1.0
    A[body.L_SHOULDER], A[body.R_SHOULDER] = A[body.NECK], A[body.NECK]
    A[body.L_SHOULDER, 2], A[body.R_SHOULDER, 2] = -0.5, 0.5
    for l, (_, start, end) in enumerate(body.LIMBS):
        if l >= 3:  # LIMBS lists every parent before its children
            A[end] = A[start]
            A[end, l] += 1.0
    return A


_FK = _fk_matrix()


def valid_mask(obs):
    """Observed points: mask and all coordinates finite.  -> (J,) bool."""
    return jnp.asarray(obs.mask, bool) & jnp.all(jnp.isfinite(obs.points2d), axis=-1)


def point_distances(projected, obs, unlabeled: bool = False):
    """Pixel distance of each observed point to its model joint.

    projected: (N,15,2); obs.points2d (J,2).  Labeled: J = 15, point j ↔ joint j.
    Unlabeled: each point is mapped to its nearest projected joint (eq. 5.9).
    -> (N,J) (entries of missing points are meaningless; see `valid_mask`).
    """
    valid = valid_mask(obs)
    pts = jnp.where(valid[:, None], obs.points2d, 0.0).astype(projected.dtype)
    if unlabeled:
        diff = projected[:, None, :, :] - pts[None, :, None, :]  # (N,J,15,2)
        d2 = jnp.min(jnp.sum(diff * diff, axis=-1), axis=-1)  # nearest joint, eq. 5.9
    else:
        if pts.shape[0] != projected.shape[-2]:
            raise ValueError(
                f"observation: labeled mode expects {projected.shape[-2]} points (one per joint), "
                f"got {pts.shape[0]}; set TrackerConfig(unlabeled=True) for detections without labels"
            )
        diff = projected - pts[None]
        d2 = jnp.sum(diff * diff, axis=-1)
    return jnp.sqrt(jnp.maximum(d2, _TINY2))


def _projected_xy(space: ASpace, particles, ctx):
    """The particles' projected joints X_t (eq. 5.8) as two (15,N) arrays (x and y
    pixels, joint-major), the layout the likelihood uses: reconstruction, forward
    kinematics and the camera rotation are folded into one (45,36)×(36,N) matmul, and the
    unprojection is done per coordinate (three (12,N)
    blocks of limb components), so the limb norms, the camera coordinates and the sum
    over joints are element-wise work along the long particle axis (XLA's CPU backend
    vectorises that axis; a trailing axis of 15, 3 or 2 it does not)."""
    dtype = particles.dtype
    cam = ctx.camera
    L = body.N_LIMBS
    perm = np.arange(3 * L).reshape(L, 3).T.reshape(-1)  # [x of every limb, y…, z…]
    basis = space.basis.astype(dtype)[perm]  # (36,b)
    mean = space.mean.astype(dtype)[perm]
    u = mean[:, None] + basis @ particles.T  # (36,N) in component-major order
    ux, uy, uz = u[:L], u[L : 2 * L], u[2 * L :]
    n = jnp.sqrt(ux * ux + uy * uy + uz * uz)
    inv_ok = n > body.EPS
    den = jnp.maximum(n, body.EPS)
    un = jnp.concatenate([jnp.where(inv_ok, c / den, 0.0) for c in (ux, uy, uz)], axis=0)  # (36,N)
    R = cam.R.astype(dtype)
    AL = jnp.asarray(_FK, dtype) * ctx.lengths.astype(dtype)[None, :]  # (15,12)
    M = jnp.einsum("jl,kq->kjql", AL, R).reshape(3 * body.N_JOINTS, 3 * L)  # rows (k,j), cols (q,l)
    c0 = R @ ctx.root.astype(dtype) + cam.t.astype(dtype)
    xc = M @ un  # (45,N): x_c of the 15 joints, then y_c, then z_c
    J = body.N_JOINTS
    fz = cam.f.astype(dtype) / jnp.maximum(xc[2 * J :] + c0[2], camera_mod.MIN_DEPTH)  # one division per joint
    c = cam.c.astype(dtype)
    return fz * (xc[:J] + c0[0]) + c[0], fz * (xc[J : 2 * J] + c0[1]) + c[1]


REDUCTIONS = ("sum", "mean")


#: the floor under the count of observed points in the mean: any count > 0 keeps its
#: value (confidence weights may sum below 1), and a frame with none is zeroed anyway
_MIN_COUNT = 1e-12


def check_reduction(reduction: str) -> str:
    """``reduction`` when it is one of `REDUCTIONS`, else ValueError."""
    if reduction not in REDUCTIONS:
        raise ValueError(f"reduction: expected one of {REDUCTIONS}, got {reduction!r}")
    return reduction


def reduce_distances(total, n, reduction: str):
    """The distance term of eq. 5.10 from the (weighted) sum ``total`` of the observed
    points' distances and their count (or summed weights) ``n``: the sum itself, or the
    mean (``reduction="mean"``).  Any shapes that broadcast."""
    if check_reduction(reduction) == "sum":
        return total
    return total / jnp.maximum(n, _MIN_COUNT)


def log_weight(total, n, scale, gamma, reduction: str):
    """Eq. 5.10 from the distances' sum: −γ · ``scale`` (metres per pixel) · the
    distance term (`reduce_distances`); 0 where no point is observed (n = 0)."""
    return jnp.where(n > 0, -gamma * scale * reduce_distances(total, n, reduction), 0.0)


def log_likelihood(space: ASpace, particles, obs, ctx, gamma, unlabeled: bool = False, reduction: str = "sum"):
    """Unnormalised log weights (eq. 5.10).  particles (N,b) -> (N,).

    −γ · (metres per pixel at the pelvis depth) · the pixel distances of the observed
    points, summed (or averaged, ``reduction="mean"``); 0 for every particle when no
    point is observed.  (The same as
    `log_likelihood_joints(particle_joints(...))`, in a joint-major (15,N) layout.)
    """
    px, py = _projected_xy(space, particles, ctx)  # (15,N) each
    valid = valid_mask(obs)
    pts = jnp.where(valid[:, None], obs.points2d, 0.0).astype(px.dtype)
    if unlabeled:
        dx = px[None, :, :] - pts[:, 0, None, None]  # (J,15,N)
        dy = py[None, :, :] - pts[:, 1, None, None]
        d2 = jnp.min(dx * dx + dy * dy, axis=1)  # nearest joint, eq. 5.9
    else:
        if pts.shape[0] != px.shape[0]:
            raise ValueError(
                f"observation: labeled mode expects {px.shape[0]} points (one per joint), "
                f"got {pts.shape[0]}; set TrackerConfig(unlabeled=True) for detections without labels"
            )
        dx = px - pts[:, 0, None]
        dy = py - pts[:, 1, None]
        d2 = dx * dx + dy * dy
    dist = jnp.sqrt(jnp.maximum(d2, _TINY2))  # (J,N)
    valid = valid.astype(dist.dtype)
    n = jnp.sum(valid)
    # the masked sum over joints as a (J,)·(J,N) product: as a reduction over the leading
    # axis, XLA's CPU backend is slow for large N
    return log_weight(valid @ dist, n, camera_mod.metres_per_pixel(ctx.camera, ctx.root), gamma, reduction)


def log_likelihood_joints(joints, obs, ctx, gamma, unlabeled: bool = False, reduction: str = "sum"):
    """eq. 5.10 on 3D joints: −γ · (metres per pixel at the pelvis depth) · the pixel
    distances of the observed points, summed (or averaged).  joints (N,15,3) -> (N,).
    The same value as `log_likelihood` on the particles the joints came from."""
    proj = camera_mod.project(ctx.camera, joints)  # (N,15,2)
    dist = point_distances(proj, obs, unlabeled)  # (N,J)
    valid = valid_mask(obs).astype(dist.dtype)
    n = jnp.sum(valid)
    return log_weight(dist @ valid, n, camera_mod.metres_per_pixel(ctx.camera, ctx.root), gamma, reduction)


class Likelihood(NamedTuple):
    """A log-likelihood part of the tracker with an optional fast path.

    Called like any user likelihood (a `state.LogLikelihood`: joints (N,15,3),
    observation, context, params -> (N,)); ``on_particles(particles (N,b), observation,
    context, params)`` computes the same from aspace coordinates, which the filter
    prefers when present (it folds reconstruction, kinematics and projection into one
    matmul)."""

    on_joints: LogLikelihood
    on_particles: Callable | None = None

    def __call__(self, joints, observation, context, params):
        return self.on_joints(joints, observation, context, params)


class StateLikelihood(NamedTuple):
    """A log-likelihood that reads the particles' proposal state as well as φ.

    fn: a `state.StateLogLikelihood` (φ (N,b), aux: `TrackerState.aux` of the new
    particles, observation, context, params -> (N,) unnormalised log weights).  For
    trackers whose particles carry more than a posture (root, heading: `world.likelihood`)."""

    fn: StateLogLikelihood


def eq_5_10(space: ASpace, unlabeled: bool = False, reduction: str = "sum") -> Likelihood:
    """The thesis's likelihood (eq. 5.10, the observed points' distances summed, or
    averaged with ``reduction="mean"``) as a tracker part; γ = params.gamma."""
    check_reduction(reduction)  # a bad name fails here, not at the first frame
    return Likelihood(
        on_joints=lambda j, o, c, p: log_likelihood_joints(j, o, c, p.gamma, unlabeled, reduction),
        on_particles=lambda x, o, c, p: log_likelihood(space, x, o, c, p.gamma, unlabeled, reduction),
    )
