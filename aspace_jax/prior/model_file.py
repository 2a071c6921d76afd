"""The action model's file: an .npz archive of the model's arrays, its aSpace's (prefixed
``space_``), a kind and a format version; and its reading back, every field checked
before a model is built (ValueError naming the file and the field).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from aspace_jax.core import aspace as aspace_mod
from aspace_jax.core import body
from aspace_jax.core.files import atomic_write
from aspace_jax.prior.action_model import ActionModel, Segments, make_segments

FORMAT_VERSION = 1
# fields a model file may lack (files written before them load with None)
OPTIONAL_FIELDS = {"lengths": (12,), "fps": ()}
KIND = "action_model"
# the fields of a model of several actions (`combined.combine`)
SEGMENT_FIELDS = ("seg_action", "seg_start", "seg_length", "seg_cyclic", "action_names")


def save(model: ActionModel, path) -> None:
    """Write an ActionModel to ``path`` (.npz): kind, format_version, the model's arrays,
    and its aSpace's fields prefixed ``space_``."""
    arrays = {k: np.asarray(v) for k, v in model._asdict().items() if k not in ("space", "segments") and v is not None}
    arrays.update({"space_" + k: np.asarray(v) for k, v in model.space._asdict().items()})
    if model.segments is not None:
        seg = model.segments
        arrays.update(
            seg_action=np.asarray(seg.action),
            seg_start=np.asarray(seg.start),
            seg_length=np.asarray(seg.length),
            seg_cyclic=np.asarray(seg.cyclic),
            action_names=np.asarray(list(seg.names), dtype=str),
        )
        if seg.dims is not None:
            arrays["seg_dims"] = np.asarray(seg.dims)

    # an open file: numpy then writes exactly `path` (it appends .npz to a bare name)
    atomic_write(path, lambda fh: np.savez(fh, kind=np.array(KIND), format_version=np.array(FORMAT_VERSION), **arrays))


def from_arrays(arrays, source="arrays") -> ActionModel:
    """Build an ActionModel from a mapping of arrays (an opened .npz), checking every field."""
    space = aspace_mod.from_arrays(arrays, source=source, prefix="space_")
    fields = {}
    for name in ActionModel._fields:
        if name in ("space", "segments", "person_cov") or name in OPTIONAL_FIELDS:
            continue
        if name not in arrays:
            raise ValueError(f"{source}: missing field {name!r} (not an action-model file?)")
        fields[name] = np.asarray(arrays[name])
    if fields["mean"].ndim != 2:
        raise ValueError(f"{source}: field 'mean' has shape {fields['mean'].shape}, expected (F, b)")
    F, b = fields["mean"].shape
    if b != space.b:
        raise ValueError(f"{source}: field 'mean' has b={b} but field 'space_basis' has b={space.b}")
    expected = dict(
        sigma=(F, b), direction=(F, b), noise_cov=(F, b, b), noise_chol=(F, b, b), generic_cov=(b, b), cyclic=(), d=()
    )
    for name, shape in expected.items():
        if fields[name].shape != shape:
            raise ValueError(f"{source}: field {name!r} has shape {fields[name].shape}, expected {shape}")
    optional = {}
    for name, shape in OPTIONAL_FIELDS.items():
        if name in arrays:
            v = np.asarray(arrays[name])
            if (
                v.shape != shape
                or not np.issubdtype(v.dtype, np.floating)
                or not np.all(np.isfinite(v))
                or not np.all(v > 0)
            ):
                raise ValueError(
                    f"{source}: field {name!r} must be positive finite numbers of shape {shape}, got shape {v.shape}"
                )
            optional[name] = jnp.asarray(v)
    if "person_cov" in arrays:
        v = np.asarray(arrays["person_cov"])
        if (
            v.shape != (36, 36)
            or not np.issubdtype(v.dtype, np.floating)
            or not np.all(np.isfinite(v))
            or not np.allclose(v, v.T)
            or np.min(np.linalg.eigvalsh(v)) < 0
        ):
            raise ValueError(
                f"{source}: field 'person_cov' must be a symmetric positive semi-definite (36, 36) "
                f"matrix of finite numbers, got shape {v.shape}"
            )
        optional["person_cov"] = jnp.asarray(v)
    return ActionModel(
        **{k: jnp.asarray(v) for k, v in fields.items() if k not in ("cyclic", "d")},
        cyclic=jnp.asarray(bool(fields["cyclic"])),
        d=jnp.asarray(int(fields["d"])),
        space=space,
        segments=_segments_from_arrays(arrays, F, b, source),
        **optional,
    )


