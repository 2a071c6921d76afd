"""Text motion files line by line: the numbered lines of a file and the numbers on them,
with errors that name ``path:line`` and the field.

Every reader of a text format (ASF/AMC, BVH, TRC, keypoint CSV) parses its numbers
through `parse_number`, so that one rule says what a number is (Python's ``float`` /
``int`` syntax), which values are refused (non-finite, beyond `ABSURD`) and how the
fault is named; `floats` and `number` turn a fault into the readers' messages.
"""

from __future__ import annotations

import math

#: the largest magnitude a motion-file number may have (degrees, inches, lengths): far
#: above any real one, so a larger value is a corrupted file, not a pose
ABSURD = 1e6

#: the faults `parse_number` names
NON_NUMERIC, NON_FINITE, TOO_LARGE = "non-numeric", "non-finite", "absurd"


def read_lines(path) -> list[str]:
    """The lines of a text file, line ``k`` (1-based) at index ``k - 1``; CR LF and CR
    line breaks read as LF (CMU ships CRLF and LF files), bytes as Latin-1 (any byte is
    a character, so a stray byte is a field error, not a decoding error)."""
    with open(path, "r", encoding="latin-1", newline="") as fh:
        text = fh.read()
    return text.replace("\r\n", "\n").replace("\r", "\n").split("\n")


def cut_hint(lines, lineno) -> str:
    """' (file truncated mid-line)' when ``lineno`` (1-based, of `read_lines`) is the last
    line of a file that does not end with a line break: a file cut in the middle of a
    line looks like that (a frame number cut short, a bone name or a value half
    written), so an error about that line says so.  '' otherwise."""
    return " (file truncated mid-line)" if lineno == len(lines) and lines[-1].strip() else ""


def parse_number(tok: str, kind=float, limit: float | None = ABSURD, underscores: bool = True):
    """The number a token spells and what is wrong with it.

    tok: the text; kind: ``float`` or ``int`` (Python's syntax for each); limit: the
    largest magnitude a float may have (None: any finite one); underscores: whether
    ``1_000`` (which ``float`` takes) is a number.  -> (value, None), or (None, fault)
    with fault `NON_NUMERIC`, `NON_FINITE` (nan, inf; floats only) or `TOO_LARGE`."""
    try:
        v = kind(tok)
    except ValueError:
        return None, NON_NUMERIC
    if not underscores and "_" in tok:
        return None, NON_NUMERIC
    if kind is float:
        if not math.isfinite(v):
            return None, NON_FINITE
        if limit is not None and abs(v) > limit:
            return None, TOO_LARGE
    return v, None


def floats(path, lineno, field, tokens) -> list[float]:
    """The tokens as floats (`parse_number`, magnitudes up to `ABSURD`).

    ValueError "path:line: field: non-numeric value 'x'" for the first token that is no
    number (whatever comes before it), else "path:line: field: non-finite value 'nan'"
    or "… absurd value '1e300'" for the first such token."""
    vals = []
    for t in tokens:
        v, fault = parse_number(t)
        if fault is not None:
            _raise_first_fault(path, lineno, field, tokens)
        vals.append(v)
    return vals


def _raise_first_fault(path, lineno, field, tokens):
    """The ValueError of `floats` for tokens of which one at least is at fault."""
    faults = [(t, parse_number(t)[1]) for t in tokens]
    bad = next((t for t, fault in faults if fault == NON_NUMERIC), None)
    if bad is not None:
        raise ValueError(f"{path}:{lineno}: {field}: {NON_NUMERIC} value {bad!r}")
    t, fault = next((t, fault) for t, fault in faults if fault is not None)
    raise ValueError(f"{path}:{lineno}: {field}: {fault} value {t!r}")


def number(path, lineno, field, tok, kind=float):
    """One header number, an ``int`` or a finite ``float`` of any size (`parse_number`).

    ValueError "path:line: field: expected an integer, got 'x'" (or "expected a number"),
    or "path:line: field: non-finite value 'inf'"."""
    v, fault = parse_number(tok, kind, limit=None)
    if fault == NON_NUMERIC:
        raise ValueError(
            f"{path}:{lineno}: {field}: expected {'an integer' if kind is int else 'a number'}, got {tok!r}"
        )
    if fault is not None:
        raise ValueError(f"{path}:{lineno}: {field}: non-finite value {tok!r}")
    return v
