"""Helpers shared by the subcommands: the shared options, JSON or text output, tables."""

from __future__ import annotations

import json
import os
from pathlib import Path


def add_shared_args(p, *, json_out: bool = True, plot: str | None = None, output: tuple[str, str] | None = None,
                    out: tuple[str | None, str] | None = None) -> None:
    """Declare on parser ``p`` the options the subcommands share, the same way in each:
    ``--data DIR`` always; ``--json`` unless ``json_out`` is False; ``--plot PNG`` with
    help ``plot``; a required ``-o/--output`` with ``output`` = (metavar, help); ``--out
    DIR`` with ``out`` = (default, help)."""
    p.add_argument("--data", metavar="DIR", default=None,
                   help="data folder holding cmu/<subject>/ motion files (default: $ASPACE_DATA, else ../shared/data beside the repository)")
    if json_out:
        p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    if plot is not None:
        p.add_argument("--plot", metavar="PNG", default=None, help=plot)
    if output is not None:
        metavar, help_text = output
        p.add_argument("-o", "--output", required=True, metavar=metavar, help=help_text)
    if out is not None:
        default, help_text = out
        p.add_argument("--out", metavar="DIR", default=default, help=help_text)


def print_json(obj) -> None:
    """One JSON object as the last line of stdout, strict JSON: a non-finite number is
    null (never the NaN / Infinity tokens that other JSON readers reject)."""
    from aspace_jax.experiments.common import clean

    print(json.dumps(clean(obj), sort_keys=True, allow_nan=False))


def emit(args, summary: dict, text: str) -> None:
    """A command's result: with ``--json`` the ``summary`` as the JSON line, else ``text``
    and the path of the plot when ``--plot`` saved one."""
    if args.json:
        print_json(summary)
        return
    print(text)
    if getattr(args, "plot", None):
        print(f"plot: {args.plot}")


def table(rows, headers, floatfmt: str = ".2f") -> str:
    """A plain-text table (Markdown pipe style) of ``rows`` (lists) under ``headers``."""
    def fmt(v):
        if isinstance(v, float):
            return format(v, floatfmt)
        return str(v)

    cells = [[fmt(v) for v in r] for r in rows]
    w = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(headers)]
    line = lambda r: "| " + " | ".join(c.rjust(w[i]) for i, c in enumerate(r)) + " |"  # noqa: E731
    sep = "|" + "|".join("-" * (x + 2) for x in w) + "|"
    return "\n".join([line(headers), sep] + [line(r) for r in cells])


def check_output(path, *, folder: bool = False, option: str = "-o") -> None:
    """Refuse an output path that cannot be written, before any work: an existing folder
    where a file goes (or a file where a folder goes), a parent that is a file, a place
    without write permission.  Missing parent folders are fine (every command creates
    them).  ValueError naming the option and the path."""
    p = Path(path)
    if p.exists() and p.is_dir() != folder:
        raise ValueError(f"{option} {p}: is {'a file' if folder else 'a folder'}, expected {'a folder' if folder else 'a file'}")
    anc = p.parent if not p.exists() else p
    while not anc.exists():
        anc = anc.parent
    if not anc.is_dir():
        raise ValueError(f"{option} {p}: {anc} is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise ValueError(f"{option} {p}: {anc} is not writable")


def check_outputs(args) -> None:
    """`check_output` for every output option a command declared (`add_shared_args`)."""
    for attr, option, folder in (("output", "-o", False), ("plot", "--plot", False), ("out", "--out", True)):
        value = getattr(args, attr, None)
        if value:
            check_output(value, folder=folder, option=option)
