"""The tables of an experiment config: one frozen structure per TOML section ([experiment],
[data], [model], [tracker], [eval], [person], [nested], ...), each field typed and ranged
for `files.parse_table`.  The experiment kinds that combine them, and the loader, are
`aspace_jax.experiments.config`."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Literal

from aspace_jax.core.body import N_PARAMS
from aspace_jax.core.files import toml_key

Variant = Literal["pft", "npft", "generic"]


View = Literal["lateral", "frontal"]


Resampling = Literal["multinomial", "systematic"]


Reduction = Literal["sum", "mean"]


#: an aSpace has at most as many dimensions as a posture has coordinates
_DIMS = {"max": N_PARAMS, "why": f"an aSpace has at most the {N_PARAMS} direction cosines of a posture"}


def table_field(cls):
    """A section field of a top-level structure: the section's defaults when the table is absent."""
    return field(default_factory=cls)


@dataclass(frozen=True)
class Experiment:
    """[experiment]: which module runs (``kind``, a key of `KINDS`), its output name and seed."""

    name: str = toml_key()
    kind: str = toml_key()
    seed: int = 0
    description: str = ""


@dataclass(frozen=True)
class Data:
    """[data] of the tracking experiments: the training split and the test sequences."""

    action: str = "walk"
    train_split: str = "train"
    tests: tuple[str, ...] = toml_key(("S1", "S2"), nonempty=True)
    test_cycles: int = toml_key(0, min=0)
    frames: int = toml_key(0, min=0)


@dataclass(frozen=True)
class LosoData:
    """[data] of leave-one-subject-out: the subjects left out in turn (empty: all with complete straight
    cycles of ``action``), frames tracked per trial; files: more people, a motion file each, left out too."""

    action: str = "walk"
    subjects: tuple[str, ...] = ()
    frames: int = toml_key(0, min=0)
    files: tuple[str, ...] = ()


@dataclass(frozen=True)
class GaitData:
    """[data] of gait identification: the catalogue's walks (all, or only straight ones)."""

    action: Literal["walk"] = "walk"
    straight: bool = True


@dataclass(frozen=True)
class Model:
    """[model]: the action model Γ (§4.4), b aSpace dims (``bs`` for a sweep over b), d history."""

    b: int = toml_key(5, min=1, **_DIMS)
    d: int = toml_key(10, min=3)  # the tracker's history needs two estimates
    max_disparity: int = toml_key(0, min=0)
    mu: float = toml_key(0.01, min=0)
    bs: tuple[int, ...] = toml_key(tuple(range(3, 13)), min=1, nonempty=True, **_DIMS)
    mirror: bool = False  # train on the cycles' left-right mirror images too (`mocap.mirror`)
    # F, the frames of Ψ̄ (its pace): the longest training cycle, or the median one (the
    # population's typical pace, when the training walks differ in pace)
    pace: Literal["longest", "median"] = "longest"


@dataclass(frozen=True)
class Tracker:
    """[tracker]: `TrackerConfig` (N, b_filt, rounds, resampling, reduction) and `TrackerParams` values."""

    particles: int = toml_key(500, min=1)
    particle_counts: tuple[int, ...] = toml_key((100, 500, 1000, 5000, 10000), min=1, nonempty=True)
    alpha: float = 30.0
    gamma: float = 80.0
    k: float = 3.0
    noise_scale: float = 1.0
    b_filt: int = toml_key(3, min=0)
    max_rounds: int = toml_key(8, min=1)  # the redraws' bound (`TrackerConfig`), and what a
    fallback: Literal["nearest", "keep"] = "nearest"  # slot they could not fill holds
    resampling: Resampling = "multinomial"
    reduction: Reduction = "sum"  # eq. 5.10 over the observed points: summed or averaged
    variants: tuple[Variant, ...] = toml_key(("pft", "npft"), nonempty=True)
    params_file: str = ""


@dataclass(frozen=True)
class Eval:
    """[eval]: runs per cell, the views and joint sets of the 2D evidence, the timing pass."""

    runs: int = toml_key(30, min=1)
    views: tuple[View, ...] = toml_key(("lateral", "frontal"), nonempty=True)
    joint_sets: tuple[str, ...] = toml_key(("all", "3"), nonempty=True)
    timing_pass: bool = True


