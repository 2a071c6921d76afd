"""A small synthetic walker: plausible walking stick figures with per-subject variation.

It is a test fixture and the demo's fallback when no motion-capture data is found, not a
substitute for real data.  Each subject has its own limb lengths, cadence, speed and
swing amplitudes; each trial adds cycle-to-cycle jitter and a little sensor-like noise.
Joints are generated directly in the performance frame (fig. 4.2) (x′ forward, y′ up,
z′ from the left hip to the right hip), with cycles starting at a maximum of the
thigh angle with the left leg behind, as the cycle segmentation of §4.1.2 expects.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from aspace_jax.core import body
from aspace_jax.io.mocap import Motion
from aspace_jax.io.mocap.frames import to_performance_frame

# Reference limb lengths (m) of an adult: hip, torso, shoulder, neck, thigh, leg, arm, forearm
_BASE = dict(hip=0.22, torso=0.52, shoulder=0.36, neck=0.22, thigh=0.44, leg=0.43, arm=0.29, forearm=0.27)


class Gait(NamedTuple):
    """Per-subject gait parameters."""

    scale: float  # body size factor on every limb length
    cycle_s: float  # duration of one walking cycle (s)
    speed: float  # forward speed (m/s)
    hip_amp: float  # thigh swing amplitude (rad)
    knee_amp: float  # peak knee flexion in swing (rad)
    arm_amp: float  # arm swing amplitude (rad)
    elbow: float  # mean elbow flexion (rad)
    lean: float  # forward torso lean (rad)
    sway: float  # lateral pelvis sway (m)


def subject_gait(rng: np.random.Generator) -> Gait:
    """Draw one subject's gait parameters."""
    scale = rng.uniform(0.9, 1.1)
    cycle_s = rng.uniform(0.95, 1.2)
    return Gait(
        scale=scale,
        cycle_s=cycle_s,
        speed=scale * rng.uniform(1.1, 1.5) / cycle_s,
        hip_amp=rng.uniform(0.35, 0.5),
        knee_amp=rng.uniform(0.9, 1.2),
        arm_amp=rng.uniform(0.2, 0.45),
        elbow=rng.uniform(0.15, 0.5),
        lean=rng.uniform(0.0, 0.12),
        sway=rng.uniform(0.01, 0.03),
    )


def _unit(theta_fwd, theta_side=0.0):
    """Unit vector hanging down, rotated forward (towards x′) by theta_fwd and sideways
    (towards z′) by theta_side."""
    return np.stack(
        [
            np.sin(theta_fwd) * np.cos(theta_side),
            -np.cos(theta_fwd) * np.cos(theta_side),
            np.sin(theta_side) * np.ones_like(theta_fwd),
        ],
        axis=-1,
    )


