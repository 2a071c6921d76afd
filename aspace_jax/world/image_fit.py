"""A track's joints fitted to the keypoints they were tracked from: the posture the
prior allows, moved in the image plane to where the camera saw the limbs.

The particle filter's estimate is a weighted mean of postures the action model's prior
proposed; what the prior cannot propose (this person's knee flexion, arm swing) it
averages away, and the evidence only chooses among what was proposed.  This step starts
from the tracked joints and gives the keypoints the last word where they are informative:

    E(u) = ½ Σ_t Σ_j c_tj ‖π(J_t(û))_j − x_tj‖² / σ_px²                       (evidence)
         + ½ Σ_t Σ_l ‖P (û_tl − u⁰_tl)‖² / σ_u² + ((û_tl − u⁰_tl)·a_tl)² / σ_a²   (the track)
         + ½ Σ_t ‖û_t+1 − 2 û_t + û_t−1‖² / σ_acc²                            (smoothness)

over the 12 limb directions u (T,12,3) of every frame, û = u / ‖u‖, with the track's
pelvis and limb lengths (see ``root`` below): J_t(û) = `body.forward`(û_t, lengths_t,
pelvis_t). π is the
camera's projection, x_tj, c_tj the keypoints and their confidences (0 where missing),
u⁰ the tracked directions, a_tl the unit line of sight from the camera's centre to the
tracked limb's midpoint and P = I − a_tl a_tlᵀ.
A single camera sees a limb's turn across the image and hardly its turn along the line
of sight, so the step away from the track is cheap across (σ_u) and dear along it
(σ_a ≪ σ_u): seen from the side the sagittal angles follow the image, seen from the
front the depth stays the prior's. The smoothness term keeps 2D noise from becoming
jitter. E is minimised by Adam (`core.descent.descend`) from u⁰.

Frames without keypoints are held by the track and smoothness terms alone. A detector
that swaps the legs' labels as they cross (``leg_swap``) would pull the legs across each
other: each frame's keypoints are then taken with the labelling, as given or with the
legs exchanged (`keypoint_likelihood.LEG_SWAP`), that the track fits better.

With ``ImageFitConfig.root`` (the default) the pelvis path, one body scale and the
limb proportions are fitted too: the pelvis J_t,0 = p_t + r_t and every length
s·exp(ρ_k(l))·ℓ_tl, with p, ℓ the track's and ρ one log ratio per left-right pair of
limbs along the body (6: torso, neck, thigh, leg, arm, forearm; `LENGTH_RATIO`), and E
gains

         + ½ Σ_t (min(heel_t,L, heel_t,R) − h·s)² / σ_floor²                  (floor)
         + ½ Σ_t ‖r_t+1 − 2 r_t + r_t−1‖² / σ_r,acc² + ½ Σ_t ‖r_t‖² / σ_r² + ½ (log s)² / σ_s²
         + ½ ‖ρ‖² / σ_ρ²

(heel heights above the floor y = 0; h the heel joint's stance height for the track's
body, `WorldParams.foot_height` × the track's scale). The filter weighs its particles by
a likelihood tempered for the prior's sake, and its root moves by its constant-velocity
dynamics, so its depth drifts where the keypoints would hold it; here the keypoints at
their own noise, the floor under the lower heel and a smooth path pin the scale and the
depth over the whole sequence instead of its first half second, and every frame's
keypoints at once the proportions the filter's per-frame update left (σ_ρ = 0 holds
them, so only the scale changes the lengths). The hip's and the shoulders' widths keep
the track's ratio: seen from the side they lie along the line of sight, and a ratio the
image hardly sees takes up whatever else misfits over a whole sequence of frames, which
outweighs its one prior term. With ``root`` False
the root, heading and body are the track's and only the joints change (`fit`).

`fit` pads the sequence to `padded_length` frames (the last frame repeated, with no
keypoints) and counts only the real ones (``frames``): every term of E that touches a
padding frame is dropped, so the real frames move as in a fit of their own, and clips
whose lengths share a bucket share one compiled program."""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from aspace_jax.core import body, descent
from aspace_jax.core import camera as camera_mod
from aspace_jax.world.keypoint_likelihood import LEG_SWAP
from aspace_jax.world.proportions import ProportionsConfig
from aspace_jax.world.results import WorldResult
from aspace_jax.world.state import WorldParams


