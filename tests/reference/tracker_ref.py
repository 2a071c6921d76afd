"""Plain NumPy twin of aspace_jax.tracker (Algorithm 5.1): loops over particles, joints
and windows, no vectorisation.

Random draws: `step` draws its uniforms and normals with jax.random from the same keys,
split in the same order, as the tracker's kernel (`aspace_jax.tracker.filter`,
`rejection`, `proposals`; JAX is used only as the random number generator here); every
computation on them is NumPy.  So on the same inputs the two must agree to rounding,
including the rejection rounds.
"""

import math

import jax
import numpy as np

from tests.reference import body_ref, model_ref

MIN_DEPTH = 1e-3


# --------------------------------------------------------------------------- weights


def stage_budgets(N, round_fraction, round_stages):
    """The redraw stages' sizes: ceil(round_fraction·N) (at most N), then halving
    (rounded up) while above min(first, 32), at most round_stages of them; the last
    size repeats until the frame is done."""
    first = max(1, min(N, math.ceil(round_fraction * N)))
    sizes = [first]
    while len(sizes) < round_stages and sizes[-1] > min(first, 32):
        sizes.append(max(min(first, 32), math.ceil(sizes[-1] / 2)))
    return sizes


def normalise(logw):
    lw = np.array(logw, dtype=float)
    lw[np.isnan(lw)] = -np.inf
    m = lw.max()
    if not np.isfinite(m):
        return np.full(len(lw), 1.0 / len(lw))
    w = np.array([math.exp(v - m) if np.isfinite(v) else 0.0 for v in lw])
    return w / w.sum()


def multinomial(logw, u):
    cdf = np.cumsum(normalise(logw))
    return np.array([min(int(np.searchsorted(cdf, x * cdf[-1], side="right")), len(cdf) - 1) for x in u])


def systematic(logw, u0, n):
    cdf = np.cumsum(normalise(logw))
    return np.array(
        [min(int(np.searchsorted(cdf, (i + u0) / n * cdf[-1], side="right")), len(cdf) - 1) for i in range(n)]
    )


def weighted_mean(particles, logw):
    w = normalise(logw)
    out = np.zeros(particles.shape[1])
    for n in range(len(w)):
        if w[n] > 0:
            out += w[n] * particles[n]
    return out


# --------------------------------------------------------------------------- dynamics


def match_probs(model, history, phi, alpha):
    """p(Ψ̄_i | Φ) for Φ = (history, φ) (eq. 5.4-5.5).  -> (F,)."""
    H = np.concatenate([history, phi[None]], axis=0)
    ls = model_ref.log_similarity(
        np.asarray(model.mean),
        np.asarray(model.direction),
        np.asarray(model.space.eigvals),
        H,
        bool(model.cyclic),
        alpha,
    )
    m = ls.max()
    p = np.exp(ls - m) if np.isfinite(m) else np.ones_like(ls)
    return p / p.sum()


def sample_index(p, u):
    cdf = np.cumsum(p)
    return min(int(np.searchsorted(cdf, u * cdf[-1], side="right")), len(p) - 1)


def successor(model, i):
    F = model.mean.shape[0]
    return (i + 1) % F if bool(model.cyclic) else min(i + 1, F - 1)


def propagate(model, phi, i, z, noise_scale):
    """eq. 5.6 for one particle."""
    nxt = successor(model, i)
    mean = np.asarray(model.mean)
    L = np.asarray(model.noise_chol)[nxt]
    return phi + (mean[nxt] - mean[i]) + noise_scale * (L @ z), nxt


def accept(model, phi, nxt, k, b_filt):
    """eq. 5.7 for one particle."""
    mean, sigma = np.asarray(model.mean), np.asarray(model.sigma)
    for j in range(b_filt):
        if not abs(phi[j] - mean[nxt, j]) < k * sigma[nxt, j]:
            return False
    return True


def nearest_admissible(model, phi, nxt, k, b_filt):
    """The point of eq. 5.7's box nearest to phi, 8 eps·(|mean| + width) inside each
    bound (one particle, one action)."""
    mean, sigma = np.asarray(model.mean), np.asarray(model.sigma)
    out = np.array(phi, float)
    eps = np.finfo(out.dtype).eps
    for j in range(b_filt):
        width = k * sigma[nxt, j]
        half = max(width - 8 * eps * (abs(mean[nxt, j]) + width), 0.0)
        out[j] = min(max(out[j], mean[nxt, j] - half), mean[nxt, j] + half)
    return out


# --------------------------------------------------------------------------- likelihood


def reconstruct(space, x):
    psi = np.asarray(space.mean) + np.asarray(space.basis) @ x
    out = np.zeros(36)
    for l in range(12):
        v = psi[3 * l : 3 * l + 3]
        n = math.sqrt(float(v @ v))
        out[3 * l : 3 * l + 3] = v / n if n > 1e-12 else 0.0
    return out


def project(cam, X):
    R, t, f, c = (np.asarray(a) for a in (cam.R, cam.t, cam.f, cam.c))
    out = np.zeros((X.shape[0], 2))
    for j in range(X.shape[0]):
        xc = R @ X[j] + t
        z = max(xc[2], MIN_DEPTH)
        out[j] = f * xc[:2] / z + c
    return out


