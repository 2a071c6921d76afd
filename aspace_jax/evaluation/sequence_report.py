"""The report of one tracked test sequence, as ``aspace-jax track --json`` and the demo
give it: `protocol.track_test_sequence`'s row with the trial, seed and timings, the
joints scored, the action posterior of a model of several actions and the motion
prior's fit (`misfit.check`)."""

from __future__ import annotations

import jax
import numpy as np

from aspace_jax.core import body
from aspace_jax.evaluation import misfit
from aspace_jax.evaluation.protocol import for_model, track_test_sequence
from aspace_jax.tracker import TrackerConfig, TrackerParams
from aspace_jax.tuning.refine import RefineConfig


def tracker_config(model, variant: str, particles: int, rates=(1.0,)):
    """The TrackerConfig of ``variant``'s defaults with N = ``particles``, the model's d
    and the playback ``rates``.  The PFT of a model of several actions filters all its
    b directions (its first ones are the first action's alone, `protocol.for_model`)."""

    return for_model(TrackerConfig.defaults(variant, n_particles=particles, d=int(model.d), rates=tuple(rates)), model)


def track_report(
    model,
    seq,
    view: str,
    joints: str,
    variant: str,
    particles: int,
    runs: int,
    seed: int,
    params=None,
    refine_steps: int = 0,
    refine_lr: float = 0.02,
    adapt=None,
    rates=(1.0,),
    person=None,
) -> tuple[dict, object]:
    """`protocol.track_test_sequence` with the default config of ``variant`` at playback
    ``rates`` (`tracker_config`), thesis parameters unless ``params`` -> (report dict,
    TrackResult): the run's row plus trial, seed, ms_per_frame and compile_s, and always
    joints_scored / joints_missing (the joints eq. 6.1 scores, and those the ground
    truth lacks) and resampled_from_fps (the file's rate when it was resampled to the
    model's, else None).  ValueError for particles or runs below 1, refine_steps below
    0 or a refine_lr that is not positive."""

    if particles < 1 or runs < 1:
        raise ValueError(f"particles and runs must be positive, got {particles} and {runs}")
    if refine_steps < 0 or not refine_lr > 0:
        raise ValueError(f"refine_steps must be >= 0 and refine_lr positive, got {refine_steps} and {refine_lr}")
    config = tracker_config(model, variant, particles, rates)
    run = track_test_sequence(
        model,
        seq,
        view,
        joints,
        config,
        params if params is not None else TrackerParams.defaults(),
        seed=seed,
        runs=runs,
        refine=RefineConfig(steps=int(refine_steps), lr=float(refine_lr)),
        adapt=adapt,
        person=person,
    )
    t = run.timing
    out = dict(
        run.row,
        trial=seq.trial,
        seed=seed,
        ms_per_frame=t["ms_per_frame"],
        compile_s=t["compile_s"] if t["compile_s"] is not None else 0.0,
    )
    # the row has these only when something is missing or resampled (so the experiments'
    # tables of complete CMU data keep their columns); the report always says them
    out.setdefault("joints_scored", list(body.JOINTS))
    out.setdefault("joints_missing", [])
    out.setdefault("resampled_from_fps", None)
    return out, run.result


def action_shares(model, res) -> dict:
    """{action name: mean action posterior over runs and frames} of a model of several
    actions (`StepOutput.action_posterior`, res a TrackResult)."""

    post = np.asarray(res.outputs.action_posterior, float).reshape(-1, model.n_actions)
    return {n: float(v) for n, v in zip(model.action_names, post.mean(axis=0))}


def tracked_outputs(model, res, rates, person) -> dict:
    """What `track_report`'s dict gains from the run's outputs: person (whether the
    person's offset was estimated), rates, with several rates mean_rate (the mean rate
    followed), with several actions action_posterior (`action_shares`)."""

    out = {"person": person is not None, "rates": list(rates)}
    if len(rates) > 1:
        out["mean_rate"] = float(np.mean(res.outputs.rate))
    if model.n_actions > 1:
        out["action_posterior"] = action_shares(model, res)
    return out


def prior_fit(model, res, fps: float, view: str, joints: str, seed: int, variant: str, particles: int, rates, params):
    """The motion prior's fit to a tracked sequence (`misfit.check`: reference runs on
    the model's mean performance in the same cell, key ``PRNGKey(seed)``, the config of
    `tracker_config`), or None for a model without limb lengths (`ActionModel.lengths`,
    trained before they were stored), whose fit cannot be checked."""

    if model.lengths is None:
        return None
    return misfit.check(
        jax.random.PRNGKey(int(seed)),
        model,
        res,
        fps,
        view,
        body.parse_joint_set(joints),
        tracker_config(model, variant, particles, rates),
        params,
    )