class ImageFitConfig(NamedTuple):
    """Static settings of `fit` (the module docstring's E).

    steps: Adam steps (0 = the track unchanged); lr: Adam's step size (unit-vector units);
    obs_std_px: σ_px, the keypoints' noise (pixels); across_sd: σ_u, how far a limb
    direction may leave the track across the line of sight; along_sd: σ_a, along it;
    accel_sd: σ_acc, the second difference of a direction per frame; root: also fit the
    pelvis path and the body scale (module docstring; False holds the track's);
    floor_sd: σ_floor (m), how far the lower heel strays from its stance height; root_sd:
    σ_r (m), how far the pelvis may leave the track; root_accel_sd: σ_r,acc (m per
    frame²); scale_sd: σ_s, of log s; lengths_sd: σ_ρ, of each pair's log length ratio
    (`LENGTH_RATIO`) to the track's (0.08: the spread of people's proportions, as
    `proportions.ProportionsConfig.sd`; 0 holds the proportions);
    leg_swap: relabel each frame's legs as the track fits them better (module docstring),
    for detectors that swap them (`WorldParams.leg_swap` > 0)."""

    steps: int = 300
    lr: float = 0.01
    obs_std_px: float = 2.5
    across_sd: float = 0.1
    along_sd: float = 0.02
    accel_sd: float = 0.05
    root: bool = True
    floor_sd: float = 0.02
    root_sd: float = 0.5
    root_accel_sd: float = 0.01
    scale_sd: float = 0.05
    lengths_sd: float = ProportionsConfig._field_defaults["sd"]
    leg_swap: bool = False

    def validate(self) -> "ImageFitConfig":
        """Self, or ValueError naming the field that is out of range."""
        if int(self.steps) < 0:
            raise ValueError(f"ImageFitConfig.steps: expected >= 0, got {self.steps}")
        sds = ("floor_sd", "root_sd", "root_accel_sd", "scale_sd")
        for name in ("lr", "obs_std_px", "across_sd", "along_sd", "accel_sd", *sds):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"ImageFitConfig.{name}: expected a positive number, got {v}")
        v = float(self.lengths_sd)
        if not (np.isfinite(v) and v >= 0):
            raise ValueError(f"ImageFitConfig.lengths_sd: expected a number >= 0, got {v}")
        return self


#: each limb's log length ratio in (0, ρ): 0 for the hip's and the shoulders' widths, held
#: (module docstring), then one ratio per pair along the body (torso, neck, thigh, leg,
#: arm, forearm: ρ (6,))
LENGTH_RATIO = np.array([0, 1, 0, 2, 3, 3, 4, 4, 5, 5, 6, 6])
N_RATIOS = int(LENGTH_RATIO.max())


def _unit(u):
    return u / jnp.maximum(jnp.linalg.norm(u, axis=-1, keepdims=True), 1e-12)


def lines_of_sight(joints, camera):
    """Unit vectors (T,12,3) from the camera's centre −Rᵀt to each limb's midpoint of
    joints (T,15,3)."""
    centre = -camera.t @ camera.R
    mid = 0.5 * (joints[:, body.LIMB_START] + joints[:, body.LIMB_END])
    return _unit(mid - centre)


def energy(u, u0, sight, lengths, root, points2d, weight, camera, config: ImageFitConfig, frames=None):
    """The module docstring's E.  u, u0 (T,12,3) limb directions (u unnormalised, u0
    unit); sight (T,12,3) the unit lines of sight a_tl (`lines_of_sight`); lengths (T,12)
    m; root (T,3) pelvis; points2d (T,15,2) pixels (finite: 0 where missing); weight
    (T,15) confidences (0 where missing); camera: `Camera`; frames: () int, the first
    frames that count (None: all T; the others are padding, `padded_length`, and add no
    term).  -> ()."""
    T = u.shape[0]
    real = _real_frames(T, frames, u.dtype)
    un = _unit(u)
    joints = body.forward(un.reshape(T, 36), lengths, root)
    r = camera_mod.project(camera, joints) - points2d
    evidence = jnp.sum(real[:, None] * weight * jnp.sum(r * r, axis=-1)) / config.obs_std_px**2
    dev = (un - u0) * real[:, None, None]
    along = jnp.sum(dev * sight, axis=-1)
    across2 = jnp.sum(dev * dev) - jnp.sum(along * along)
    track = across2 / config.across_sd**2 + jnp.sum(along * along) / config.along_sd**2
    acc = (un[2:] - 2.0 * un[1:-1] + un[:-2]) * real[2:, None, None]
    smooth = jnp.sum(acc * acc) / config.accel_sd**2
    return 0.5 * (evidence + track + smooth)


