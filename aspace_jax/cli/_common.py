"""Helpers shared by the subcommands: the shared options, the one check of output
paths, JSON or text output, tables, warnings and the progress display."""

from __future__ import annotations

import contextlib
import json
import os
import sys
from pathlib import Path

from aspace_jax.core import body
from aspace_jax.datasets.catalogued import LOAD_OPTIONS
from aspace_jax.experiments.common import Progress, clean
from aspace_jax.io.mocap import asf_paths
from aspace_jax.tracker.person import PersonConfig, observes_enough


def add_shared_args(
    p,
    *,
    json_out: bool = True,
    plot: str | None = None,
    output: tuple[str, str] | None = None,
    out: tuple[str | None, str] | None = None,
) -> None:
    """Declare on parser ``p`` the options the subcommands share, the same way in each:
    ``--data DIR`` always; ``--json`` unless ``json_out`` is False; ``--plot PNG`` with
    help ``plot``; a required ``-o/--output`` with ``output`` = (metavar, help); ``--out
    DIR`` with ``out`` = (default, help); ``--force`` with any of the last three."""
    p.add_argument(
        "--data",
        metavar="DIR",
        default=None,
        help="data folder holding cmu/<subject>/ motion files "
        "(default: $ASPACE_DATA, else ../shared/data beside the repository)",
    )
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
    if plot is not None or output is not None or out is not None:
        p.add_argument(
            "--force",
            action="store_true",
            help="overwrite existing output files (without it an existing output is refused, exit 2)",
        )


def add_motion_args(p) -> None:
    """Declare on parser ``p`` the options of reading motion files (`mocap.load`), the
    same way in every command that reads them (info, train, track): --skeleton,
    --joint-map, --units, --up, --markerset, --static.  `motion_options` collects them,
    `check_skeleton` checks the first."""
    p.add_argument(
        "--skeleton",
        metavar="ASF",
        default=None,
        help="ASF skeleton of .amc files (default: <subject>.asf beside the file, subject = its name "
        "before the first '_', else the .asf there whose name is the longest that begins the file's)",
    )
    p.add_argument(
        "--joint-map",
        metavar="TOML",
        default=None,
        help='BVH joint names for a skeleton of no built-in convention ([joints] l_hip = "…" …; '
        "joints left out are missing)",
    )
    p.add_argument(
        "--units",
        default=None,
        help="BVH length unit: cm, m, mm, in or cgspeed (default: inferred from the leg length)",
    )
    p.add_argument(
        "--up",
        choices=("y", "z"),
        default=None,
        help="up axis of a BVH or marker file (default: inferred from the legs and trunk)",
    )
    p.add_argument(
        "--markerset",
        metavar="NAME|TOML",
        default=None,
        help="marker set of .trc/.c3d files (a shipped name such as rajagopal2016, or a TOML file; "
        "default: detected from the marker names)",
    )
    p.add_argument(
        "--static",
        metavar="FILE",
        default=None,
        help="static calibration trial of .trc/.c3d files (default: the one '*static*' file beside it, "
        "when the marker set needs one)",
    )


#: `add_motion_args`'s options: (attribute, option, `mocap.load` keyword)
MOTION_OPTIONS = (
    ("skeleton", "--skeleton", "skeleton"),
    ("joint_map", "--joint-map", "joint_map"),
    ("units", "--units", "units"),
    ("up", "--up", "up"),
    ("markerset", "--markerset", "markerset"),
    ("static", "--static", "static"),
)


def motion_options(args, paths=None) -> dict:
    """The `add_motion_args` options given, as `mocap.load` keywords ({} when none).
    paths: the motion files they are for; an option that no file's type takes (--units
    with only .trc files, --markerset with a BVH) is a ValueError naming it, since it
    would otherwise be dropped without a word (`datasets.load_options` gives each file
    the ones its type takes)."""

    given = {kw: getattr(args, attr) for attr, _, kw in MOTION_OPTIONS if getattr(args, attr, None) is not None}
    if paths is not None:
        types = {Path(p).suffix.lower() for p in paths}
        for _attr, option, kw in MOTION_OPTIONS:
            if kw in given and not any(kw in LOAD_OPTIONS.get(t, ()) for t in types):
                takers = sorted(t for t, ks in LOAD_OPTIONS.items() if kw in ks)
                raise ValueError(
                    f"{option}: applies to {', '.join(takers)} files, not to {', '.join(str(p) for p in paths)}"
                )
    return given


def check_skeleton(args, paths) -> None:
    """--skeleton, when given: ValueError / FileNotFoundError naming it for a folder or a
    missing file (before a word about whose skeleton it is), and a warning for each AMC
    of ``paths`` named after another subject (`asf_paths.subject_mismatch`)."""
    if not getattr(args, "skeleton", None):
        return
    skel = Path(args.skeleton)
    if skel.is_dir():
        raise ValueError(f"--skeleton {skel}: is a directory, not an ASF skeleton file")
    if not skel.is_file():
        raise FileNotFoundError(f"--skeleton {skel}: no such ASF skeleton file")
    for path in paths:
        if (msg := asf_paths.subject_mismatch(path, skel)) is not None:
            warn(args, msg)


