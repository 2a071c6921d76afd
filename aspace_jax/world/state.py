"""The world tracker's settings and input: the global pose's noise, the floor contact,
the start's spread and the fixed lag (`WorldParams`), and one frame's 2D keypoints
(`WorldObservation`)."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp


class WorldParams(NamedTuple):
    """Settings of the global pose (metres, radians, seconds).

    pos_std: random walk of the pelvis ground position beyond the motion along the
    heading (m/√s); speed_std (m/s/√s); heading_std (rad/√s); turn_std (rad/s/√s);
    foot_height: height of the heel joint above the floor in stance for a body of the
    model's size (m), scaled with the body;
    init_pos_std, init_heading_std, init_speed_std: spread of the particles around the
    initial search's best hypothesis; max_turn: bound of |ω| (rad/s); lag_s: the
    fixed lag of the output (s; `dynamics.lag_frames`): frame t is estimated from the
    evidence up to t + lag_s, 0 gives the filter's own estimate at t; leg_swap: the
    probability that the detector swapped a frame's left and right legs, 0 for none
    (`keypoint_likelihood.weighted_log_lik`); height_sd: the relative standard deviation
    of a height given to the tracker (`search.initial_search` searches the body scale
    within ±2 sd of it under that Gaussian prior, and the estimated proportions keep
    the height within that sd, `proportions.init`; 0 holds the height exactly)."""

    pos_std: float = 0.1
    speed_std: float = 0.5
    heading_std: float = 0.05
    turn_std: float = 4.0
    # the heel joint's height in stance on the CMU training walks
    foot_height: float = 0.08
    init_pos_std: float = 0.05
    init_heading_std: float = 0.05
    init_speed_std: float = 0.5
    max_turn: float = 5.0
    lag_s: float = 0.25
    leg_swap: float = 0.0
    # a tape measure's and the model's heel-to-head mapping's uncertainty together
    height_sd: float = 0.03


class WorldObservation(NamedTuple):
    """2D keypoints of one frame.  points2d (15,2) pixels; weight (15,) confidence in
    [0,1], 0 where missing (NaN points must carry weight 0)."""

    points2d: jnp.ndarray
    weight: jnp.ndarray
