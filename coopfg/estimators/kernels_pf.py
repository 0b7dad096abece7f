"""The compiled epoch of ``pf``, the bootstrap particle filter (its equations and numpy
path: :mod:`coopfg.baselines.pf`; tested equal to 1e-9).

One call advances every run's particles by one epoch, given that epoch's draws: propagate
each particle through the motion model with its noise, weight it by the fixes and the
ranges, read the weighted moments, and resample (systematic) where the effective sample
size fell below ``resample_below`` of the particles. The draws come from the caller, so the
kernel and the numpy path run on the same random numbers.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from coopfg.estimators.kernels import MOTION_CV


@njit(cache=True, nogil=True)
def _propagate(x, eps, motion, F, odom, sd, K, Lc, Sinv, G, fix, fix_ok, n):
    """One particle x (D,) of one run through one step of the motion model, in place;
    returns the log-weight of the CV model's fixes, which enter its proposal (the numpy
    path's :func:`coopfg.baselines.pf.propagate`)."""
    lw = 0.0
    for a in range(x.shape[0] // n):
        o = a * n
        if motion == MOTION_CV:
            # x holds [p, v-hat]: the position sampled, the velocity's conditional mean
            mp0 = F[0, 0] * x[o] + F[0, 1] * x[o + 1] + F[0, 2] * x[o + 2] + F[0, 3] * x[o + 3]
            mp1 = F[1, 0] * x[o] + F[1, 1] * x[o + 1] + F[1, 2] * x[o + 2] + F[1, 3] * x[o + 3]
            mv0 = F[2, 0] * x[o] + F[2, 1] * x[o + 1] + F[2, 2] * x[o + 2] + F[2, 3] * x[o + 3]
            mv1 = F[3, 0] * x[o] + F[3, 1] * x[o + 1] + F[3, 2] * x[o + 2] + F[3, 3] * x[o + 3]
            p0, p1 = mp0, mp1
            if fix_ok[a]:
                d0, d1 = fix[a, 0] - mp0, fix[a, 1] - mp1
                lw += -0.5 * (d0 * (Sinv[a, 0, 0] * d0 + Sinv[a, 0, 1] * d1)
                              + d1 * (Sinv[a, 1, 0] * d0 + Sinv[a, 1, 1] * d1))
                p0 += K[a, 0, 0] * d0 + K[a, 0, 1] * d1
                p1 += K[a, 1, 0] * d0 + K[a, 1, 1] * d1
            p0 += Lc[a, 0, 0] * eps[o] + Lc[a, 0, 1] * eps[o + 1]
            p1 += Lc[a, 1, 0] * eps[o] + Lc[a, 1, 1] * eps[o + 1]
            e0, e1 = p0 - mp0, p1 - mp1
            x[o], x[o + 1] = p0, p1
            x[o + 2] = mv0 + G[a, 0, 0] * e0 + G[a, 0, 1] * e1
            x[o + 3] = mv1 + G[a, 1, 0] * e0 + G[a, 1, 1] * e1
        else:
            # x * u * Exp(n), n = sd * eps (body frame at the new pose)
            th = x[o + 2]
            c, s = math.cos(th), math.sin(th)
            ux, uy = odom[a, 0], odom[a, 1]
            px = x[o] + (c * ux - s * uy)
            py = x[o + 1] + (s * ux + c * uy)
            th = th + odom[a, 2]
            nu = sd[a, 0] * eps[o]
            nv = sd[a, 1] * eps[o + 1]
            phi = sd[a, 2] * eps[o + 2]
            if abs(phi) < 1e-6:
                ca, cb = 1.0 - phi * phi / 6, phi / 2
            else:
                ca, cb = math.sin(phi) / phi, (1.0 - math.cos(phi)) / phi
            ex, ey = ca * nu - cb * nv, cb * nu + ca * nv
            c, s = math.cos(th), math.sin(th)
            x[o] = px + (c * ex - s * ey)
            x[o + 1] = py + (s * ex + c * ey)
            x[o + 2] = th + phi
    return lw


@njit(cache=True, nogil=True)
def _range_log_likelihood(q, std, share, scale):
    """log p(r | d) up to a constant, q = (r - d)^2 / std^2 (module docstring of
    :mod:`coopfg.baselines.pf`)."""
    if share == 0.0:
        return -0.5 * q
    a = math.log(1.0 - share) - 0.5 * q - math.log(std)
    b = math.log(share) - 0.5 * q / (scale * scale) - math.log(scale * std)
    m = max(a, b)
    return m + math.log(math.exp(a - m) + math.exp(b - m))


@njit(cache=True, nogil=True)
def pf_epoch(X, logw, eps, u, motion, F, odom, sd, K, Lc, Sinv, G, n, fix, fix_ok, fix_var,
             ranges, rng_ok, range_std, links, share, scale, resample_below, out_x, out_P,
             resampled, ancestors):  # fmt: skip
    """One epoch of every run (module docstring): X (R, M, D) and logw (R, M) in place;
    out_x (R, N, n), out_P (R, N, n, n) the weighted moments, resampled (R,) whether each
    run resampled."""
    R, M, D = X.shape
    N = D // n
    E = links.shape[0]
    w = np.empty(M)
    c = np.empty(M)
    idx = np.empty(M, np.int64)
    Y = np.empty((M, D))
    for r in range(R):
        for i in range(M):
            lw = logw[r, i] + _propagate(X[r, i], eps[r, i], motion, F, odom[r], sd, K[r],
                                         Lc[r], Sinv[r], G[r], fix[r], fix_ok[r], n)
            for a in range(N if motion != MOTION_CV else 0):  # CV: in the proposal
                if fix_ok[r, a]:
                    dx = fix[r, a, 0] - X[r, i, a * n]
                    dy = fix[r, a, 1] - X[r, i, a * n + 1]
                    lw += -0.5 * (dx * dx + dy * dy) / fix_var[r, a]
            for e in range(E):
                if rng_ok[r, e]:
                    s, t = links[e, 0], links[e, 1]
                    dx = X[r, i, s * n] - X[r, i, t * n]
                    dy = X[r, i, s * n + 1] - X[r, i, t * n + 1]
                    v = ranges[r, e] - math.sqrt(dx * dx + dy * dy)
                    std = range_std[r, e]
                    lw += _range_log_likelihood(v * v / (std * std), std, share, scale)
            w[i] = lw
        m = w[0]
        for i in range(1, M):
            m = max(m, w[i])
        total = 0.0
        for i in range(M):
            w[i] = math.exp(w[i] - m)
            total += w[i]
            c[i] = total
        sq = 0.0
        for i in range(M):
            w[i] = w[i] / total
            c[i] = c[i] / total
            sq += w[i] * w[i]
        _moments(X[r], w, n, out_x[r], out_P[r])
        if 1.0 / sq < resample_below * M:
            j = 0
            for i in range(M):
                pos = (u[r] + i) / M
                while j < M - 1 and c[j] < pos:
                    j += 1
                idx[i] = j
            for i in range(M):
                ancestors[r, i] = idx[i]
                for d in range(D):
                    Y[i, d] = X[r, idx[i], d]
            for i in range(M):
                for d in range(D):
                    X[r, i, d] = Y[i, d]
                logw[r, i] = 0.0
            resampled[r] = True
        else:
            for i in range(M):
                logw[r, i] = math.log(w[i])
                ancestors[r, i] = i
            resampled[r] = False


@njit(cache=True, nogil=True)
def _moments(Xr, w, n, out_x, out_P):
    """Each agent's weighted mean and covariance; with n = 3 (unicycle) the heading's mean
    is circular and its deviations wrapped to (-pi, pi]."""
    M, D = Xr.shape
    N = D // n
    dev = np.empty(n)
    for a in range(N):
        o = a * n
        for d in range(n):
            acc = 0.0
            for i in range(M):
                acc += w[i] * Xr[i, o + d]
            out_x[a, d] = acc
        if n == 3:
            cs = 0.0
            sn = 0.0
            for i in range(M):
                cs += w[i] * math.cos(Xr[i, o + 2])
                sn += w[i] * math.sin(Xr[i, o + 2])
            out_x[a, 2] = math.atan2(sn, cs)
        for p in range(n):
            for q in range(n):
                out_P[a, p, q] = 0.0
        for i in range(M):
            for d in range(n):
                dev[d] = Xr[i, o + d] - out_x[a, d]
            if n == 3:
                dev[2] = math.pi - ((math.pi - dev[2]) % (2 * math.pi))
            for p in range(n):
                for q in range(n):
                    out_P[a, p, q] += w[i] * dev[p] * dev[q]