@dataclass(frozen=True)
class Gait:
    """[gait]: gait identification (§6.2), b aSpace dims, d-posture subsequences."""

    b: int = toml_key(10, min=1, **_DIMS)
    d: int = toml_key(10, min=1)
    repeats: int = toml_key(10, min=1)
    alpha: float = 30.0


@dataclass(frozen=True)
class Sync:
    """[sync]: synchronisation of a training set (§4.3) and its timing repeats."""

    action: str = "walk"
    b: int = toml_key(16, min=1, **_DIMS)
    max_disparity: int = toml_key(0, min=0)
    mu: float = toml_key(0.01, min=0)
    timing_repeats: int = toml_key(5, min=1)


@dataclass(frozen=True)
class Learn:
    """[learn]: the optax fit of the tracker parameters and the post-hoc refinement."""

    steps: int = toml_key(60, min=0)
    learning_rate: float = 0.05
    particles: int = toml_key(200, min=1)
    train_frames: int = toml_key(120, min=1)
    objective: str = "reprojection"
    params: tuple[str, ...] = ("alpha", "noise_scale")
    windows: int = toml_key(12, min=1)
    refine_steps: int = toml_key(10, min=0)
    refine_lr: float = 0.02


@dataclass(frozen=True)
class Adapt:
    """[adapt]: online subject calibration (`calibration.AdaptConfig`; steps = 0: off)."""

    chunk: int = toml_key(20, min=1)
    steps: int = toml_key(0, min=0)
    lr: float = toml_key(0.02, min=0)
    prior_std: float = toml_key(0.1, min=0)
    symmetric: bool = False


@dataclass(frozen=True)
class Person:
    """[person]: the person's static posture offset as an unknown of the tracker
    (`person`; estimate = false: off).  Cells whose joint set observes at least
    min_points joints track with the offset-free model at b_observed dimensions and
    estimate the offset (`person.PersonConfig`: obs_std, prior_scale, in_span; the
    prior's shrinkage and its target, `population.prior_cov`); cells with fewer points keep the plain model at model.b.
    many_points (0: off): cells observing at least that many joints track at b_many
    dimensions instead of b_observed, since more points constrain more directions.
    ceiling: also track the PFT with the person's true mean offset given (the ceiling
    of any offset estimate; it needs the 3D truth)."""

    estimate: bool = False
    obs_std: float = toml_key(0.1, min=0)
    prior_scale: float = toml_key(1.0, min=0)
    shrinkage: float = toml_key(0.5, min=0, max=1)
    prior_target: Literal["identity", "mirror"] = "identity"  # population.TARGETS
    in_span: bool = True
    min_points: int = toml_key(3, min=1, max=15)  # person.MIN_POINTS
    b_observed: int = toml_key(5, min=1, **_DIMS)
    many_points: int = toml_key(0, min=0, max=15)
    b_many: int = toml_key(15, min=1, **_DIMS)
    ceiling: bool = False


#: the sections a nested candidate may set: what the model and the tracker do, not what is scored
NESTED_SECTIONS = ("model", "tracker", "adapt", "person")


@dataclass(frozen=True)
class Nested:
    """[nested]: hyper-parameters chosen by nested leave-one-subject-out.  candidates:
    named override tables (``[nested.candidates.NAME]`` with ``person = {obs_std = 0.1}``
    and the like, of the sections `NESTED_SECTIONS`; an empty table is the config as it
    is); each subject left out gets, per joint set, the candidate with the lowest mean
    error over the inner folds of its training subjects.  runs, frames and variant: how
    an inner fold scores (runs per cell, the first frames of the inner subject's longest
    trial, 0 = all of it; the variant tracked)."""

    candidates: Mapping[str, Mapping[str, object]] = field(default_factory=lambda: MappingProxyType({}))
    runs: int = toml_key(1, min=1)
    frames: int = toml_key(240, min=0)
    variant: Variant = "pft"


@dataclass(frozen=True)
class Holdout:
    """[holdout]: how a leave-one-subject-out fold judges parameters learnt on its training
    subjects (loso_fit): ``subjects`` of them are held out of the fit, and the learnt
    parameters are kept only if they track those people better than the defaults (PFT,
    ``runs`` runs per cell, the first ``frames`` frames of each one's longest trial, 0 =
    all of it, every view and joint set)."""

    subjects: int = toml_key(2, min=1)
    runs: int = toml_key(2, min=1)
    frames: int = toml_key(240, min=0)


