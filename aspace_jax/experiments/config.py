"""Experiment configurations: TOML files in ``configs/``, read into typed, frozen structures.

Every parameter of an experiment lives in its file: data selection and split, aSpace and model sizes, tracker
settings, runs, seed, views and joint sets. Each table of the file is a section structure of `sections` (`Experiment`,
`Data`, `Model`, `Tracker`, `Eval`, `Gait`, `GaitData`, `Sync`, `Learn`) and each ``experiment.kind`` reads one
top-level structure of the sections it uses (`KINDS`: `TrackingConfig`, `LearnConfig`, `GaitConfig`, `SyncConfig`,
`KeypointsConfig`). `load` / `validate` check a file against the structure's own field annotations
(`files.parse_table`, the project's one typed-TOML check): an unknown section or key, a wrong type, a missing
required key and a value out of range (a field's ``min``, a ``Literal``'s choices) are ``ValueError`` naming the
file and the key (``configs/x.toml: key 'eval.runs' ...``).

A ``[quick]`` table overrides values for the reduced end-to-end check (``--quick``), section by section
(``[quick.eval] runs = 2``); `apply_quick` gives the config with them.

Conventions where TOML has no null: ``model.max_disparity = 0`` and ``sync.max_disparity = 0`` mean the
synchroniser's default (unbounded, `sync`); ``files.test_cycles = 0`` means the catalogue's own cycle count of a
named test sequence; ``files.frames = 0`` means every frame of it (a positive value keeps the first ``frames``
frames, for quick runs); ``tracker.params_file = ""`` means the [tracker] values of α, γ, k, noise_scale (else a
TOML file of `aspace-jax fit-params`, relative to the working directory, replaces them).
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

from aspace_jax.core import body
from aspace_jax.core.files import parse_table, read_toml
from aspace_jax.experiments.sections import (  # noqa: F401  (the sections are part of this module's API)
    NESTED_SECTIONS,
    ActionsData,
    ActionsModel,
    ActionsTracker,
    Adapt,
    Data,
    Eval,
    Experiment,
    Gait,
    GaitData,
    Holdout,
    KeypointsCamera,
    KeypointsData,
    KeypointsEval,
    KeypointsTracker,
    Learn,
    LosoData,
    Model,
    Nested,
    Person,
    Reduction,
    Resampling,
    Sync,
    Tracker,
    Variant,
    View,
    table_field,
)

# ----------------------------------------------------------------------------- experiment kinds


@dataclass(frozen=True)
class ExperimentConfig:
    """What every kind has: [experiment] and the checked [quick] overrides (section -> key -> value, read-only)."""

    experiment: Experiment
    quick: Mapping[str, Mapping[str, object]] = field(default_factory=lambda: MappingProxyType({}))

    def check(self, source: str = "config") -> "ExperimentConfig":
        """Checks across sections.  -> self, or ValueError naming the key."""
        return self


@dataclass(frozen=True)
class TrackingConfig(ExperimentConfig):
    """A trained model tracking test sequences: Table 6.3, figs. 6.4-6.7."""

    data: Data = table_field(Data)
    model: Model = table_field(Model)
    tracker: Tracker = table_field(Tracker)
    eval: Eval = table_field(Eval)

    def check(self, source: str = "config") -> "TrackingConfig":

        def bad(key, msg):
            raise ValueError(f"{source}: key '{key}' {msg}")

        if self.data.frames and self.data.frames <= self.model.d:
            bad("data.frames", f"must be 0 (all) or more than model.d={self.model.d}, got {self.data.frames}")
        if self.model.b < self.tracker.b_filt:
            bad("tracker.b_filt", f"must be <= model.b={self.model.b}, got {self.tracker.b_filt}")
        for js in self.eval.joint_sets:
            try:
                body.parse_joint_set(js)
            except ValueError as exc:
                bad("eval.joint_sets", f"has an unknown joint set {js!r} ({exc})")
        return self


@dataclass(frozen=True)
class LearnConfig(TrackingConfig):
    """Tracking with parameters learnt by gradient descent (learnt_vs_thesis)."""

    learn: Learn = table_field(Learn)


@dataclass(frozen=True)
class LosoConfig(TrackingConfig):
    """Leave-one-subject-out tracking: train on every other subject, track the one left out."""

    data: LosoData = table_field(LosoData)
    adapt: Adapt = table_field(Adapt)
    person: Person = table_field(Person)


@dataclass(frozen=True)
class LosoFitConfig(LosoConfig):
    """Leave-one-subject-out with tracker parameters learnt on each fold's training
    subjects ([learn]) and kept only where they track held-out training subjects better
    ([holdout]).  The fit is Adam alone: [learn] refine_steps and refine_lr are not used."""

    learn: Learn = table_field(Learn)
    holdout: Holdout = table_field(Holdout)

    def check(self, source: str = "config") -> "LosoFitConfig":
        super().check(source)
        # the cells compare parameter sets, each tracked by the model alone: a ceiling cell
        # would be scored as if the fit had found the person's offset
        if self.person.ceiling:
            raise ValueError(f"{source}: key 'person.ceiling' must be false for a loso_fit experiment")
        if self.holdout.frames and self.holdout.frames <= self.model.d:
            raise ValueError(
                f"{source}: key 'holdout.frames' must be 0 (all) or more than model.d={self.model.d}, "
                f"got {self.holdout.frames}"
            )
        return self


@dataclass(frozen=True)
class NestedLosoConfig(LosoConfig):
    """Leave-one-subject-out with the hyper-parameters of each fold chosen by an inner
    leave-one-subject-out on its training subjects alone ([nested])."""

    nested: Nested = table_field(Nested)

    def check(self, source: str = "config") -> "NestedLosoConfig":
        super().check(source)
        if not self.nested.candidates:
            raise ValueError(f"{source}: key 'nested.candidates' must name at least one candidate table")
        for name in self.nested.candidates:
            d = candidate(self, name, source).model.d
            if self.nested.frames and self.nested.frames <= d:
                where = "model.d" if d == self.model.d else f"nested.candidates.{name}.model.d"
                raise ValueError(
                    f"{source}: key 'nested.frames' must be 0 (all) or more than {where}={d}, got {self.nested.frames}"
                )
        return self


#: keys a nested candidate may not set: what the folds, the cells and the inner folds'
#: pace are built from comes from the config itself, so a candidate's value would be
#: scored as the config's
NESTED_FIXED = {
    "model": ("pace", "mirror", "bs"),
    "tracker": ("variants", "particle_counts"),
    "person": ("ceiling",),
}


def candidate(cfg: NestedLosoConfig, name: str, source: str = "config") -> LosoConfig:
    """The config with nested candidate ``name``'s overrides applied (checked like a file:
    a section outside `NESTED_SECTIONS`, a key of `NESTED_FIXED`, an unknown key, a wrong
    type are ValueError naming ``nested.candidates.NAME...``); the result has no
    candidates and no [quick] of its own (a candidate's value wins over [quick]'s)."""
    where = f"nested.candidates.{name}"
    tables = {}
    for section, vals in cfg.nested.candidates[name].items():
        key = f"{where}.{section}"
        if section not in NESTED_SECTIONS:
            raise ValueError(
                f"{source}: key '{key}': a candidate sets only {list(NESTED_SECTIONS)} "
                "(what the model and the tracker do, not what is scored)"
            )
        if not isinstance(vals, Mapping):
            raise ValueError(f"{source}: key '{key}' must be a table, got {type(vals).__name__} {vals!r}")
        fixed = sorted(set(vals) & set(NESTED_FIXED.get(section, ())))
        if fixed:
            raise ValueError(
                f"{source}: key '{key}.{fixed[0]}': a candidate may not set {section}.{fixed[0]} "
                "(the folds, cells and pace are the config's own)"
            )
        # the read-only table holds lists as tuples; a file's list is a list
        tables[section] = {k: list(v) if isinstance(v, tuple) else v for k, v in vals.items()}
    fields_ = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(LosoConfig)}
    base = LosoConfig(**dict(fields_, quick=MappingProxyType({})))
    return _replace(base, _overrides(base, tables, source, where), f"{source} [{where}]")


@dataclass(frozen=True)
class GaitConfig(ExperimentConfig):
    """Gait identification (Tables 6.1, 6.2)."""

    data: GaitData = table_field(GaitData)
    gait: Gait = table_field(Gait)


@dataclass(frozen=True)
class KeypointsConfig(ExperimentConfig):
    """Tracking from 2D keypoint files with no ground truth (`world.track`), scored
    against the motion capture they were made from; [person] as the LOSO's (no ceiling)."""

    data: KeypointsData = table_field(KeypointsData)
    model: Model = table_field(Model)
    tracker: KeypointsTracker = table_field(KeypointsTracker)
    camera: KeypointsCamera = table_field(KeypointsCamera)
    eval: KeypointsEval = table_field(KeypointsEval)
    person: Person = table_field(Person)

    def check(self, source: str = "config") -> "KeypointsConfig":
        if self.model.b < self.tracker.b_filt:
            raise ValueError(
                f"{source}: key 'tracker.b_filt' must be <= model.b={self.model.b}, got {self.tracker.b_filt}"
            )
        bad = [v for v in self.tracker.variants if v not in ("pft", "npft")]
        if bad:
            raise ValueError(
                f"{source}: key 'tracker.variants' must hold only 'pft' and 'npft' (the world "
                f"tracker's proposals), got {bad}"
            )
        if self.person.ceiling:
            raise ValueError(f"{source}: key 'person.ceiling': the keypoint harness has none, expected false")
        return self


