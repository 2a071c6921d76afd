"""Experiment configurations: TOML files in ``configs/``, validated on load.

Every parameter of an experiment lives in its file: data selection and split, aSpace and
model sizes, tracker settings, runs, seed, views and joint sets.  A ``[quick]`` table
overrides tracker/eval values for the reduced end-to-end check (``--quick``).  Unknown
keys and wrong types are errors that name the key.
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from types import MappingProxyType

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
        "tests": ([str], ["s1", "s2"]),
        "test_cycles": (int, 4),
    },
    "model": {
        "b": (int, 5),
        "d": (int, 10),
        "max_disparity": (int, 100),
        "mu": (_NUM, 0.0),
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
        "max_rounds": (int, 30),
        "resampling": (str, "multinomial"),
        "variants": ([str], ["pft", "npft"]),
        "params_file": (str, ""),
    },
    "eval": {
        "runs": (int, 30),
        "views": ([str], ["lateral", "frontal"]),
        "joint_sets": ([str], ["all", "3"]),
    },
    "gait": {
        "b": (int, 10),
        "d": (int, 10),
        "repeats": (int, 10),
    },
    "learn": {
        "steps": (int, 60),
        "learning_rate": (_NUM, 0.05),
        "particles": (int, 200),
        "train_frames": (int, 120),
        "objective": (str, "reprojection"),
    },
}
# keys a [quick] table may override, by section
QUICK_SECTIONS = ("tracker", "eval", "model", "gait", "learn", "data")


def _check(section: str, key: str, value, spec, source: str):
    typ, _ = spec
    where = f"{source}: key '{section}.{key}'"
    if isinstance(typ, list):
        inner = typ[0]
        if not isinstance(value, list) or not all(isinstance(v, inner) and not isinstance(v, bool) for v in value):
            raise ValueError(f"{where} must be a list of {inner.__name__}, got {value!r}")
        return list(value)
    types = typ if isinstance(typ, tuple) else (typ,)
    if isinstance(value, bool) or not isinstance(value, types):
        names = "/".join(t.__name__ for t in types)
        raise ValueError(f"{where} must be {names}, got {type(value).__name__} {value!r}")
    return float(value) if types == _NUM else value


def validate(raw: dict, source: str = "config") -> dict:
    """Fill defaults and check every key and type of a parsed config.  -> nested dict."""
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
                raise ValueError(f"{source}: unknown key 'quick.{section}.{k}'")
            cfg["quick"][section][k] = _check(section, k, v, SCHEMA[section][k], source)
    return cfg


def load(path) -> dict:
    """Read and validate an experiment config (TOML).  -> nested dict of plain values."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such config file")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML ({exc})") from None
    return validate(raw, str(path))


def apply_quick(cfg: dict) -> dict:
    """The config with its ``[quick]`` overrides applied."""
    out = copy.deepcopy(cfg)
    for section, vals in cfg.get("quick", {}).items():
        out[section].update(vals)
    return out


def freeze(cfg: dict):
    """A read-only view (the runner passes configs around as values, never mutates them)."""
    return MappingProxyType({k: MappingProxyType(v) if isinstance(v, dict) else v for k, v in cfg.items()})