def _real_frames(T: int, frames, dtype):
    """(T,) 1 for the frames that count, 0 for the padding after them (frames None: all)."""
    if frames is None:
        return jnp.ones((T,), dtype)
    return (jnp.arange(T) < frames).astype(dtype)


def padded_length(T: int) -> int:
    """The length a sequence of T frames is fitted at: T rounded up to a multiple of
    2^max(4, bit_length(T) − 3): multiples of 16 up to 64 frames, then at most a quarter
    more frames than T (four buckets per doubling of the length).  The padded frames add
    no term to E, and every length of a bucket shares one compiled fit, which for a clip
    of a new length costs far more to compile than to run.  -> int."""
    T = int(T)
    if T < 1:
        raise ValueError(f"padded_length: expected at least 1 frame, got {T}")
    step = 1 << max(4, T.bit_length() - 3)
    return -(-T // step) * step


def track_labelling(joints, points2d, weight, camera):
    """Each frame's keypoints (T,15,2) and weights (T,15), finite, in the labelling the
    track's joints (T,15,3) reproject nearer to: as given or with the legs exchanged
    (`keypoint_likelihood.LEG_SWAP`).  -> (points2d, weight)."""
    swap = jnp.asarray(LEG_SWAP)
    proj = camera_mod.project(camera, joints)
    miss = lambda x, w: jnp.sum(w * jnp.sum((proj - x) ** 2, axis=-1), axis=-1)  # noqa: E731
    swapped = miss(points2d[:, swap], weight[:, swap]) < miss(points2d, weight)
    return (
        jnp.where(swapped[:, None, None], points2d[:, swap], points2d),
        jnp.where(swapped[:, None], weight[:, swap], weight),
    )


def root_energy(r, log_s, joints, foot_height, config: ImageFitConfig, rho=None, frames=None):
    """The terms ``root`` adds to E (module docstring): floor, smooth path and the priors
    of r, log s and ρ.  r (T,3) m the pelvis's move; log_s (); joints (T,15,3) the moved
    body; foot_height () m, h; rho (6,) the log length ratios ρ (None: held, no term);
    frames: as `energy`'s.  -> ()."""
    real = _real_frames(r.shape[0], frames, r.dtype)
    heel = jnp.minimum(joints[:, body.L_HEEL, 1], joints[:, body.R_HEEL, 1])
    floor = jnp.sum(real * (heel - foot_height * jnp.exp(log_s)) ** 2) / config.floor_sd**2
    acc = (r[2:] - 2.0 * r[1:-1] + r[:-2]) * real[2:, None]
    rr = r * real[:, None]
    path = jnp.sum(acc * acc) / config.root_accel_sd**2 + jnp.sum(rr * rr) / config.root_sd**2
    shape = 0.0 if rho is None else jnp.sum(rho * rho) / config.lengths_sd**2
    return 0.5 * (floor + path + log_s**2 / config.scale_sd**2 + shape)


#: XLA options of `fit`'s compilation of `fit_joints`: the older CPU fusion emitters
#: compile it quicker, and the program they make runs as fast (benchmarks/README.md has the
#: numbers); only the fit's last bits depend on the choice, the filter and the search keep
#: XLA's defaults.  `fit_joints` itself is jitted plainly: JAX takes compiler options only
#: on a top-level jit, and it may be called inside another (jit, vmap, grad).
COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}


@functools.cache
def _compiled_fit():
    """`fit_joints`' function jitted with `COMPILER_OPTIONS`, or plainly where this XLA
    does not know them (an older jaxlib, another backend).  Built once, on first use."""
    try:
        jax.jit(lambda x: x + 1.0, compiler_options=COMPILER_OPTIONS).lower(1.0).compile()
        options = COMPILER_OPTIONS
    except Exception:  # noqa: BLE001 - XLA's error for an unknown option has no stable type
        options = None
    return jax.jit(_fit_joints, static_argnames=("config",), compiler_options=options)


