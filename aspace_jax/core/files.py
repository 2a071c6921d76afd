"""The repository's own files: its root folder, the one TOML reader of the configs,
the catalogue and parameter files, and the generic check of a TOML table against a
typed structure (`parse_table`).  The motion-capture data (finding its folder, loading
trials and test sequences) is `aspace_jax.datasets`."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import shutil
import tempfile
import tomllib
import typing
from collections.abc import Mapping
from dataclasses import field
from pathlib import Path
from types import MappingProxyType
from typing import Literal

REPO_ROOT = Path(__file__).resolve().parents[2]


def atomic_write(path, write, binary: bool = True) -> None:
    """Write a file all at once: ``write(fh)`` fills a temporary file beside ``path``,
    which then replaces ``path`` (os.replace), so a failed or interrupted run never
    leaves a partial file.  Missing parent folders are created."""

    with atomic_path(path) as tmp, open(tmp, "wb" if binary else "w") as fh:
        write(fh)


@contextlib.contextmanager
def atomic_path(path):
    """`atomic_write` for a writer that opens its file by name (ffmpeg): yields a
    temporary path beside ``path``, which replaces ``path`` when the block ends without
    an error and is removed otherwise."""

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp makes the file private (0600); the result gets the mode any new file
        # gets here, 0666 less the umask
        os.fchmod(fd, 0o666 & ~current_umask())
        os.close(fd)
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def current_umask() -> int:
    """The process's file-creation mask (read by setting it and putting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_folder(path):
    """A folder filled all at once: the block writes into a temporary folder beside
    ``path`` (yielded); when it ends without error every file moves into ``path``
    (created with its parents, a file of the same name replaced, other files kept).  On
    an error the temporary folder and any parent folder created for it are removed, so a
    failed run leaves neither a half-filled nor an empty folder."""

    path = Path(path)
    created = []  # the missing ancestors, outermost last, removed again on failure
    anc = path.parent
    while not anc.exists():
        created.append(anc)
        anc = anc.parent
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent))
    try:
        yield tmp
        path.mkdir(exist_ok=True)
        for src in sorted(tmp.rglob("*")):
            dest = path / src.relative_to(tmp)
            if src.is_dir():
                dest.mkdir(exist_ok=True)
            else:
                os.replace(src, dest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        for folder in created:
            try:
                folder.rmdir()  # only when empty: never another run's files
            except OSError:
                break
        raise
    shutil.rmtree(tmp, ignore_errors=True)


def read_toml(path, what: str = "config") -> dict:
    """Parse a TOML file; FileNotFoundError / ValueError naming the file otherwise."""

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such {what} file")
    try:
        return tomllib.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:  # TOML is UTF-8
        raise ValueError(f"{path}: not valid TOML (not UTF-8 text: byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML ({exc})") from None


def toml_key(default=dataclasses.MISSING, *, min=None, max=None, why: str = "", nonempty: bool = False):
    """A config key: its default (none: required) and the range the loader checks.
    min / max: lowest / highest allowed value (of every item, for a list), ``why`` the
    reason for the highest, said in the error; nonempty: a list needs an item."""
    return field(default=default, metadata={"min": min, "max": max, "why": why, "nonempty": nonempty})


def _describe(tp) -> str:
    if typing.get_origin(tp) is Literal:
        return f"one of {list(typing.get_args(tp))}"
    if typing.get_origin(tp) is tuple:
        return "a list of " + _describe(typing.get_args(tp)[0]).replace("one of", "items from")
    return {bool: "bool (true/false)", int: "int", float: "a number", str: "str"}[tp]


_BAD = object()


def _scalar(tp, value):
    """value as a ``tp`` (an int is a float; a bool is no number), else _BAD."""
    if typing.get_origin(tp) is Literal:
        return value if isinstance(value, str) and value in typing.get_args(tp) else _BAD
    if tp not in (bool, int, float, str):
        raise TypeError(f"parse_table: unsupported annotation {tp!r}")
    if tp is bool or isinstance(value, bool):
        return value if tp is bool and isinstance(value, bool) else _BAD
    if tp is float and isinstance(value, int):
        return float(value)
    return value if isinstance(value, tp) else _BAD


def _frozen(value):
    """A TOML table as nested read-only mappings (lists as tuples)."""
    if isinstance(value, dict):
        return MappingProxyType({k: _frozen(v) for k, v in value.items()})
    return tuple(_frozen(v) for v in value) if isinstance(value, list) else value


def _value(tp, value, meta, source: str, key: str):
    """One TOML value checked against its annotation and range.  -> the typed value.
    A ``Mapping`` field holds a table of tables, read-only and checked by its owner
    (e.g. a config's named override tables)."""
    if dataclasses.is_dataclass(tp):
        return parse_table(tp, value, source, key)
    where = f"{source}: key '{key}'"
    if typing.get_origin(tp) is Mapping:
        if not isinstance(value, dict) or not all(isinstance(v, dict) for v in value.values()):
            raise ValueError(f"{where} must be a table of tables, got {value!r}")
        return _frozen(value)
    if typing.get_origin(tp) is tuple:
        items = [_scalar(typing.get_args(tp)[0], v) for v in value] if isinstance(value, list) else [_BAD]
        if any(v is _BAD for v in items):
            raise ValueError(f"{where} must be {_describe(tp)}, got {value!r}")
        if meta.get("nonempty") and not items:
            raise ValueError(f"{where} must be a non-empty list, got []")
    else:
        items = [_scalar(tp, value)]
        if items[0] is _BAD:
            raise ValueError(f"{where} must be {_describe(tp)}, got {type(value).__name__} {value!r}")
    # TOML has nan and inf literals: no parameter of the project means them
    if any(isinstance(v, float) and not math.isfinite(v) for v in items):
        raise ValueError(f"{where} must be a finite number, got {value!r}")
    low = meta.get("min")
    if low is not None and any(v < low for v in items):
        raise ValueError(
            f"{where} must be >= {low}" + (" (every item)" if len(items) != 1 else "") + f", got {value!r}"
        )
    high = meta.get("max")
    if high is not None and any(v > high for v in items):
        why = f" ({meta['why']})" if meta.get("why") else ""
        raise ValueError(
            f"{where} must be <= {high}" + (" (every item)" if len(items) != 1 else "") + f"{why}, got {value!r}"
        )
    return tuple(items) if typing.get_origin(tp) is tuple else items[0]


def parse_table(cls, raw, source: str, where: str = "", partial: bool = False):
    """A TOML table read into the frozen dataclass ``cls`` from its field annotations
    (bool, int, float, str, Literal, tuple of those, nested dataclasses, a Mapping of
    tables) and `key`
    metadata: unknown keys, types, ranges and missing required keys are ValueError
    naming the file and the dotted key.  A field named ``quick`` is left to the caller.
    partial: -> a dict of the given keys only (overrides)."""
    label = f"key '{where}'" if where else "the top level"
    if not isinstance(raw, dict):
        raise ValueError(f"{source}: {label} must be a table, got {type(raw).__name__} {raw!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.name != "quick"]
    path = (lambda k: f"{where}.{k}") if where else (lambda k: k)
    for k in raw:
        if k not in names:
            raise ValueError(f"{source}: unknown {'key' if where else 'section'} '{path(k)}'; expected one of {names}")
    out = {}
    for f in dataclasses.fields(cls):
        if f.name in raw:
            out[f.name] = _value(hints[f.name], raw[f.name], f.metadata, source, path(f.name))
        elif partial or f.name == "quick":
            continue
        elif dataclasses.is_dataclass(hints[f.name]):
            out[f.name] = parse_table(hints[f.name], {}, source, path(f.name))  # its defaults, or a missing key
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ValueError(f"{source}: missing key '{path(f.name)}'")
    return out if partial else cls(**out)
