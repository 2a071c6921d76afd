"""A persistent cache of compiled XLA programs, so that a second call of the same
tracker (same config, shapes and dtypes) skips its compilation.

JAX keeps the cache (``jax_compilation_cache_dir``); this module only chooses the folder
and switches it on.  The ``aspace-jax`` command calls `enable` before any JAX work, so
its programs are cached by default in the user's cache folder; a library user calls it
(or sets ``JAX_COMPILATION_CACHE_DIR``) to get the same.

Where the programs go, first match wins:

1. ``$JAX_COMPILATION_CACHE_DIR`` set: JAX's own setting is kept as it is;
2. ``$ASPACE_JAX_COMPILE_CACHE``: ``off`` (or ``0``, ``no``, ``false``, empty) switches
   the cache off, any other value is the folder;
3. the ``path`` argument of `enable`, else `default_dir`.

Every program is written, the small eager operations too (``min_compile_s`` = 0:
reading one back is still quicker than compiling it).  Nothing is evicted (JAX's size
bound needs the ``filelock`` package): a keypoint track's programs take about 1.5 MB,
and deleting the folder is always safe.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import jax
from jax.experimental.compilation_cache import compilation_cache as jax_cache

#: environment variable: "off" switches the cache off, another value names its folder
ENV = "ASPACE_JAX_COMPILE_CACHE"
#: values of `ENV` that switch the cache off
OFF = ("", "0", "off", "no", "false", "none")


def default_dir() -> Path:
    """The user cache folder's ``aspace-jax/xla``: ``$XDG_CACHE_HOME`` if set, else
    ``~/.cache`` (``%LOCALAPPDATA%`` on Windows)."""
    base = os.environ.get("XDG_CACHE_HOME") or (os.environ.get("LOCALAPPDATA") if os.name == "nt" else None)
    return Path(base or Path.home() / ".cache") / "aspace-jax" / "xla"


def enable(path=None, *, min_compile_s: float = 0.0) -> Path | None:
    """Switch JAX's persistent compilation cache on (see the module docstring for which
    folder and when it stays off), for the programs compiled from now on.

    path: the folder (str or Path; default `default_dir`), used when neither variable
    is set.  -> the folder in use, or None when the cache is off.  A folder that cannot
    be created is a warning and leaves the cache off: compiling again is slower, never
    wrong."""
    own = os.environ.get("JAX_COMPILATION_CACHE_DIR")
    if own:
        return Path(own)
    env = os.environ.get(ENV)
    if env is not None and env.strip().lower() in OFF:
        return None
    folder = Path(env).expanduser() if env is not None else Path(path) if path is not None else default_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        warnings.warn(f"compilation cache off: cannot create {folder} ({exc.strerror or exc})", stacklevel=2)
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_s))
    # JAX opens its cache at the first compilation and keeps that choice: reopen it here
    jax_cache.reset_cache()
    return folder
