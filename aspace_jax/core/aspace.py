"""The action space (aSpace): per-action PCA of 36-D postures (thesis §4.2, eq. 4.4-4.8).

Distances between postures in the aSpace are Mahalanobis with the PCA eigenvalues
(diagonal).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from aspace_jax.core import body
from aspace_jax.core.files import atomic_write

FORMAT_VERSION = 1
# Eigenvalues below this are treated as this: keeps Mahalanobis distances finite when a
# training set happens to be degenerate along a kept direction.
_MIN_EIGVAL = 1e-12


class ASpace(NamedTuple):
    """A fitted aSpace (a pytree of arrays).

    mean: (36,) mean posture ψ̄ (eq. 4.4);  basis: (36, b) eigenvectors u_1..u_b as
    columns (eq. 4.5);  eigvals: (b,) their eigenvalues λ_1..λ_b;  explained: () the
    fraction of the total variance kept, Σ_{i≤b} λ_i / λ_T (eq. 4.6-4.7);
    all_eigvals: (36,) every eigenvalue, largest first (for b-selection tables).
    """

    mean: jnp.ndarray
    basis: jnp.ndarray
    eigvals: jnp.ndarray
    explained: jnp.ndarray
    all_eigvals: jnp.ndarray

    @property
    def b(self) -> int:
        return int(self.basis.shape[-1])


def fit(postures, b: int | None = None, var: float | None = None) -> ASpace:
    """PCA of the training postures (eq. 4.4-4.7).  postures (M,36) -> ASpace.

    Exactly one of ``b`` (number of dimensions) or ``var`` (variance fraction in (0,1],
    eq. 4.7: the smallest b with Σλ_i/λ_T ≥ var) may be given; with neither, var=0.95.
    The covariance uses 1/M (eq. 4.4).  Eigenvector signs are fixed so the entry of
    largest magnitude is positive, so fits are reproducible across platforms.
    """
    X = np.asarray(postures, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != body.N_PARAMS:
        raise ValueError(f"postures: expected shape (M, {body.N_PARAMS}), got {X.shape}")
    if X.shape[0] < 2:
        raise ValueError(f"postures: need at least 2 postures to fit an aSpace, got {X.shape[0]}")
    if not np.all(np.isfinite(X)):
        raise ValueError("postures: contains NaN or inf")
    if b is not None and var is not None:
        raise ValueError("give either b or var, not both")
    mean = X.mean(axis=0)
    C = (X - mean).T @ (X - mean) / X.shape[0]
    w, V = np.linalg.eigh(C)
    order = np.argsort(w)[::-1]
    w = np.clip(w[order], 0.0, None)
    V = V[:, order]
    signs = np.sign(V[np.argmax(np.abs(V), axis=0), np.arange(V.shape[1])])
    V = V * np.where(signs == 0, 1.0, signs)
    total = w.sum()
    cum = np.cumsum(w) / (total if total > 0 else 1.0)
    if b is None:
        var = 0.95 if var is None else float(var)
        if not 0.0 < var <= 1.0:
            raise ValueError(f"var: expected a fraction in (0, 1], got {var}")
        b = int(np.searchsorted(cum, var - 1e-12) + 1)
    b = int(b)
    if not 1 <= b <= body.N_PARAMS:
        raise ValueError(f"b: expected 1 <= b <= {body.N_PARAMS}, got {b}")
    return ASpace(
        mean=jnp.asarray(mean),
        basis=jnp.asarray(V[:, :b]),
        eigvals=jnp.asarray(np.maximum(w[:b], _MIN_EIGVAL)),
        explained=jnp.asarray(cum[b - 1]),
        all_eigvals=jnp.asarray(w),
    )


def fit_nested(groups, b: Sequence[int]) -> ASpace:
    """One aSpace for several groups of postures (actions), nested: the first group's
    PCA (its mean and b[0] directions, eq. 4.4-4.7), then for each later group the
    principal directions of what the directions so far leave of its postures (their
    residuals, uncentred, so their offset from the mean is one of them).

    groups: list of (M_g,36) postures; b: directions per group.  -> ASpace with Σ b
    orthonormal columns.  eigvals: the first group's eigenvalues for its directions, then
    each later group's residual second moments for its own: every coordinate is scaled by
    the spread of the group it was made for.  explained / all_eigvals: over the union.

    Why nested rather than one PCA of the union: a joint PCA spends its leading
    directions on what tells the actions apart, so the first action (the walk) loses
    detail it had in its own aSpace; nested, the walk's coordinates are exactly those of
    its own aSpace and the other actions only add directions."""
    groups = [np.asarray(g, np.float64) for g in groups]
    b = [int(v) for v in b]
    if not groups or len(b) != len(groups):
        raise ValueError(f"b: expected one count per group of postures, got {b} for {len(groups)} groups")
    first = fit(groups[0], b=b[0])
    mean = np.asarray(first.mean)
    basis = [np.asarray(first.basis)]
    eig = [np.asarray(first.eigvals)]
    for g, k in zip(groups[1:], b[1:]):
        if not 1 <= k:
            raise ValueError(f"b: expected positive counts, got {b}")
        U = np.concatenate(basis, axis=1)
        r = (g - mean) - ((g - mean) @ U) @ U.T
        M = r.T @ r / r.shape[0]
        w, V = np.linalg.eigh(M)
        order = np.argsort(w)[::-1][:k]
        w, V = np.clip(w[order], 0.0, None), V[:, order]
        V = V - U @ (U.T @ V)  # exactly orthogonal to the directions so far
        V, _ = np.linalg.qr(V)
        signs = np.sign(V[np.argmax(np.abs(V), axis=0), np.arange(V.shape[1])])
        basis.append(V * np.where(signs == 0, 1.0, signs))
        eig.append(w)
    B = np.concatenate(basis, axis=1)
    if B.shape[1] > body.N_PARAMS:
        raise ValueError(f"b: {B.shape[1]} directions in all, at most {body.N_PARAMS}")
    X = np.concatenate(groups, axis=0)
    C = (X - X.mean(axis=0)).T @ (X - X.mean(axis=0)) / X.shape[0]
    all_w = np.clip(np.sort(np.linalg.eigvalsh(C))[::-1], 0.0, None)
    Xc = X - mean
    kept = np.sum((Xc @ B) ** 2) / max(np.sum(Xc**2), 1e-300)
    return ASpace(
        mean=jnp.asarray(mean),
        basis=jnp.asarray(B),
        eigvals=jnp.asarray(np.maximum(np.concatenate(eig), _MIN_EIGVAL)),
        explained=jnp.asarray(float(kept)),
        all_eigvals=jnp.asarray(all_w),
    )


def truncate(space: ASpace, b: int) -> ASpace:
    """The same aSpace keeping only its first b dimensions (b ≤ space.b)."""
    if not 1 <= b <= space.b:
        raise ValueError(f"b: expected 1 <= b <= {space.b}, got {b}")
    total = jnp.sum(space.all_eigvals)
    return space._replace(
        basis=space.basis[:, :b],
        eigvals=space.eigvals[:b],
        explained=jnp.sum(space.all_eigvals[:b]) / jnp.where(total > 0, total, 1.0),
    )


def explained_curve(space: ASpace):
    """Cumulative explained variance for b = 1..36 (eq. 4.7).  -> (36,)."""
    w = space.all_eigvals
    return jnp.cumsum(w) / jnp.maximum(jnp.sum(w), _MIN_EIGVAL)


def project(space: ASpace, psi):
    """Posture(s) into the aSpace (eq. 4.8).  psi (…,36) -> (…,b)."""
    return (jnp.asarray(psi) - space.mean) @ space.basis


def unproject(space: ASpace, x):
    """Linear back-projection ψ̄ + U x, without limb renormalisation.  x (…,b) -> (…,36)."""
    return space.mean + jnp.asarray(x) @ space.basis.T


def reconstruct(space: ASpace, x):
    """aSpace coordinates back to a valid posture: unproject, then unit-normalise each
    limb's 3-vector (§5.4).  x (…,b) -> ψ (…,36)."""
    return body.normalise_limbs(unproject(space, x))