def joints_from_phase(phase, t, g: Gait, lengths: dict, rng: np.random.Generator | None = None):
    """Joint positions (T,15,3) for gait phases ``phase`` (T,) in cycles and times t (T,) s."""
    w = 2 * np.pi * phase
    T = len(phase)
    J = np.zeros((T, body.N_JOINTS, 3))
    pelvis = np.stack(
        [g.speed * t, 0.0 * t + (lengths["thigh"] + lengths["leg"]) * 0.97 + 0.02 * np.cos(2 * w), g.sway * np.sin(w)],
        axis=-1,
    )
    # thighs: left maximally behind at phase 0 (thigh_angle maximum), right in front
    th_l = -g.hip_amp * np.cos(w) + 0.05
    th_r = g.hip_amp * np.cos(w) + 0.05
    # knee flexes mostly during swing (the leg moving forward)
    kn_l = 0.1 + g.knee_amp * np.clip(np.sin(w - 0.3), 0, None) ** 2
    kn_r = 0.1 + g.knee_amp * np.clip(np.sin(w + np.pi - 0.3), 0, None) ** 2
    # arms swing opposite to the same-side leg
    ar_l = g.arm_amp * np.cos(w)
    ar_r = -g.arm_amp * np.cos(w)
    up = np.stack([np.sin(g.lean) + 0 * t, np.cos(g.lean) + 0 * t, 0 * t], axis=-1)
    zax = np.array([0.0, 0.0, 1.0])
    J[:, body.PELVIS] = pelvis
    J[:, body.L_HIP] = pelvis - 0.5 * lengths["hip"] * zax
    J[:, body.R_HIP] = pelvis + 0.5 * lengths["hip"] * zax
    J[:, body.NECK] = pelvis + lengths["torso"] * up
    J[:, body.HEAD] = J[:, body.NECK] + lengths["neck"] * up
    J[:, body.L_SHOULDER] = J[:, body.NECK] - 0.5 * lengths["shoulder"] * zax
    J[:, body.R_SHOULDER] = J[:, body.NECK] + 0.5 * lengths["shoulder"] * zax
    J[:, body.L_KNEE] = J[:, body.L_HIP] + lengths["thigh"] * _unit(th_l, -0.02)
    J[:, body.R_KNEE] = J[:, body.R_HIP] + lengths["thigh"] * _unit(th_r, 0.02)
    J[:, body.L_HEEL] = J[:, body.L_KNEE] + lengths["leg"] * _unit(th_l - kn_l)
    J[:, body.R_HEEL] = J[:, body.R_KNEE] + lengths["leg"] * _unit(th_r - kn_r)
    J[:, body.L_ELBOW] = J[:, body.L_SHOULDER] + lengths["arm"] * _unit(ar_l, -0.08)
    J[:, body.R_ELBOW] = J[:, body.R_SHOULDER] + lengths["arm"] * _unit(ar_r, 0.08)
    J[:, body.L_WRIST] = J[:, body.L_ELBOW] + lengths["forearm"] * _unit(ar_l + g.elbow + 0.3 * ar_l, -0.05)
    J[:, body.R_WRIST] = J[:, body.R_ELBOW] + lengths["forearm"] * _unit(ar_r + g.elbow + 0.3 * ar_r, 0.05)
    if rng is not None:
        J = J + rng.normal(scale=0.002, size=J.shape)
    # as in the thesis, pelvis and neck are the midpoints of the hips and shoulders
    J[:, body.PELVIS] = 0.5 * (J[:, body.L_HIP] + J[:, body.R_HIP])
    J[:, body.NECK] = 0.5 * (J[:, body.L_SHOULDER] + J[:, body.R_SHOULDER])
    return J


def walker(seed: int = 0, n_subjects: int = 3, n_cycles: int = 4, fps: float = 120.0, trials_per_subject: int = 1):
    """Synthetic walking trials.  -> list of ``aspace_jax.io.mocap.Motion`` (joints (T,15,3) m
    in the performance frame), ``n_subjects × trials_per_subject`` of them, each with
    ``n_cycles`` full cycles plus a little margin before and after; names are
    ``"synthetic_<subject>_<trial>"``."""

    rng = np.random.default_rng(seed)
    motions = []
    for s in range(n_subjects):
        g = subject_gait(rng)
        lengths = {k: v * g.scale * rng.uniform(0.96, 1.04) for k, v in _BASE.items()}
        for tr in range(trials_per_subject):
            # cycle-to-cycle jitter in duration; start and end a quarter cycle outside so
            # the segmentation finds n_cycles complete cycles
            durations = g.cycle_s * rng.uniform(0.95, 1.05, size=n_cycles + 2)
            edges = np.concatenate([[0.0], np.cumsum(durations)])
            t_end = edges[-1] - 0.75 * durations[-1]
            t = np.arange(0.75 * durations[0], t_end, 1.0 / fps)
            phase = np.interp(t, edges, np.arange(len(edges)))
            J = joints_from_phase(phase, t, g, lengths, rng)
            J = np.asarray(to_performance_frame(J))
            motions.append(Motion(joints=J, fps=float(fps), name=f"synthetic_{s:02d}_{tr:02d}", source="synthetic"))
    return motions