@dataclass(frozen=True)
class ActionsConfig(ExperimentConfig):
    """Several actions in one aSpace, recognition, playback rates, "not my action" flags."""

    data: ActionsData = table_field(ActionsData)
    model: ActionsModel = table_field(ActionsModel)
    tracker: ActionsTracker = table_field(ActionsTracker)
    eval: Eval = table_field(Eval)

    def check(self, source: str = "config") -> "ActionsConfig":
        if len(self.data.transition) != 2:
            raise ValueError(
                f"{source}: key 'data.transition' must name two sequences (before, after), "
                f"got {list(self.data.transition)}"
            )
        for key, specs in (("data.slow", self.data.slow), ("data.misfit", self.data.misfit)):
            for spec in specs:
                parts = spec.split(":")
                if len(parts) not in (1, 3) or (len(parts) == 3 and not all(p.isdigit() for p in parts[1:])):
                    raise ValueError(
                        f"{source}: key '{key}' holds {spec!r}; expected a trial id or 'trial:start:stop' frames"
                    )
        if self.model.b < self.tracker.b_filt:
            raise ValueError(
                f"{source}: key 'tracker.b_filt' must be <= model.b={self.model.b}, got {self.tracker.b_filt}"
            )
        return self


@dataclass(frozen=True)
class SyncConfig(ExperimentConfig):
    """Synchronisation of a training set (fig. 4.11)."""

    sync: Sync = table_field(Sync)