def mahalanobis(space: ASpace, x, y, squared: bool = False):
    """Mahalanobis distance between aSpace points with the PCA eigenvalues as the
    (diagonal) covariance.  x, y (…,b) broadcastable -> (…,).

    ``squared=True`` returns Σ_j (x_j − y_j)² / λ_j without the square root.
    """
    d2 = jnp.sum((jnp.asarray(x) - jnp.asarray(y)) ** 2 / space.eigvals, axis=-1)
    if squared:
        return d2
    # sqrt has an infinite derivative at 0; nudge so gradients stay finite
    return jnp.sqrt(jnp.maximum(d2, 0.0) + 1e-30)


def reconstruction_error_mm(space: ASpace, psi, lengths, root=None, b=None):
    """Mean 3D joint error (eq. 6.1, mm) of posture(s) after an aSpace round trip.

    psi (…,36) unit-limb postures, lengths (12,) or (…,12) m, root (…,3) m or None
    (origin); b: keep only the first b coordinates (may be traced; None = all of
    ``space``).  The reference is FK of ψ itself with the same lengths and root, so only
    the aSpace truncation is measured, not the limb-length averaging.  -> (…,) mm.
    """
    psi = jnp.asarray(psi)
    root = jnp.zeros(psi.shape[:-1] + (3,), psi.dtype) if root is None else jnp.asarray(root)
    x = project(space, psi)
    if b is not None:
        # zeroing trailing coordinates equals truncating the basis, and keeps shapes fixed
        x = jnp.where(jnp.arange(space.b) < b, x, 0.0)
    ref = body.forward(psi, lengths, root)
    rec = body.forward(reconstruct(space, x), lengths, root)
    return 1000.0 * jnp.mean(jnp.linalg.norm(rec - ref, axis=-1), axis=-1)