def log_likelihood(space, particles, obs, ctx, gamma, unlabeled=False, reduction="sum"):
    """eq. 5.10: the observed points' distances summed (or averaged), metres at the
    pelvis depth."""
    pts, mask = np.asarray(obs.points2d), np.asarray(obs.mask)
    valid = [j for j in range(len(mask)) if mask[j] and np.all(np.isfinite(pts[j]))]
    cam = ctx.camera
    R, t = np.asarray(cam.R), np.asarray(cam.t)
    scale = max((R @ np.asarray(ctx.root) + t)[2], MIN_DEPTH) / float(cam.f)
    out = np.zeros(len(particles))
    if not valid:
        return out
    for n, x in enumerate(particles):
        psi = reconstruct(space, x)
        X = body_ref.forward(psi[None], np.asarray(ctx.lengths), np.asarray(ctx.root)[None])[0]
        P = project(cam, X)
        tot = 0.0
        for j in valid:
            if unlabeled:
                tot += min(math.dist(P[q], pts[j]) for q in range(P.shape[0]))
            else:
                tot += math.dist(P[j], pts[j])
        out[n] = -gamma * scale * (tot if reduction == "sum" else tot / len(valid))
    return out


# --------------------------------------------------------------------------- step


def step(state, obs, ctx, model, config, params, return_windows=False):
    """Algorithm 5.1 for one frame, mirroring the filter's random draws.
    -> (particles, log_weights, history, estimate, key, predictions, hit_bound), and the
    (N,) successor window of each slot's prediction with return_windows."""
    particles = np.asarray(state.particles, float)
    logw0 = np.asarray(state.log_weights, float)
    history = np.asarray(state.history, float)
    est0 = np.asarray(state.estimate, float)
    N, b = particles.shape
    dt = state.particles.dtype
    alpha, gamma, k, ns = (float(v) for v in params)
    key, k_pred = jax.random.split(state.key)
    k_res, k_first, k_loop = jax.random.split(k_pred, 3)
    if config.resampling == "multinomial":
        parents = multinomial(logw0, np.asarray(jax.random.uniform(k_res, (N,), dtype=dt)))
    else:
        parents = systematic(logw0, float(jax.random.uniform(k_res, (), dtype=dt)), N)

    predictions, hit = 1.0, 0.0
    windows = None
    if config.variant == "generic":
        vel = est0 - history[-1]
        z = np.asarray(jax.random.normal(k_first, (N, b), dtype=dt))
        L = np.linalg.cholesky(np.asarray(model.generic_cov))
        phi = np.array([particles[parents[n]] + vel + ns * (L @ z[n]) for n in range(N)])
    else:
        b_filt = min(int(config.b_filt), b)
        probs = [match_probs(model, history, particles[n], alpha) for n in range(N)]

        def predict(key_, pars):
            ku, kz = jax.random.split(key_)
            M = len(pars)
            u = np.asarray(jax.random.uniform(ku, (M,), dtype=dt))
            z = np.asarray(jax.random.normal(kz, (M, b), dtype=dt))
            res = []
            for m in range(M):
                i = sample_index(probs[pars[m]], u[m])
                p, nxt = propagate(model, particles[pars[m]], i, z[m], ns)
                res.append((p, accept(model, p, nxt, k, b_filt), nxt))
            return res

        first = predict(k_first, parents)
        phi = np.array([p for p, _, _ in first])
        ok = np.array([a for _, a, _ in first])
        windows = np.array([w for _, _, w in first])
        total = N
        if b_filt > 0 and config.max_rounds > 1:
            # stages with budgets D (the last one repeats), each D
            # i.i.d. predictions; the j-th accepted one fills the j-th pending slot; the
            # frame draws at most max_rounds·N predictions
            max_total = int(config.max_rounds) * N
            budgets = stage_budgets(N, float(config.round_fraction), int(config.round_stages))
            key_ = k_loop
            r = 0
            while True:
                pending = [n for n in range(N) if not ok[n]]
                if not pending or total >= max_total:
                    break
                D = budgets[min(r, len(budgets) - 1)]
                r += 1
                key_, k_par, k_p = jax.random.split(key_, 3)
                budget = min(D, max_total - total)
                pars = multinomial(logw0, np.asarray(jax.random.uniform(k_par, (D,), dtype=dt)))
                res = predict(k_p, pars)
                accepted = [j for j in range(budget) if res[j][1]]
                for n, j in zip(pending, accepted):
                    phi[n], ok[n], windows[n] = res[j][0], True, res[j][2]
                total += accepted[len(pending) - 1] + 1 if len(accepted) >= len(pending) else budget
            if config.fallback == "nearest":
                for n in range(N):
                    if not ok[n]:
                        phi[n] = nearest_admissible(model, phi[n], windows[n], k, b_filt)
        predictions = total / max(ok.sum(), 1)
        hit = float(np.mean(~ok))

    logw = log_likelihood(model.space, phi, obs, ctx, gamma, bool(config.unlabeled), config.reduction)
    est = weighted_mean(phi, logw)
    new_hist = np.concatenate([history[1:], est0[None]], axis=0)
    if return_windows:
        return phi, logw, new_hist, est, key, predictions, hit, windows
    return phi, logw, new_hist, est, key, predictions, hit
