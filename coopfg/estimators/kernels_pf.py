"""The compiled epoch of ``pf``, the bootstrap particle filter (its equations and numpy
path: :mod:`coopfg.baselines.pf`; tested equal to 1e-9).

One call advances every run's particles by one epoch, given that epoch's draws: propagate
each particle through the motion model with its noise, weight it by the fixes and the
ranges, read the weighted moments, and resample (systematic) where the effective sample
size fell below ``resample_below`` of the particles. The marginalized anchors' Gaussians
(one per particle) are predicted, fixed and ranged in closed form (their equations and
numpy path: :mod:`coopfg.baselines.pf_anchors`). The draws come from the caller, so the
kernel and the numpy path run on the same random numbers.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from coopfg.estimators.kernels import (
    MOTION_CV,
    _add_unicycle_noise,
    _cv_state_step,
    _shear_block,
    _unicycle_state_step,
)


@njit(cache=True, nogil=True)
def _propagate(x, eps, motion, F, odom, sd, K, Lc, Sinv, G, fix, fix_ok, fix_var, n,
               sampled):  # fmt: skip
    """One particle x (D,) of one run through one step of the motion model, in place, its
    ``sampled`` agents only (the marginalized anchors are left to :func:`_anchor_step`);
    returns the log-weight of the fixes, which enter the proposal (the numpy path's
    :func:`coopfg.baselines.pf.propagate`)."""
    lw = 0.0
    for a in range(x.shape[0] // n):
        if not sampled[a]:
            continue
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
            # x * u * Exp(n): phi from its prior, n_xy from its prior or, with a fix, its
            # exact posterior given phi (numpy path: coopfg.baselines.pf.unicycle_proposal)
            th = x[o + 2]
            c, s = math.cos(th), math.sin(th)
            ux, uy = odom[a, 0], odom[a, 1]
            px = x[o] + (c * ux - s * uy)
            py = x[o + 1] + (s * ux + c * uy)
            th = th + odom[a, 2]
            phi = sd[a, 2] * eps[o + 2]
            if abs(phi) < 1e-6:
                va, vb = 1.0 - phi * phi / 6, phi / 2
            else:
                va, vb = math.sin(phi) / phi, (1.0 - math.cos(phi)) / phi
            c, s = math.cos(th), math.sin(th)
            a00, a01 = c * va - s * vb, -c * vb - s * va
            a10, a11 = s * va + c * vb, -s * vb + c * va
            g0, g1 = sd[a, 0] * sd[a, 0], sd[a, 1] * sd[a, 1]
            nu, nv = sd[a, 0] * eps[o], sd[a, 1] * eps[o + 1]
            if fix_ok[a]:
                d0, d1 = fix[a, 0] - px, fix[a, 1] - py
                s00 = a00 * g0 * a00 + a01 * g1 * a01 + fix_var[a]
                s01 = a00 * g0 * a10 + a01 * g1 * a11
                s11 = a10 * g0 * a10 + a11 * g1 * a11 + fix_var[a]
                det = s00 * s11 - s01 * s01
                i00, i01, i11 = s11 / det, -s01 / det, s00 / det
                lw += -0.5 * (d0 * (i00 * d0 + i01 * d1) + d1 * (i01 * d0 + i11 * d1)) \
                    - 0.5 * math.log(det)
                # K = Dg A' S^-1
                k00 = g0 * (a00 * i00 + a10 * i01)
                k01 = g0 * (a00 * i01 + a10 * i11)
                k10 = g1 * (a01 * i00 + a11 * i01)
                k11 = g1 * (a01 * i01 + a11 * i11)
                # C = Dg - K A Dg, its Cholesky factor
                c00 = g0 - (k00 * a00 + k01 * a10) * g0
                c10 = -(k10 * a00 + k11 * a10) * g0
                c11 = g1 - (k10 * a01 + k11 * a11) * g1
                l00 = math.sqrt(c00)
                l10 = c10 / l00
                l11 = math.sqrt(c11 - l10 * l10)
                nu = k00 * d0 + k01 * d1 + l00 * eps[o]
                nv = k10 * d0 + k11 * d1 + (l10 * eps[o] + l11 * eps[o + 1])
            x[o] = px + (a00 * nu + a01 * nv)
            x[o + 1] = py + (a10 * nu + a11 * nv)
            x[o + 2] = th + phi
    return lw


@njit(cache=True, nogil=True)
def _anchor_step(x, P, anchors, motion, F, Q_cv, odom, sd, fix, fix_ok, fix_var, n, Kf, T):
    """Steps 1-2 of :mod:`coopfg.baselines.pf_anchors` for one particle: its anchors' means
    (their slots of x) and joint covariance P (A n, A n) predicted and fixed, in place;
    returns the fixes' log predictive density. Kf (A n, 2), T (A n, A n): work arrays. The
    prediction is the central EKF's, one anchor's block of the joint P at a time
    (:func:`coopfg.estimators.kernels._shear_block`)."""
    A = anchors.shape[0]
    m = A * n
    for j in range(A):
        a, b = anchors[j], j * n
        o = a * n
        if motion == MOTION_CV:
            b00, b01, b10, b11 = _cv_state_step(x, o, F)
            _shear_block(P, b, n, b00, b01, b10, b11)
            for p in range(n):
                for q in range(n):
                    P[b + p, b + q] += Q_cv[p, q]
        else:
            wx, wy = _unicycle_state_step(x, o, odom[a, 0], odom[a, 1], odom[a, 2])
            _shear_block(P, b, n, -wy, 0.0, wx, 0.0)
            _add_unicycle_noise(P, b, x[o + 2], sd[a, 0] ** 2, sd[a, 1] ** 2, sd[a, 2] ** 2)
    lw = 0.0
    for j in range(A):
        a = anchors[j]
        if not fix_ok[a]:
            continue
        c = j * n
        o = a * n
        s00 = P[c, c] + fix_var[a]
        s01 = P[c, c + 1]
        s11 = P[c + 1, c + 1] + fix_var[a]
        det = s00 * s11 - s01 * s01
        i00, i01, i11 = s11 / det, -s01 / det, s00 / det
        d0, d1 = fix[a, 0] - x[o], fix[a, 1] - x[o + 1]
        lw += -0.5 * (d0 * (i00 * d0 + i01 * d1) + d1 * (i01 * d0 + i11 * d1)) \
            - 0.5 * math.log(det)
        for p in range(m):  # K = P H' S^-1
            Kf[p, 0] = P[p, c] * i00 + P[p, c + 1] * i01
            Kf[p, 1] = P[p, c] * i01 + P[p, c + 1] * i11
        for jj in range(A):
            for d in range(n):
                p = jj * n + d
                x[anchors[jj] * n + d] += Kf[p, 0] * d0 + Kf[p, 1] * d1
        for p in range(m):
            for q in range(m):
                T[p, q] = P[p, q] - (Kf[p, 0] * P[q, c] + Kf[p, 1] * P[q, c + 1])
        for p in range(m):
            for q in range(m):
                P[p, q] = 0.5 * (T[p, q] + T[q, p])
    return lw


@njit(cache=True, nogil=True)
def _anchor_range(x, P, anchors, n, s, t, r, std, share, scale, h, g):
    """Step 3 of :mod:`coopfg.baselines.pf_anchors` for one particle and one usable range
    of the link (s, t) with an anchor: the anchors' means and P updated in place (moment
    matched over the mixture's two components); returns the range's log predictive
    density. h, g: work arrays (A n,)."""
    A = anchors.shape[0]
    m = A * n
    dx = x[s * n] - x[t * n]
    dy = x[s * n + 1] - x[t * n + 1]
    rho = math.sqrt(dx * dx + dy * dy)
    if rho <= 0.0:
        return 0.0
    ux, uy = dx / rho, dy / rho
    for p in range(m):
        h[p] = 0.0
    for j in range(A):
        if anchors[j] == s:
            h[j * n] += ux
            h[j * n + 1] += uy
        if anchors[j] == t:
            h[j * n] -= ux
            h[j * n + 1] -= uy
    S0 = 0.0
    for p in range(m):
        acc = 0.0
        for q in range(m):
            acc += P[p, q] * h[q]
        g[p] = acc
    for p in range(m):
        S0 += h[p] * g[p]
    nu = r - rho
    var = std * std
    S1, S2 = S0 + var, S0 + scale * scale * var
    c1 = math.log(1.0 - share) - 0.5 * nu * nu / S1 - 0.5 * math.log(S1)
    if share == 0.0:
        ll, b1 = c1, 1.0
    else:
        c2 = math.log(share) - 0.5 * nu * nu / S2 - 0.5 * math.log(S2)
        mx = max(c1, c2)
        ll = mx + math.log(math.exp(c1 - mx) + math.exp(c2 - mx))
        b1 = math.exp(c1 - ll)
    b2 = 1.0 - b1
    a = b1 / S1 + b2 / S2
    b = b1 / (S1 * S1) + b2 / (S2 * S2)
    kappa = a - nu * nu * (b - a * a)
    for j in range(A):
        for d in range(n):
            x[anchors[j] * n + d] += g[j * n + d] * (nu * a)
    for p in range(m):
        for q in range(m):
            P[p, q] -= g[p] * g[q] * kappa
    return ll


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
             ranges, rng_ok, range_std, links, share, scale, resample_below, sampled, anchors,
             PA, Q_cv, out_x, out_P, resampled, ancestors):  # fmt: skip
    """One epoch of every run (module docstring): X (R, M, D), logw (R, M) and the anchors'
    covariances PA (R, M, A n, A n; unused without anchors) in place; out_x (R, N, n),
    out_P (R, N, n, n) the weighted moments, resampled (R,) whether each run resampled,
    ancestors (R, M) each particle's."""
    R, M, D = X.shape
    E = links.shape[0]
    A = anchors.shape[0]
    m = A * n
    is_anchor = np.zeros(D // n, np.bool_)
    for j in range(A):
        is_anchor[anchors[j]] = True
    w = np.empty(M)
    c = np.empty(M)
    idx = np.empty(M, np.int64)
    Y = np.empty((M, D))
    YP = np.empty((M, m, m))
    Kf = np.empty((m, 2))
    T = np.empty((m, m))
    h = np.empty(m)
    g = np.empty(m)
    for r in range(R):
        for i in range(M):
            lw = logw[r, i] + _propagate(X[r, i], eps[r, i], motion, F, odom[r], sd, K[r],
                                         Lc[r], Sinv[r], G[r], fix[r], fix_ok[r], fix_var[r],
                                         n, sampled)  # fmt: skip
            if A > 0:
                lw += _anchor_step(X[r, i], PA[r, i], anchors, motion, F, Q_cv, odom[r], sd,
                                   fix[r], fix_ok[r], fix_var[r], n, Kf, T)  # fmt: skip
            for e in range(E):
                if rng_ok[r, e]:
                    s, t = links[e, 0], links[e, 1]
                    if is_anchor[s] or is_anchor[t]:
                        lw += _anchor_range(X[r, i], PA[r, i], anchors, n, s, t, ranges[r, e],
                                            range_std[r, e], share[r, e], scale, h, g)
                        continue
                    dx = X[r, i, s * n] - X[r, i, t * n]
                    dy = X[r, i, s * n + 1] - X[r, i, t * n + 1]
                    v = ranges[r, e] - math.sqrt(dx * dx + dy * dy)
                    std = range_std[r, e]
                    lw += _range_log_likelihood(v * v / (std * std), std, share[r, e], scale)
            w[i] = lw
        m_ = w[0]
        for i in range(1, M):
            m_ = max(m_, w[i])
        total = 0.0
        for i in range(M):
            w[i] = math.exp(w[i] - m_)
            total += w[i]
            c[i] = total
        sq = 0.0
        for i in range(M):
            w[i] = w[i] / total
            c[i] = c[i] / total
            sq += w[i] * w[i]
        _moments(X[r], w, n, out_x[r], out_P[r])
        for j in range(A):  # sum_i w^i P^i of each anchor's block
            b, a = j * n, anchors[j]
            for i in range(M):
                for p in range(n):
                    for q in range(n):
                        out_P[r, a, p, q] += w[i] * PA[r, i, b + p, b + q]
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
                for p in range(m):
                    for q in range(m):
                        YP[i, p, q] = PA[r, idx[i], p, q]
            for i in range(M):
                for d in range(D):
                    X[r, i, d] = Y[i, d]
                for p in range(m):
                    for q in range(m):
                        PA[r, i, p, q] = YP[i, p, q]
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
