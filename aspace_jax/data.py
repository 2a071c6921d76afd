"""Where the motion-capture data lives: ``--data DIR``, else ``$ASPACE_DATA``, else
``../shared/data`` relative to the repository (all with the layout of that folder:
``cmu/INDEX.csv``, ``cmu/<SS>/<SS>.asf``, ``cmu/<SS>/<SS>_<TT>.amc``)."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO_ROOT.parent / "shared" / "data"


def data_dir(explicit: str | os.PathLike | None = None, *, required: bool = True) -> Path | None:
    """The data folder to use, or None when none is found and ``required`` is False.

    Raises ValueError naming the folder when one was asked for (argument or
    ``ASPACE_DATA``) but does not hold ``cmu/``.
    """
    if explicit is not None:
        cand, why = Path(explicit), "--data"
    elif os.environ.get("ASPACE_DATA"):
        cand, why = Path(os.environ["ASPACE_DATA"]), "ASPACE_DATA"
    else:
        cand, why = DEFAULT_DATA, None
    if (cand / "cmu").is_dir():
        return cand
    if why is not None:
        raise ValueError(f"{why}: data folder {cand} has no cmu/ subfolder (expected the layout of shared/data)")
    if required:
        raise ValueError(
            f"no motion-capture data found: pass --data DIR, set ASPACE_DATA, or place it at {DEFAULT_DATA}"
        )
    return None


def read_toml(path, what: str = "config") -> dict:
    """Parse a TOML file; FileNotFoundError / ValueError naming the file otherwise."""
    import tomllib

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such {what} file")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML ({exc})") from None
