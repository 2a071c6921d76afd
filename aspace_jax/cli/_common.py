"""Helpers shared by the subcommands: the shared options, JSON or text output, tables."""

from __future__ import annotations

import json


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
