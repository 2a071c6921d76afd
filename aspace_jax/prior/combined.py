"""Models of several actions (thesis §4.4 for each action, one shared aSpace): the
fields of models of one action laid end to end along the frame axis, Ψ̄ = [Ψ̄_walk;
Ψ̄_run; …], with `action_model.Segments` saying which frames are which action's; and the
way back, one action's model out of such a model.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from aspace_jax.prior.action_model import ActionModel, make_segments


def combine(models, names, dims=None) -> ActionModel:
    """One model of several actions from models of one action each that share an aSpace
    (`from_motions.learn_from_motions(..., space=)`): their fields laid end to end along the frame axis
    with `Segments` naming the actions.  models: list of ActionModel (same space, d and
    fps); names: their action names; dims: (A,) the leading directions each action moves
    in (`Segments.dims`), or None (all).  -> ActionModel with F = Σ F_a.

    The generic PF's covariance and the mean limb lengths are averaged over the actions
    (each action counts once)."""
    models, names = list(models), [str(n) for n in names]
    if len(models) != len(names) or not models:
        raise ValueError(f"combine: expected one name per model, got {len(models)} models and names {names}")
    if len(set(names)) != len(names) or any(not n for n in names):
        raise ValueError(f"combine: action names must be distinct and non-empty, got {names}")
    first = models[0]
    for n, m in zip(names, models):
        if m.segments is not None:
            raise ValueError(f"combine: model {n!r} already holds several actions; combine models of one action")
        if m.b != first.b or not np.allclose(np.asarray(m.space.basis), np.asarray(first.space.basis)):
            raise ValueError(
                f"combine: model {n!r} lives in another aSpace; train every action in one shared "
                f"aSpace (learn_from_motions(..., space=...))"
            )
        if int(m.d) != int(first.d):
            raise ValueError(f"combine: model {n!r} has d={int(m.d)}, the first has d={int(first.d)}")
        if (m.fps is None) != (first.fps is None) or (m.fps is not None and float(m.fps) != float(first.fps)):
            raise ValueError(f"combine: model {n!r} has another frame rate than the first")
    if dims is not None:
        dims = [int(v) for v in np.asarray(dims).ravel()]
        if len(dims) != len(models) or any(not 1 <= v <= first.b for v in dims):
            raise ValueError(
                f"combine: dims must give each of the {len(models)} actions 1 to b={first.b} directions, got {dims}"
            )
    cat = lambda f: jnp.concatenate([getattr(m, f) for m in models], axis=0)
    lengths = [m.lengths for m in models if m.lengths is not None]
    return ActionModel(
        mean=cat("mean"),
        sigma=cat("sigma"),
        direction=cat("direction"),
        noise_cov=cat("noise_cov"),
        noise_chol=cat("noise_chol"),
        generic_cov=jnp.mean(jnp.stack([m.generic_cov for m in models]), axis=0),
        cyclic=jnp.asarray(any(bool(m.cyclic) for m in models)),
        d=first.d,
        space=first.space,
        lengths=jnp.mean(jnp.stack(lengths), axis=0) if len(lengths) == len(models) else None,
        fps=first.fps,
        segments=make_segments(names, [m.F for m in models], [bool(m.cyclic) for m in models], dims),
    )


def split(model: ActionModel) -> list:
    """The models of one action each that `combine` laid end to end (a model of one
    action: [model]).  Their generic covariance and limb lengths are the combined
    model's.  -> list of ActionModel, in the model's action order."""
    if model.segments is None:
        return [model]
    seg = model.segments
    out = []
    for a in range(len(seg.names)):
        s, L = int(seg.start[a]), int(seg.length[a])
        out.append(
            model._replace(
                mean=model.mean[s : s + L],
                sigma=model.sigma[s : s + L],
                direction=model.direction[s : s + L],
                noise_cov=model.noise_cov[s : s + L],
                noise_chol=model.noise_chol[s : s + L],
                cyclic=jnp.asarray(bool(seg.cyclic[a])),
                segments=None,
            )
        )
    return out


def select(model: ActionModel, action: str) -> ActionModel:
    """The model of one named action of a model of several.  ValueError naming the
    actions there are when ``action`` is not one of them."""
    names = model.action_names
    if action not in names:
        raise ValueError(f"action: the model has actions {list(names)}, got {action!r}")
    return split(model)[names.index(action)]
