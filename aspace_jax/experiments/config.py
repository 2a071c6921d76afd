"""Experiment configurations: TOML files in ``configs/``, validated on load.

Every parameter of an experiment lives in its file: data selection and split, aSpace and
model sizes, tracker settings, runs, seed, views and joint sets.  A ``[quick]`` table
overrides values for the reduced end-to-end check (``--quick``), section by section
(``[quick.eval] runs = 2``).  Unknown sections, unknown keys, wrong types and values out
of range are errors that name the key (``ValueError``).

Conventions where TOML has no null: ``model.max_disparity = 0`` and
``sync.max_disparity = 0`` mean the synchroniser's default (unbounded, `sync`);
``data.test_cycles = 0`` means the catalogue's own cycle count of a named test
sequence; ``data.frames = 0`` means every frame of it (a positive value keeps the
first ``frames`` frames, for quick runs); ``tracker.params_file = ""`` means the
[tracker] values of α, γ, k, noise_scale (else a TOML file of `aspace-jax fit-params`,
relative to the working directory, replaces them).
"""

from __future__ import annotations

import copy
from pathlib import Path

from aspace_jax.data import read_toml

# section -> key -> (type or tuple of types, default); a list type is written [type]
_NUM = (int, float)
SCHEMA: dict[str, dict[str, tuple]] = {
    "experiment": {
        "name": (str, None),
        "kind": (str, None),
        "seed": (int, 0),
        "description": (str, ""),
    },
    "data": {
        "action": (str, "walk"),
        "train_split": (str, "train"),
        "tests": ([str], ["S1", "S2"]),
        "test_cycles": (int, 0),
        "frames": (int, 0),
        "straight": (bool, True),
    },
    "model": {
        "b": (int, 5),
        "d": (int, 10),
        "max_disparity": (int, 0),
        "mu": (_NUM, 0.01),
        "bs": ([int], list(range(3, 13))),
    },
    "tracker": {
        "particles": (int, 500),
        "particle_counts": ([int], [100, 500, 1000, 5000, 10000]),
        "alpha": (_NUM, 30.0),
        "gamma": (_NUM, 80.0),
        "k": (_NUM, 3.0),
        "noise_scale": (_NUM, 1.0),
        "b_filt": (int, 3),
        "max_rounds": (int, 100),
        "resampling": (str, "multinomial"),
        "variants": ([str], ["pft", "npft"]),
        "params_file": (str, ""),
    },
    "eval": {
        "runs": (int, 30),
        "views": ([str], ["lateral", "frontal"]),
        "joint_sets": ([str], ["all", "3"]),
        "timing_pass": (bool, True),
    },
    "gait": {
        "b": (int, 10),
        "d": (int, 10),
        "repeats": (int, 10),
        "alpha": (_NUM, 30.0),
    },
    "sync": {
        "action": (str, "walk"),
        "b": (int, 16),
        "max_disparity": (int, 0),
        "mu": (_NUM, 0.01),
        "timing_repeats": (int, 5),
    },
    "learn": {
        "steps": (int, 60),
        "learning_rate": (_NUM, 0.05),
        "particles": (int, 200),
        "train_frames": (int, 120),
        "objective": (str, "reprojection"),
        "params": ([str], ["alpha", "noise_scale"]),
        "windows": (int, 12),
        "refine_steps": (int, 10),
        "refine_lr": (_NUM, 0.02),
    },
}
#: sections a [quick] table may override
QUICK_SECTIONS = ("data", "model", "tracker", "eval", "gait", "sync", "learn")

_VARIANTS = ("pft", "npft", "generic")
_VIEWS = ("lateral", "frontal")
_RESAMPLING = ("multinomial", "systematic")


def _check(section: str, key: str, value, spec, source: str):
    typ, _ = spec
    where = f"{source}: key '{section}.{key}'"
    if isinstance(typ, list):
        inner = typ[0]
        if not isinstance(value, list) or not all(isinstance(v, inner) and not isinstance(v, bool) for v in value):
            raise ValueError(f"{where} must be a list of {inner.__name__}, got {value!r}")
        return list(value)
    if typ is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{where} must be bool (true/false), got {type(value).__name__} {value!r}")
        return value
    types = typ if isinstance(typ, tuple) else (typ,)
    if isinstance(value, bool) or not isinstance(value, types):
        names = "/".join(t.__name__ for t in types)
        raise ValueError(f"{where} must be {names}, got {type(value).__name__} {value!r}")
    return float(value) if types == _NUM else value


