"""Helpers shared by the subcommands: data option, JSON output, tables, progress."""

from __future__ import annotations

import json
import sys
import time


def add_data_arg(p) -> None:
    p.add_argument("--data", metavar="DIR", default=None,
                   help="data folder with the layout of shared/data (default: $ASPACE_DATA, else ../shared/data)")


def print_json(obj) -> None:
    """One JSON object as the last line of stdout."""
    print(json.dumps(obj, sort_keys=True, default=float))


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


class Progress:
    """A one-line progress counter on stderr (quiet when stderr is not a terminal)."""

    def __init__(self, total: int, label: str = ""):
        self.total, self.label, self.n, self.t0 = total, label, 0, time.perf_counter()
        self.tty = sys.stderr.isatty()

    def update(self, k: int = 1) -> None:
        self.n += k
        if self.tty:
            el = time.perf_counter() - self.t0
            print(f"\r{self.label} {self.n}/{self.total} ({el:.1f} s)", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.tty:
            print(file=sys.stderr)