def _fit_joints(
    joints,
    points2d,
    weight,
    camera,
    config: ImageFitConfig = ImageFitConfig(),
    foot_height=WorldParams().foot_height,
    frames=None,
):
    """The joints (T,15,3) world metres moved to minimise E (module docstring), their
    pelvis and limb lengths held unless ``config.root``; points2d (T,15,2) pixels (NaN
    where missing), weight (T,15) in [0,1]; camera: `Camera`; config static; foot_height
    () m: h, the heel joint's stance height for this body (``root`` only); frames () int:
    only the first frames count, the rest is padding that no term of E touches (it moves
    only with the body's scale and proportions; None: all; `fit` pads to
    `padded_length`).  -> (joints (T,15,3), the body scale s found
    (() 1 without ``root``), E before each step (steps,))."""
    joints = jnp.asarray(joints)
    T = joints.shape[0]
    present = jnp.all(jnp.isfinite(points2d), axis=-1) & jnp.isfinite(weight)
    w = jnp.where(present, weight, 0.0).astype(joints.dtype)
    x = jnp.where(present[..., None], points2d, 0.0).astype(joints.dtype)
    cam = jax.tree_util.tree_map(lambda a: jnp.asarray(a, joints.dtype), camera)
    if config.leg_swap:
        x, w = track_labelling(joints, x, w, cam)
    lengths = jnp.linalg.norm(body.limb_vectors(joints), axis=-1)  # (T,12): the track's body, frame by frame
    root = joints[:, body.PELVIS]
    u0 = _unit(body.limb_vectors(joints))
    sight = lines_of_sight(joints, cam)

    shape = config.root and float(config.lengths_sd) > 0.0

    def placed(p):  # (joints, lengths, pelvis) of the unknowns p = (u, r, log s, ρ)
        u, r, log_s, rho = p
        ratios = jnp.concatenate([jnp.zeros((1,), rho.dtype), rho])[jnp.asarray(LENGTH_RATIO)]
        ell, pelvis = lengths * jnp.exp(log_s + ratios), root + r
        return body.forward(_unit(u).reshape(T, 36), ell, pelvis), ell, pelvis

    def objective(p):
        J, ell, pelvis = placed(p)
        e = energy(p[0], u0, sight, ell, pelvis, x, w, cam, config, frames)
        if not config.root:
            return e
        return e + root_energy(p[1], p[2], J, foot_height, config, p[3] if shape else None, frames)

    p0 = (u0, jnp.zeros_like(root), jnp.zeros((), joints.dtype), jnp.zeros((N_RATIOS,), joints.dtype))
    n_free = 4 if shape else 3 if config.root else 1  # the directions always, the root and scale, then ρ
    free, values = descent.descend(
        lambda q: objective(q + p0[n_free:]), p0[:n_free], optax.adam(config.lr), int(config.steps)
    )
    p = free + p0[n_free:]
    return placed(p)[0], jnp.exp(p[2]), values


fit_joints = jax.jit(_fit_joints, static_argnames=("config",))


def fit(
    result: WorldResult, points2d, weight, camera, config: ImageFitConfig = ImageFitConfig(), wp=WorldParams()
) -> WorldResult:
    """`world.track`'s result with its joints fitted to the keypoints it tracked
    (`fit_joints`; the same points2d (T,15,2), weight (T,15) and camera; wp: the
    `WorldParams` tracked with, for the heel's stance height).  With ``config.root`` its
    root, lengths (scale and proportions) and scale (the track's times s) are the fit's;
    heading, posture estimates and every other field are the track's.  -> WorldResult."""
    config = config.validate()
    J = np.asarray(result.joints)
    pts = np.asarray(points2d, float)
    w = np.asarray(weight, float)
    if pts.shape != J.shape[:1] + (body.N_JOINTS, 2) or w.shape != J.shape[:2]:
        raise ValueError(
            f"points2d, weight: expected shapes {J.shape[:1] + (body.N_JOINTS, 2)} and {J.shape[:2]} "
            f"(the track's frames), got {pts.shape} and {w.shape}"
        )
    if int(config.steps) == 0:
        return result
    T = J.shape[0]
    pad = padded_length(T) - T  # padding frames: the last one repeated, with no keypoints
    joints, s, _ = _compiled_fit()(
        np.concatenate([J, np.repeat(J[-1:], pad, axis=0)]),
        np.concatenate([pts, np.full((pad,) + pts.shape[1:], np.nan)]),
        np.concatenate([w, np.zeros((pad,) + w.shape[1:])]),
        camera,
        config,
        float(wp.foot_height) * float(result.scale),
        T,
    )
    joints, s = np.asarray(joints[:T], J.dtype), float(s)
    if not config.root:
        return result._replace(joints=joints)
    # the fit multiplies every frame's lengths by the same s·exp(ρ): its ratio at frame 0
    ratio = np.linalg.norm(body.limb_vectors(joints[0]), axis=-1) / np.linalg.norm(body.limb_vectors(J[0]), axis=-1)
    return result._replace(
        joints=joints,
        root=joints[:, body.PELVIS],
        lengths=np.asarray(result.lengths) * ratio,
        scale=float(result.scale) * s,
    )