def save(space: ASpace, path) -> None:
    """Write an ASpace to ``path`` (.npz), all at once (`files.atomic_write`)."""

    arrays = {k: np.asarray(v) for k, v in space._asdict().items()}
    atomic_write(
        path, lambda fh: np.savez(fh, kind=np.array("aspace"), format_version=np.array(FORMAT_VERSION), **arrays)
    )


def from_arrays(arrays, source="arrays", prefix: str = "") -> ASpace:
    """Build an ASpace from a mapping of arrays (an opened .npz), checking every field."""
    fields = {}
    for name in ASpace._fields:
        key = prefix + name
        if key not in arrays:
            raise ValueError(f"{source}: missing field {key!r} (not an aSpace file?)")
        fields[name] = jnp.asarray(arrays[key])
    if fields["basis"].ndim != 2 or fields["basis"].shape[0] != body.N_PARAMS:
        raise ValueError(f"{source}: field {prefix}basis has shape {fields['basis'].shape}, expected (36, b)")
    if fields["eigvals"].shape != (fields["basis"].shape[1],):
        raise ValueError(f"{source}: field {prefix}eigvals has shape {fields['eigvals'].shape}, expected (b,)")
    return ASpace(**fields)


def load(path) -> ASpace:
    """Read an ASpace written by `save`; ValueError naming the file if it is not one."""
    path = Path(path)
    with np.load(path, allow_pickle=False) as z:
        kind = str(z["kind"]) if "kind" in z else None
        if kind != "aspace":
            raise ValueError(f"{path}: field 'kind' is {kind!r}, expected 'aspace'")
        version = int(z["format_version"]) if "format_version" in z else None
        if version != FORMAT_VERSION:
            raise ValueError(f"{path}: field 'format_version' is {version}, expected {FORMAT_VERSION}")
        return from_arrays(z, source=str(path))


# one compilation serves every b (b is traced, see `aspace.reconstruction_error_mm`)
_errors_mm = jax.jit(reconstruction_error_mm)


def reconstruction_table(cycles: Sequence[np.ndarray], bs: Sequence[int] = tuple(range(1, 13))) -> dict:
    """For each b, the variance kept (eq. 4.7) and the mean reconstruction error (eq. 6.1).

    cycles: performances, each joints (T_i,15,3) in the performance frame.  The aSpace is
    fitted on all their postures; each performance is reconstructed with its own mean
    limb lengths and its own pelvis trajectory, and the reference is FK of its own ψ with
    those lengths (so the limb-length averaging does not count as aSpace error).
    Returns ``{"b": [...], "explained": [...] (fractions), "error_mm": [...] (mean over
    postures), "per_cycle_mm": [[...] per b] (mean per performance, for box plots),
    "postures": M, "cycles": P}``.
    """
    if len(cycles) == 0:
        raise ValueError("cycles: need at least one performance")
    joints = np.concatenate([np.asarray(c) for c in cycles])
    owner = np.concatenate([np.full(len(c), i) for i, c in enumerate(cycles)])
    psi = np.asarray(body.directions(joints))
    lengths = np.stack([np.asarray(body.limb_lengths(c)) for c in cycles])[owner]
    root = joints[:, body.PELVIS]
    full = fit(psi, b=max(bs))
    curve = np.asarray(explained_curve(full))
    out = {
        "b": [],
        "explained": [],
        "error_mm": [],
        "per_cycle_mm": [],
        "postures": int(len(psi)),
        "cycles": len(cycles),
    }
    counts = np.bincount(owner)
    for b in bs:
        err = np.asarray(_errors_mm(full, psi, lengths, root, int(b)))
        out["b"].append(int(b))
        out["explained"].append(float(curve[b - 1]))
        out["error_mm"].append(float(err.mean()))
        out["per_cycle_mm"].append([float(v) for v in np.bincount(owner, weights=err) / counts])
    return out


def complement(space: ASpace, delta):
    """δ with its aSpace component removed, (I − U Uᵀ) δ.  (…,36) -> (…,36)."""
    U = space.basis
    return delta - (delta @ U) @ U.T