def check_values(cfg: dict, source: str = "config") -> dict:
    """Range and choice checks of a filled config (after `validate`, and again after
    `apply_quick`).  -> cfg, or ValueError naming the key."""
    def bad(key, msg):
        raise ValueError(f"{source}: key '{key}' {msg}")

    positive = [("model", "b"), ("model", "d"), ("tracker", "particles"), ("tracker", "max_rounds"),
                ("eval", "runs"), ("gait", "b"), ("gait", "d"), ("sync", "b"), ("sync", "timing_repeats")]
    for sec, key in positive:
        if cfg[sec][key] < 1:
            bad(f"{sec}.{key}", f"must be >= 1, got {cfg[sec][key]}")
    for sec, key in [("data", "test_cycles"), ("data", "frames"), ("model", "max_disparity"),
                     ("tracker", "b_filt"), ("gait", "repeats"), ("sync", "max_disparity")]:
        if cfg[sec][key] < 0:
            bad(f"{sec}.{key}", f"must be >= 0, got {cfg[sec][key]}")
    if cfg["data"]["frames"] and cfg["data"]["frames"] <= cfg["model"]["d"]:
        bad("data.frames", f"must be 0 (all) or more than model.d={cfg['model']['d']}, got {cfg['data']['frames']}")
    if cfg["model"]["d"] < 3:
        bad("model.d", f"must be >= 3 (the tracker's history needs two estimates), got {cfg['model']['d']}")
    if cfg["model"]["b"] < cfg["tracker"]["b_filt"]:
        bad("tracker.b_filt", f"must be <= model.b={cfg['model']['b']}, got {cfg['tracker']['b_filt']}")
    for sec, key in [("model", "bs"), ("tracker", "particle_counts")]:
        vals = cfg[sec][key]
        if not vals or any(v < 1 for v in vals):
            bad(f"{sec}.{key}", f"must be a non-empty list of positive integers, got {vals}")
    if not cfg["data"]["tests"]:
        bad("data.tests", "must name at least one test sequence")
    for sec, key, allowed in [("tracker", "variants", _VARIANTS), ("eval", "views", _VIEWS)]:
        vals = cfg[sec][key]
        if not vals or any(v not in allowed for v in vals):
            bad(f"{sec}.{key}", f"must be a non-empty list of {list(allowed)}, got {vals}")
    if cfg["tracker"]["resampling"] not in _RESAMPLING:
        bad("tracker.resampling", f"must be one of {list(_RESAMPLING)}, got {cfg['tracker']['resampling']!r}")
    from aspace_jax import body

    if not cfg["eval"]["joint_sets"]:
        bad("eval.joint_sets", "must name at least one joint set")
    for js in cfg["eval"]["joint_sets"]:
        try:
            body.parse_joint_set(js)
        except ValueError as exc:
            bad("eval.joint_sets", f"has an unknown joint set {js!r} ({exc})")
    for sec in ("model", "sync"):
        if cfg[sec]["mu"] < 0:
            bad(f"{sec}.mu", f"must be >= 0, got {cfg[sec]['mu']}")
    return cfg


def validate(raw: dict, source: str = "config") -> dict:
    """Fill defaults and check every key, type and range of a parsed config.  -> nested dict."""
    if not isinstance(raw, dict):
        raise ValueError(f"{source}: expected a table at the top level")
    unknown = set(raw) - set(SCHEMA) - {"quick"}
    if unknown:
        raise ValueError(f"{source}: unknown section(s) {sorted(unknown)}; expected {sorted(SCHEMA)} or [quick]")
    cfg: dict = {}
    for section, keys in SCHEMA.items():
        given = raw.get(section, {})
        if not isinstance(given, dict):
            raise ValueError(f"{source}: key '{section}' must be a table")
        for k in given:
            if k not in keys:
                raise ValueError(f"{source}: unknown key '{section}.{k}'; expected one of {sorted(keys)}")
        cfg[section] = {k: (_check(section, k, given[k], spec, source) if k in given else copy.deepcopy(spec[1]))
                        for k, spec in keys.items()}
    for req in ("name", "kind"):
        if cfg["experiment"][req] is None:
            raise ValueError(f"{source}: missing key 'experiment.{req}'")
    quick = raw.get("quick", {})
    if not isinstance(quick, dict):
        raise ValueError(f"{source}: key 'quick' must be a table")
    cfg["quick"] = {}
    for section, vals in quick.items():
        if section not in QUICK_SECTIONS or not isinstance(vals, dict):
            raise ValueError(f"{source}: unknown key 'quick.{section}'; expected tables {list(QUICK_SECTIONS)}")
        cfg["quick"][section] = {}
        for k, v in vals.items():
            if k not in SCHEMA[section]:
                raise ValueError(f"{source}: unknown key 'quick.{section}.{k}'; expected one of {sorted(SCHEMA[section])}")
            cfg["quick"][section][k] = _check(section, k, v, SCHEMA[section][k], source)
    check_values(cfg, source)
    check_values(apply_quick(cfg), f"{source} [quick]")
    return cfg


def load(path) -> dict:
    """Read and validate an experiment config (TOML).  -> nested dict of plain values."""
    path = Path(path)
    return validate(read_toml(path, "config"), str(path))


def apply_quick(cfg: dict) -> dict:
    """The config with its ``[quick]`` overrides applied."""
    out = copy.deepcopy(cfg)
    for section, vals in cfg.get("quick", {}).items():
        out[section].update(vals)
    return out


def override(cfg: dict, **sections) -> dict:
    """A copy of ``cfg`` with some values replaced, e.g. ``override(cfg, eval={"runs": 2})``;
    checked like a file (unknown keys, types, ranges).  Used by tests to shrink a run."""
    out = copy.deepcopy(cfg)
    for section, vals in sections.items():
        if section not in SCHEMA:
            raise ValueError(f"override: unknown section '{section}'")
        for k, v in vals.items():
            if k not in SCHEMA[section]:
                raise ValueError(f"override: unknown key '{section}.{k}'")
            out[section][k] = _check(section, k, v, SCHEMA[section][k], "override")
    return check_values(out, "override")
