"""Which ASF skeleton goes with an AMC motion file, found from the file names.

- CMU: ``<dir>/<subject>.asf``, the subject being the motion file's name before its
  first '_' (``16_15.amc`` -> ``16.asf``);
- where that file is absent, the ``.asf`` of the same folder with the longest name that
  begins the motion file's name and ends there at a character other than a letter or
  digit (HDM05: ``HDM_bd_jogLeftCircle4StepsRstart_001_120.amc`` -> ``HDM_bd.asf``,
  whose subject rule would give ``HDM.asf``; ``1.asf`` never goes with ``16_15.amc``).
"""

from __future__ import annotations

import os
from pathlib import Path


def begins_with(name: str, prefix: str) -> bool:
    """Whether file stem ``name`` is ``prefix`` or starts with it followed by a character
    other than a letter or digit (``HDM_bd_001`` begins with ``HDM_bd``, not with ``HDM_b``)."""
    return bool(prefix) and (name == prefix or (name.startswith(prefix) and not name[len(prefix)].isalnum()))


def skeleton_path(amc_path: str | os.PathLike) -> Path:
    """The ASF skeleton beside an AMC file (module docstring: the subject's ``.asf``, else
    the folder's ``.asf`` whose name is the longest that begins the AMC's name).

    FileNotFoundError naming the motion file, the subject's ASF and the folder's ASF
    files that were tried when none fits."""
    p = Path(amc_path)
    subject = p.with_name(p.stem.split("_")[0] + ".asf")
    if subject.is_file():
        return subject
    asfs = sorted(q for q in p.parent.glob("*") if q.suffix.lower() == ".asf" and q.is_file())
    fits = [q for q in asfs if begins_with(p.stem, q.stem)]
    if fits:
        return max(fits, key=lambda q: (len(q.stem), q.name))
    others = ", ".join(q.name for q in asfs) if asfs else "there are none"
    raise FileNotFoundError(
        f"{p}: skeleton not found: tried {subject} (the subject: the name before the first '_') and the "
        f".asf files of {p.parent} whose name begins {p.stem!r} ({others}); pass skeleton=FILE.asf"
    )


def subject_of(amc_path: str | os.PathLike) -> str | None:
    """The subject of a CMU-style motion file name ``<subject>_<trial>.amc`` (None for
    another name)."""
    stem = Path(amc_path).stem
    return stem.split("_")[0] if "_" in stem and stem.split("_")[0] else None


def subject_mismatch(amc_path, asf_path) -> str | None:
    """A sentence when a skeleton file is named after another subject than the motion
    file (``02_01.amc`` with ``16.asf``: the bone lengths and axes are someone else's, so
    the joints come out wrong without any error); None when the motion file's name begins
    with the skeleton's (`begins_with`: ``16_15.amc`` with ``16.asf``, HDM05's
    ``HDM_bd_…_001_120.amc`` with ``HDM_bd.asf``) or is not CMU-style (no '_').  The
    motion's subject it names is that of the skeleton `skeleton_path` finds beside it,
    else the name before the first '_'.  Only AMC files take a skeleton."""
    amc, skel = Path(amc_path), Path(asf_path).stem
    if amc.suffix.lower() != ".amc" or subject_of(amc) is None or not skel or begins_with(amc.stem, skel):
        return None
    try:
        subject = skeleton_path(amc).stem
    except FileNotFoundError:
        subject = subject_of(amc)
    return (
        f"{asf_path}: skeleton of subject {skel!r}, but {amc.name} is a motion of subject {subject!r}; "
        "its bone lengths and axes are not this performer's"
    )
