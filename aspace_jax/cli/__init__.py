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

from aspace_jax import __version__
from aspace_jax.cli._common import check_outputs
from aspace_jax.core import compile_cache
from aspace_jax.tracker import watchdog

#: subcommand modules, in the order ``--help`` lists them
COMMANDS = (
    "info",
    "aspace_cmd",
    "sync_cmd",
    "train",
    "gait_id",
    "gait",
    "view",
    "detect",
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
    parser.add_argument("--version", action="version", version=f"aspace-jax {__version__}")
    parser.add_argument(
        "--no-compile-cache",
        action="store_true",
        help=f"do not keep compiled programs between calls (default: kept in {compile_cache.default_dir()}, "
        f"or the folder named by ${compile_cache.ENV}; ${compile_cache.ENV}=off also switches it off)",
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
    parser.subcommands = sub.choices  # name -> its parser, for errors in the subcommand's own usage
    return parser


def parse(parser: argparse.ArgumentParser, argv: list[str] | None = None) -> argparse.Namespace:
    """``parser.parse_args``, except that an option the subcommand does not know is
    refused with the subcommand's usage, not the top level's (exit status 2)."""
    args, extra = parser.parse_known_args(argv)
    if extra:
        parser.subcommands[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    return args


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
    args = parse(parser, argv)

    def show(message, category, filename, lineno, file=None, line=None):
        # the library's warnings (a file's frames cut, …) as one line of the command's own,
        # without Python's source line
        print(f"aspace-jax {args.command}: warning: {message}", file=sys.stderr)

    try:
        with warnings.catch_warnings():
            warnings.showwarning = show
            if not getattr(args, "no_compile_cache", False):
                # before any JAX work: a second call of the same tracker skips compiling
                compile_cache.enable()
            check_outputs(args)
            code = int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"aspace-jax {args.command}: error: {as_flags(str(exc), args)}", file=sys.stderr)
        code = 2
    if code:
        # in a multi-process run the other processes end at once instead of waiting here
        watchdog.mark_failed()
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