def _segments_from_arrays(arrays, F: int, b: int, source) -> Segments | None:
    """The `Segments` of a model file of several actions (None when it has none),
    each field checked: the actions must tile the F frames in order; ``seg_dims``
    (optional: files written before it load with every direction free) counts 1..b."""
    present = [k for k in SEGMENT_FIELDS if k in arrays]
    if not present:
        return None
    missing = [k for k in SEGMENT_FIELDS if k not in arrays]
    if missing:
        raise ValueError(f"{source}: a model of several actions needs fields {list(SEGMENT_FIELDS)}, missing {missing}")
    names = np.asarray(arrays["action_names"])
    if (
        names.ndim != 1
        or names.dtype.kind != "U"
        or len(names) < 1
        or len(set(names.tolist())) != len(names)
        or any(not n for n in names.tolist())
    ):
        raise ValueError(f"{source}: field 'action_names' must be distinct non-empty names, got {names!r}")
    A = len(names)
    out = {}
    for k, shape in (("seg_action", (F,)), ("seg_start", (A,)), ("seg_length", (A,)), ("seg_cyclic", (A,))):
        v = np.asarray(arrays[k])
        want_kind = "b" if k == "seg_cyclic" else "iu"
        if v.shape != shape or v.dtype.kind not in want_kind:
            raise ValueError(
                f"{source}: field {k!r} must be {'booleans' if k == 'seg_cyclic' else 'integers'} "
                f"of shape {shape}, got {v.dtype} {v.shape}"
            )
        out[k] = v
    start, length = out["seg_start"].astype(np.int64), out["seg_length"].astype(np.int64)
    ends = np.concatenate([[0], np.cumsum(length)])
    if (
        np.any(length < 3)
        or not np.array_equal(start, ends[:-1])
        or ends[-1] != F
        or not np.array_equal(out["seg_action"], np.repeat(np.arange(A), length))
    ):
        raise ValueError(
            f"{source}: fields 'seg_start'/'seg_length'/'seg_action' must lay the actions end to end "
            f"over the F={F} frames (each at least 3), got starts {start.tolist()}, "
            f"lengths {length.tolist()}"
        )
    dims = None
    if "seg_dims" in arrays:
        dims = np.asarray(arrays["seg_dims"])
        if dims.shape != (A,) or dims.dtype.kind not in "iu" or np.any(dims < 1) or np.any(dims > b):
            raise ValueError(
                f"{source}: field 'seg_dims' must be integers of shape ({A},) between 1 and b={b}, "
                f"got {dims.dtype} {dims.shape} {dims.tolist()}"
            )
    return make_segments(names.tolist(), length.tolist(), out["seg_cyclic"].tolist(), dims)


def load(path) -> ActionModel:
    """Read an ActionModel written by `save`; ValueError naming the file (and the field)
    if it is not one: not a file, not an .npz archive (checked by its first bytes before
    anything is parsed; pickled data is never loaded), truncated or corrupt, another
    kind or format version."""

    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a directory, not an aspace_jax model file")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such model file")
    with open(path, "rb") as fh:
        magic = fh.read(4)
    if magic != b"PK\x03\x04":  # every .npz is a zip archive
        raise ValueError(f"not an aspace_jax model file: {path} (expected an .npz written by 'aspace-jax train')")
    try:
        z = np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
        raise ValueError(f"not an aspace_jax model file: {path} (truncated or corrupt: {exc})") from None
    try:
        return _from_npz(z, path)
    except (zipfile.BadZipFile, OSError, EOFError, KeyError) as exc:
        raise ValueError(f"not an aspace_jax model file: {path} (truncated or corrupt: {exc})") from None
    finally:
        z.close()


def _from_npz(z, path) -> ActionModel:
    """The model of an opened .npz, its kind and format version checked first."""
    kind = str(z["kind"]) if "kind" in z else None
    if kind != KIND:
        raise ValueError(f"{path}: field 'kind' is {kind!r}, expected {KIND!r} (not an aspace_jax model file)")
    version = int(z["format_version"]) if "format_version" in z else None
    if version != FORMAT_VERSION:
        raise ValueError(f"{path}: field 'format_version' is {version}, expected {FORMAT_VERSION}")
    return from_arrays(z, source=str(path))


def describe(model: ActionModel) -> dict:
    """What a model holds, JSON-ready: actions (name, frames F_a, cyclic, the aSpace
    directions it moves in), b, F, d, fps (None when unknown), the variance its aSpace
    keeps (eq. 4.7), whether it has a person prior (`person`), and the training bodies'
    mean limb lengths (mm) with each limb as a fraction of the leg (thigh + lower leg,
    the mean of both sides), or None for a model without lengths."""
    seg = model.segments
    if seg is None:
        actions = [{"name": "", "frames": model.F, "cyclic": bool(model.cyclic), "dims": model.b}]
    else:
        dims = [model.b] * len(seg.names) if seg.dims is None else [int(x) for x in np.asarray(seg.dims)]
        actions = [
            {"name": n, "frames": int(f), "cyclic": bool(c), "dims": k}
            for n, f, c, k in zip(seg.names, np.asarray(seg.length), np.asarray(seg.cyclic), dims)
        ]
    out = {
        "actions": actions,
        "b": model.b,
        "F": model.F,
        "d": int(model.d),
        "fps": None if model.fps is None else float(model.fps),
        "explained": float(model.space.explained),
        "person_prior": model.person_cov is not None,
        "limb_lengths_mm": None,
        "limb_proportions": None,
    }
    if model.lengths is not None:
        L = np.asarray(model.lengths, float)
        idx = body.LIMB_INDEX
        leg = 0.5 * sum(L[idx[f"{side}_{part}"]] for side in ("l", "r") for part in ("thigh", "leg"))
        out["limb_lengths_mm"] = {n: round(1000.0 * float(v), 2) for n, v in zip(body.LIMB_NAMES, L)}
        out["limb_proportions"] = {n: round(float(v / leg), 4) for n, v in zip(body.LIMB_NAMES, L)}
    return out