def print_json(obj) -> None:
    """One JSON object as the last line of stdout, strict JSON: a non-finite number is
    null (never the NaN / Infinity tokens that other JSON readers reject)."""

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


def warn(args, message: str) -> None:
    """A warning on stderr; the command goes on."""
    print(f"aspace-jax {args.command}: warning: {message}", file=sys.stderr, flush=True)


def particle_warning(particles: int) -> str | None:
    """The warning for a particle count that runs but cannot filter (None: fine)."""
    if particles == 1:
        return (
            "--particles 1: a particle filter of one particle is not a filter (no weights to compare, "
            "resampling keeps the one particle); the error measures the motion prior alone"
        )
    return None


def progress(total, label: str = "", **kw):
    """The progress display of long work (`experiments.common.Progress`, on stderr)."""

    return Progress(total, label, **kw)


#: seconds without a progress line after which a long step prints a "still running" line
#: in a log (a bar on a terminal is redrawn as often)
HEARTBEAT_S = 10.0


@contextlib.contextmanager
def step_progress(waiting: str | None = None, what: str = "preparing", heartbeat: float = HEARTBEAT_S):
    """A `progress` factory for library code that makes its own bars (the experiments):
    each bar says at once how many steps it counts and gets a heartbeat, so a step longer
    than ``heartbeat`` seconds still shows in a log.  waiting: a label under which "still
    running" lines (saying ``what``) come until the first bar is made (the work before the
    first step: data, training).  On leaving, every bar is closed, also those of a run
    that failed, so no heartbeat outlives the command."""
    bars = []
    first = progress(None, waiting, heartbeat=heartbeat, eta=False) if waiting else None
    if first is not None:
        first.what = what  # said by its heartbeat lines; nothing printed now

    def make(total, label: str = "", **kw):
        if first is not None:
            first.close()
        kw.setdefault("heartbeat", heartbeat)
        bar = progress(total, label, **kw)
        bar.set(0)  # a first line, "label: 0/N": how many steps follow; the heartbeat counts from it
        bars.append(bar)
        return bar

    try:
        yield make
    finally:
        for bar in ([first] if first is not None else []) + bars:
            bar.close()


def check_output(path, *, folder: bool = False, option: str = "-o", force: bool = False, hint: str = "") -> None:
    """The one rule for every output path, applied before any work.  Refused (ValueError
    naming the option and the path): a folder where a file goes (or a file where a
    folder goes), a parent that is a file, a place without write permission, and,
    unless ``force`` (the ``--force`` option), an existing file or a folder that already
    holds files: nothing is overwritten without being asked.  Missing parent folders
    are fine (every command creates them).  hint: appended to the refusal of an
    existing output (another way out than --force)."""
    p = Path(path)
    if p.exists() and p.is_dir() != folder:
        raise ValueError(
            f"{option} {p}: is {'a file' if folder else 'a folder'}, expected {'a folder' if folder else 'a file'}"
        )
    if not force and p.is_file():
        raise ValueError(f"{option} {p}: exists; pass --force to overwrite it{hint}")
    if not force and p.is_dir() and any(p.iterdir()):
        raise ValueError(f"{option} {p}: folder already holds files; pass --force to overwrite them{hint}")
    # the folder the output goes in (an existing folder output: itself) must be writable,
    # since every file is written beside its name first and then renamed
    anc = p if p.is_dir() else p.parent
    while not anc.exists():
        anc = anc.parent
    if not anc.is_dir():
        raise ValueError(f"{option} {p}: {anc} is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise ValueError(f"{option} {p}: {anc} is not writable")


def check_outputs(args) -> None:
    """`check_output` for every output option a command declared (`add_shared_args`),
    with its ``--force``.  A command whose ``--out`` is a root of several outputs
    (``out_root`` set, e.g. report) checks what it writes there itself."""
    force = bool(getattr(args, "force", False))
    for attr, option, folder in (("output", "-o", False), ("plot", "--plot", False), ("out", "--out", True)):
        value = getattr(args, attr, None)
        if value:
            root = folder and getattr(args, "out_root", False)
            check_output(value, folder=folder, option=option, force=force or root)


def person_choice(model, joints: str, choice: str, obs_std=None):
    """The `person.PersonConfig` of --person and --person-obs-std for this model and
    joint set, or None (not estimated).  ValueError for --person on with a model that
    has no person prior."""

    if choice == "off":
        return None
    if model.person_cov is None:
        if choice == "on":
            raise ValueError("--person on: the model has no person prior; train it with 'aspace-jax train --person'")
        return None
    if choice == "auto" and not observes_enough(body.parse_joint_set(joints)):
        return None
    cfg = PersonConfig() if obs_std is None else PersonConfig(obs_std=float(obs_std))
    return cfg.validate()