#: experiment.kind -> its structure; the module that runs it is aspace_jax.experiments.<kind>
KINDS: dict[str, type[ExperimentConfig]] = {
    "sync_4_11": SyncConfig,
    "table_6_1_2": GaitConfig,
    "fig_6_4": TrackingConfig,
    "fig_6_5": TrackingConfig,
    "table_6_3": TrackingConfig,
    "fig_6_6_7": TrackingConfig,
    "learnt_vs_thesis": LearnConfig,
    "loso": LosoConfig,
    "loso_nested": NestedLosoConfig,
    "loso_fit": LosoFitConfig,
    "keypoints": KeypointsConfig,
    "actions": ActionsConfig,
}


# ----------------------------------------------------------------------------- the loader


def _overrides(cfg: ExperimentConfig, tables, source: str, where: str) -> dict:
    """Checked override tables {section: {key: value}} (a [quick] table, `override`);
    every section of the kind but [experiment] may be overridden."""
    if not isinstance(tables, dict):
        raise ValueError(f"{source}: key '{where}' must be a table")
    hints = typing.get_type_hints(type(cfg))
    sections = {f.name: hints[f.name] for f in dataclasses.fields(cfg) if f.name not in ("experiment", "quick")}
    out = {}
    for name, vals in tables.items():
        key = f"{where}.{name}" if where else name
        if name not in sections:
            raise ValueError(f"{source}: unknown key '{key}'; expected tables {list(sections)}")
        out[name] = MappingProxyType(parse_table(sections[name], vals, source, key, partial=True))
    return out


def _replace(cfg: ExperimentConfig, tables: Mapping, source: str):
    """cfg with checked override tables applied, the cross-section checks run again."""
    new = {name: dataclasses.replace(getattr(cfg, name), **vals) for name, vals in tables.items()}
    return dataclasses.replace(cfg, **new).check(source)


def validate(raw: dict, source: str = "config") -> ExperimentConfig:
    """A parsed TOML document -> the typed config of its ``experiment.kind`` (`KINDS`),
    defaults filled; its [quick] table is checked too.  ValueError naming the key."""
    if not isinstance(raw, dict):
        raise ValueError(f"{source}: expected a table at the top level")
    exp = parse_table(Experiment, raw.get("experiment", {}), source, "experiment")
    cls = KINDS.get(exp.kind)
    if cls is None:
        raise ValueError(f"{source}: key 'experiment.kind' must be one of {sorted(KINDS)}, got {exp.kind!r}")
    body = {k: v for k, v in raw.items() if k != "quick"}
    cfg = parse_table(cls, body, source).check(source)
    quick = _overrides(cfg, raw.get("quick", {}), source, "quick")
    _replace(cfg, quick, f"{source} [quick]")
    return dataclasses.replace(cfg, quick=MappingProxyType(quick))


def load(path) -> ExperimentConfig:
    """Read and check an experiment config (TOML).  -> its typed config (`validate`)."""
    path = Path(path)
    return validate(read_toml(path, "config"), str(path))


def apply_quick(cfg: ExperimentConfig) -> ExperimentConfig:
    """The config with its ``[quick]`` overrides applied (and none left)."""
    return dataclasses.replace(_replace(cfg, cfg.quick, f"{cfg.experiment.name} [quick]"), quick=MappingProxyType({}))


def override(cfg: ExperimentConfig, **sections) -> ExperimentConfig:
    """A copy of ``cfg`` with some values replaced, e.g. ``override(cfg, eval={"runs": 2})``;
    checked like a file (unknown keys, types, ranges).  Used by tests to shrink a run."""
    return _replace(cfg, _overrides(cfg, sections, "override", ""), "override")


def to_dict(cfg: ExperimentConfig) -> dict:
    """The config as run, {section: {key: value}} without [quick] (config.json)."""
    return {f.name: _plain(getattr(cfg, f.name)) for f in dataclasses.fields(cfg) if f.name != "quick"}


def _plain(value):
    """A section as plain dicts (its read-only tables, e.g. [nested] candidates, too)."""
    if dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    return value
