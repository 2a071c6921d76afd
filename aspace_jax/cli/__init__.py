"""The ``aspace-jax`` command.  Each subcommand lives in its own module of this package
and exposes ``register(subparsers)``, which adds its parser and sets ``func`` to a
function ``run(args) -> int``.  Errors a user can cause (ValueError, FileNotFoundError)
exit with status 2 and one sentence, not a traceback."""

from __future__ import annotations

import argparse
import importlib
import re
import sys
import warnings

from aspace_jax.cli._common import check_outputs

#: subcommand modules, in the order ``--help`` lists them
COMMANDS = (
    "info",
    "aspace_cmd",
    "sync_cmd",
    "train",
    "gait_id",
    "gait",
    "track",
    "recognise",
    "fit_params",
    "experiment",
    "demo",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="aspace-jax",
        description="Action-specific motion priors for Bayesian 3D human body tracking.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:  # a subcommand not written yet
            if exc.name == f"{__name__}.{name}":
                continue
            raise
        mod.register(sub)
    return parser


def as_flags(message: str, args) -> str:
    """A library error names the argument at fault ("b: must be positive", "give the
    static trial (static=FILE)"); the command names its option ("--b: must be positive",
    "(--static FILE)") where the subcommand has one of that name."""
    m = re.match(r"([a-z][a-z_]*)(?: and ([a-z][a-z_]*))?: ", message)
    names = [n for n in (m.groups() if m else ()) if n]
    if names and all(n in vars(args) for n in names):
        message = " and ".join(_flag(n) for n in names) + message[m.end() - 2 :]
    return re.sub(r"\b([a-z][a-z_]*)=(?=\S)", lambda k: _flag(k[1]) + " " if k[1] in vars(args) else k[0], message)


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)

    def show(message, category, filename, lineno, file=None, line=None):
        # the library's warnings (a file's frames cut, …) as one line of the command's own,
        # without Python's source line
        print(f"aspace-jax {args.command}: warning: {message}", file=sys.stderr)

    try:
        with warnings.catch_warnings():
            warnings.showwarning = show
            check_outputs(args)
            return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"aspace-jax {args.command}: error: {as_flags(str(exc), args)}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