@dataclass(frozen=True)
class KeypointsData:
    """[data] of the keypoint harness: the action whose model tracks, its training split, and the sequences
    scored — a catalogue test sequence ("S1") is its catalogued frames, a trial id ("16_17") the whole trial;
    leave_subject_out: each sequence's model trains on the straight cycles of every other subject instead."""

    action: str = "walk"
    train_split: str = "train"
    sequences: tuple[str, ...] = toml_key(("S1", "S2", "16_17", "16_27"), nonempty=True)
    leave_subject_out: bool = False


@dataclass(frozen=True)
class KeypointsCamera:
    """[camera] of the keypoint harness: where the synthetic camera stands and its image.
    distance (m) from the path's middle (lateral) or beyond its end (frontal);
    above_pelvis (m) over the sequence's mean pelvis height; f, width, height pixels
    (principal point at the image centre)."""

    distance: float = toml_key(6.0, min=0.5)
    above_pelvis: float = 0.3
    f: float = toml_key(1000.0, min=1)
    width: int = toml_key(1280, min=1)
    height: int = toml_key(720, min=1)


@dataclass(frozen=True)
class KeypointsEval:
    """[eval] of the keypoint harness: runs (seeds) per cell, the views, the synthetic
    detections (fps from the capture's rate, pixel noise, fraction dropped), the turn
    frames (truth heading, smoothed over ``turn_smooth_s`` s, turning faster than
    ``turn_deg_s``), the second timed call and the ground-truth-root baseline's camera
    (``same``: the keypoint camera carried into the performance frame; ``named``:
    `camera.viewpoint` of that frame at the same distance and height)."""

    runs: int = toml_key(3, min=1)
    views: tuple[View, ...] = toml_key(("lateral", "frontal"), nonempty=True)
    fps: float = toml_key(30.0, min=1)
    noise_px: float = toml_key(2.5, min=0)
    drop: float = toml_key(0.1, min=0, max=0.9, why="a frame needs keypoints")
    turn_deg_s: float = toml_key(20.0, min=0)
    turn_smooth_s: float = toml_key(1.0, min=0)
    timing_pass: bool = True
    baseline_camera: Literal["same", "named"] = "same"


@dataclass(frozen=True)
class KeypointsTracker(Tracker):
    """[tracker] of the keypoint harness plus ``rates`` (`TrackerConfig.rates`; the GT-root baseline keeps 1),
    ``proportions`` (`world.proportions`; false: the model's) and ``image_fit`` (`world.image_fit` afterwards)."""

    rates: tuple[float, ...] = toml_key((1.0,), min=0.1, nonempty=True)
    proportions: bool = True
    image_fit: bool = True


@dataclass(frozen=True)
class ActionsData:
    """[data] of the several-action experiment: the actions of the model (each trained
    on its catalogue training split), the held-out walks and runs, the paces S1 is
    replayed at, the slow walks (``trial:start:stop`` frames, before their stop), the
    walking model's "not my action" sequences, the walk → run transition (a walk
    and a run test sequence joined at their closest postures) and ``synthetic``: also
    the synthetic fast walker (the demo's fallback test walk) with a model of the
    synthetic walkers, against the same walk at the mean performance's pace."""

    actions: tuple[str, ...] = toml_key(("walk", "run"), nonempty=True)
    walks: tuple[str, ...] = toml_key(("S1", "S2"), nonempty=True)
    runs: tuple[str, ...] = toml_key(("R1", "R2"), nonempty=True)
    paces: tuple[float, ...] = toml_key((0.7, 1.3), min=0.2)
    slow: tuple[str, ...] = ("16_33:0:180", "16_34:0:220")
    misfit: tuple[str, ...] = ("16_04:80:380", "16_36")
    transition: tuple[str, ...] = ("S1", "R1")
    synthetic: bool = True


@dataclass(frozen=True)
class ActionsModel:
    """[model] of the several-action experiment: b directions of the first action's own
    PCA, b_other of each later action's residual (`aspace.fit_nested`)."""

    b: int = toml_key(5, min=1, **_DIMS)
    b_other: int = toml_key(5, min=1, **_DIMS)
    d: int = toml_key(10, min=3)
    max_disparity: int = toml_key(0, min=0)
    mu: float = toml_key(0.01, min=0)


@dataclass(frozen=True)
class ActionsTracker(Tracker):
    """[tracker] plus ``rates``, the playback rates of the speed-tolerant match."""

    rates: tuple[float, ...] = toml_key((0.6, 0.8, 1.0, 1.25, 1.6), min=0.1, nonempty=True)
