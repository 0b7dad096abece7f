"""The compiled forms of the whole-team protocols ``bda``, ``dmv`` and ``gs-ci``, every run
of a team in numba (their numpy paths and the equations: :mod:`baselines.bda`,
:mod:`baselines.dmv`, :mod:`baselines.gs_ci`; tested equal to 1e-9). The motion model's
steps, the fix update and the joint update are the agents' and central kernels'
(:mod:`coopfg.estimators.kernels`).

``bda`` (Luft et al.): per run each agent's x_i, S_i, and per other agent k the factor
sigma_ik as exp(lam_ik) sigma_ik with sigma_ik's largest entry 1; per epoch every agent
propagates and takes its fix, then the ranges in link order are joint updates of the two
ends (mutual, where the exchange succeeds) or Schmidt updates of the source (one-way).

``dmv`` (Zhu & Kia): per run each agent's x_i, P_i, whether it is pristine, its exact
partner, the cross-covariance with it at their last exact update and its own map since;
per epoch the ranges in link order are exact joint updates where the cross-covariance is
known, else each end's CI update with the other's prior.

``gs-ci`` (Chang et al.): per run every agent's estimate of the whole team; per epoch every
block propagates, each agent takes its own fix and the ranges it fuses into its team
estimate, and the team estimates broadcast that epoch are fused by fixed-weight CI.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from coopfg.estimators.kernels import (
    MOTION_CV,
    _add_unicycle_noise,
    _along,
    _cv_state_step,
    _ekf_range_update,
    _fix_update,
    _joint_update,
    _line_of_sight,
    _shear_block,
    _unicycle_state_step,
)


@njit(cache=True, inline="always")
def _store_agents(xs, Ps, r, k, x, S):
    """Every agent's estimate x (N, n) and covariance S (N, n, n) as run r's epoch k."""
    for a in range(x.shape[0]):
        for p in range(x.shape[1]):
            xs[r, a, k, p] = x[a, p]
            for q in range(x.shape[1]):
                Ps[r, a, k, p, q] = S[a, p, q]


@njit(cache=True, inline="always")
def _shear_rows(A, nb, b00, b01, b10, b11):
    """A <- F A in place, F the motion Jacobian of :func:`_shear_block` (identity but for
    F[0:2, 2:] = B): rows 0 and 1 gain B A[2:, :]."""
    for j in range(A.shape[1]):
        A[0, j] += b00 * A[2, j] + (b01 * A[3, j] if nb == 4 else 0.0)
        A[1, j] += b10 * A[2, j] + (b11 * A[3, j] if nb == 4 else 0.0)


@njit(cache=True, inline="always")
def _predict(x, S, o, n, r, a, k, motion, F, Q, odom, density, dt):
    """Agent a's step k-1 -> k of run r in place on its block [o, o + n) of x and S (its
    own estimate: o = 0; a team estimate: o = a n), x <- f(x), S <- F S F' + Q (the CV
    model's F[k], Q[k], or the unicycle's odometry increment); returns the entries of B,
    F's one block off the identity (:func:`_shear_block`), for the factors F multiplies."""
    if motion == MOTION_CV:
        b00, b01, b10, b11 = _cv_state_step(x, o, F[k])
        _shear_block(S, o, n, b00, b01, b10, b11)
        for p in range(n):
            for q in range(n):
                S[o + p, o + q] += Q[k, p, q]
        return b00, b01, b10, b11
    wx, wy = _unicycle_state_step(x, o, odom[r, a, k, 0], odom[r, a, k, 1], odom[r, a, k, 2])
    _shear_block(S, o, n, -wy, 0.0, wx, 0.0)
    _add_unicycle_noise(S, o, x[o + 2], density[a, 0] * dt[k], density[a, 1] * dt[k],
                        density[a, 2] * dt[k])  # fmt: skip
    return -wy, 0.0, wx, 0.0


@njit(cache=True, inline="always")
def _fix_rows(A, Kf):
    """A <- (I - K H) A in place, H the position map, K (n, 2) a fix's gain."""
    n = A.shape[0]
    for q in range(A.shape[1]):
        a0, a1 = A[0, q], A[1, q]
        for p in range(n):
            A[p, q] -= Kf[p, 0] * a0 + Kf[p, 1] * a1


@njit(cache=True, inline="always")
def _normalise(A):
    """A divided by its largest absolute entry in place; returns that entry's log (0 for a
    zero A, left as it is): :func:`baselines.bda._normalise`."""
    c = 0.0
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            c = max(c, abs(A[i, j]))
    if c > 0.0:
        for i in range(A.shape[0]):
            for j in range(A.shape[1]):
                A[i, j] = A[i, j] / c
        return math.log(c)
    return 0.0


@njit(cache=True)
def _pair_scratch(n):
    """The scratch of an agent's fix and of :func:`_pair_update`, for n states: Kf (n, 2),
    W (8, n, n), Rf (2, 2) zero, X, Hrow, Kv (2n,), P, AP (2n, 2n), nz (4,)."""
    return (np.empty((n, 2)), np.empty((8, n, n)), np.zeros((2, 2)), np.empty(2 * n),
            np.empty(2 * n), np.empty(2 * n), np.empty((2 * n, 2 * n)),
            np.empty((2 * n, 2 * n)), np.empty(4, dtype=np.int64))  # fmt: skip


@njit(cache=True)
def _pair_update(x, S, i, j, r, vr, X, P, Hrow, nz, Kv, AP):
    """One EKF update of [x_i; x_j] with the range r = ||p_i - p_j|| + v (variance vr) into
    the scratch X (2n,), P (2n, 2n), whose cross block P[:n, n:] the caller has set
    (:func:`coopfg.estimators.ranging.joint_range_update`); x and S are read, not changed.
    Returns the range's NIS against the joint prediction."""
    n = x.shape[1]
    for a in range(n):
        X[a], X[n + a] = x[i, a], x[j, a]
        for b in range(n):
            P[n + b, a] = P[a, n + b]
            P[a, b], P[n + a, n + b] = S[i, a, b], S[j, a, b]
    d, ux, uy = _line_of_sight(X[0] - X[n], X[1] - X[n + 1])
    for a in range(2 * n):
        Hrow[a] = 0.0
    Hrow[0], Hrow[1], Hrow[n], Hrow[n + 1] = ux, uy, -ux, -uy
    nz[0], nz[1], nz[2], nz[3] = 0, 1, n, n + 1
    innovation = r - d
    var = _joint_update(X, P, Hrow, nz, innovation, vr, Kv, AP)
    return innovation * innovation / var


@njit(cache=True)
def _bda_update(x, S, sig, lam, i, j, both, r, vr, gate, X, P, Hrow, nz, Kv, AP):
    """The range r (variance vr) of link (i, j) into i, and into j where ``both``, in
    place (:meth:`baselines.bda.BDA._update`); returns its NIS and whether the gate passed
    it. X (2n,), P, AP (2n, 2n), Hrow, Kv (2n,), nz (4,) are scratch."""
    N, n = x.shape[0], x.shape[1]
    scale_c = math.exp(lam[i, j] + lam[j, i])
    for a in range(n):
        for b in range(n):
            c = 0.0
            for m in range(n):
                c += sig[i, j, a, m] * sig[j, i, b, m]
            P[a, n + b] = scale_c * c
    nis = _pair_update(x, S, i, j, r, vr, X, P, Hrow, nz, Kv, AP)
    if not nis <= gate:
        return nis, False
    ends = 2 if both else 1
    for e in range(ends):
        a, o = (i, 0) if e == 0 else (j, n)
        blk = np.empty((n, n))
        for p in range(n):
            for q in range(n):
                blk[p, q] = P[o + p, o + q]
        scale = blk @ np.linalg.inv(S[a])  # S_a+ (S_a-)^-1
        for m in range(N):
            if m == i or m == j:
                continue
            sig[a, m] = scale @ sig[a, m]
            lam[a, m] += _normalise(sig[a, m])
        for p in range(n):
            x[a, p] = X[o + p]
            for q in range(n):
                S[a, p, q] = blk[p, q]
    cross = np.empty((n, n))
    for p in range(n):
        for q in range(n):
            cross[p, q] = P[p, n + q]
    if both:
        sig[i, j] = cross
        for p in range(n):
            for q in range(n):
                sig[j, i, p, q] = 1.0 if p == q else 0.0
        lam[i, j] = lam[j, i] = 0.0
    else:  # exp(lam_ij) sig_ij = Sigma_ij+ (exp(lam_ji) sig_ji')^-1
        sig[i, j] = cross @ np.linalg.pinv(np.ascontiguousarray(sig[j, i].T))
        lam[i, j] = -lam[j, i]
    lam[i, j] += _normalise(sig[i, j])
    return nis, True


@njit(cache=True)
def _bda_run(r, x0, P0, fix, fix_ok, var_fix, ranges, range_ok, var_r, links, mutual,
             delivered, motion, F, Q, odom, density, dt, fuse_with_fix, gate, xs, Ps, nis_sum,
             nis_count, rejected):  # fmt: skip
    """Run ``r`` of :func:`bda_filter`."""
    N, n = x0.shape[1], x0.shape[2]
    K1 = fix.shape[2]
    x = np.empty((N, n))
    S = np.empty((N, n, n))
    sig = np.zeros((N, N, n, n))
    lam = np.zeros((N, N))
    Kf, W, Rf, X, Hrow, Kv, Pj, AP, nz = _pair_scratch(n)
    for a in range(N):
        for p in range(n):
            x[a, p] = x0[r, a, p]
            for q in range(n):
                S[a, p, q] = P0[r, a, p, q]
    for e in range(links.shape[0]):  # the target's factor is I, the source's zero
        for p in range(n):
            sig[links[e, 1], links[e, 0], p, p] = 1.0
    _store_agents(xs, Ps, r, 0, x, S)
    for k in range(1, K1):
        for a in range(N):
            b00, b01, b10, b11 = _predict(x[a], S[a], 0, n, r, a, k, motion, F, Q, odom,
                                          density, dt)  # fmt: skip
            for m in range(N):
                _shear_rows(sig[a, m], n, b00, b01, b10, b11)
                lam[a, m] += _normalise(sig[a, m])
            if fix_ok[r, a, k]:
                Rf[0, 0] = Rf[1, 1] = var_fix[r, a]
                _fix_update(x[a], S[a], fix[r, a, k, 0], fix[r, a, k, 1], Rf, Kf, W)
                for m in range(N):
                    _fix_rows(sig[a, m], Kf)
                    lam[a, m] += _normalise(sig[a, m])
        for e in range(links.shape[0]):
            s, t = links[e, 0], links[e, 1]
            if not range_ok[r, e, k]:
                continue
            free_s = fuse_with_fix or not fix_ok[r, s, k]
            free_t = fuse_with_fix or not fix_ok[r, t, k]
            if mutual[e]:
                go = (free_s or free_t) and delivered[r, s, t, k] and delivered[r, t, s, k]
            else:
                go = free_s and delivered[r, s, t, k]
            if not go:
                continue
            nis, passed = _bda_update(x, S, sig, lam, s, t, mutual[e], ranges[r, e, k],
                                      var_r[r, e], gate, X, Pj, Hrow, nz, Kv, AP)  # fmt: skip
            if not passed:
                rejected[r] += 1
                continue
            nis_sum[r, s, k] += nis
            nis_count[r, s, k] += 1
            if mutual[e]:
                nis_sum[r, t, k] += nis
                nis_count[r, t, k] += 1
        _store_agents(xs, Ps, r, k, x, S)


@njit(cache=True, nogil=True)
def bda_filter(start, stop, x0, P0, fix, fix_ok, var_fix, ranges, range_ok, var_r, links,
               mutual, delivered, motion, F, Q, odom, density, dt, fuse_with_fix, gate, xs, Ps,
               nis_sum, nis_count, rejected):  # fmt: skip
    """``bda`` over runs start..stop-1 (:meth:`baselines.bda.BDA.estimate`'s numpy path),
    without the GIL (:func:`coopfg.estimators.engine.run_split`). Arrays as
    :func:`coopfg.estimators.kernels.agents_filter`'s; links (E, 2) source, target, mutual
    (E,) bool; ``rejected`` (R,) the ranges the gate turned away."""
    for r in range(start, stop):
        _bda_run(r, x0, P0, fix, fix_ok, var_fix, ranges, range_ok, var_r, links, mutual,
                 delivered, motion, F, Q, odom, density, dt, fuse_with_fix, gate, xs, Ps,
                 nis_sum, nis_count, rejected)  # fmt: skip


# --- dmv ---------------------------------------------------------------------------------

#: no partner with a known cross-covariance (:data:`baselines.dmv.NONE`)
NONE = -1


@njit(cache=True)
def _dmv_ci(x, P, pbx, pby, Pb, r, vr, gate, K, W):
    """Agent a's CI update (x, P in place) with its partner's prior position (pbx, pby) and
    its covariance Pb (2, 2) (:func:`baselines.dmv.dmv_update`): returns the NIS against the
    two predictions taken independent, whether the gate passed it and whether it fused (a
    weight below 1)."""
    n = x.shape[0]
    d, hx, hy = _line_of_sight(x[0] - pbx, x[1] - pby)
    a = _along(P, hx, hy)
    Nj = _along(Pb, hx, hy) + vr
    nu = r - d
    nis = nu * nu / (a + Nj)
    if not nis <= gate:
        return nis, False, False
    g = a / Nj
    w = (n - 1) * g / (n * (g - 1.0)) if g > n else 1.0
    if not w < 1.0:
        return nis, True, False  # w = 1: no update
    for p in range(n):
        for q in range(n):
            P[p, q] = P[p, q] / w
    _ekf_range_update(x, P, hx, hy, nu, Nj / (1.0 - w), K, W)
    return nis, True, True


@njit(cache=True)
def _dmv_run(r, x0, P0, fix, fix_ok, var_fix, ranges, range_ok, var_r, links, mutual,
             delivered, motion, F, Q, odom, density, dt, fuse_with_fix, gate, small, full, xs,
             Ps, nis_sum, nis_count, rejected, sent):  # fmt: skip
    """Run ``r`` of :func:`dmv_filter`."""
    N, n = x0.shape[1], x0.shape[2]
    K1 = fix.shape[2]
    x = np.empty((N, n))
    P = np.empty((N, n, n))
    M = np.zeros((N, n, n))
    C0 = np.zeros((N, n, n))
    pristine = np.ones(N, dtype=np.bool_)
    partner = np.full(N, NONE, dtype=np.int64)
    broadcast = np.zeros(N, dtype=np.bool_)
    Kf, W, Rf, X, Hrow, Kv, Pj, AP, nz = _pair_scratch(n)
    prior_p = np.empty((N, 2))
    prior_P = np.empty((N, 2, 2))
    for a in range(N):
        for p in range(n):
            x[a, p] = x0[r, a, p]
            M[a, p, p] = 1.0
            for q in range(n):
                P[a, p, q] = P0[r, a, p, q]
    _store_agents(xs, Ps, r, 0, x, P)
    for k in range(1, K1):
        for a in range(N):
            b00, b01, b10, b11 = _predict(x[a], P[a], 0, n, r, a, k, motion, F, Q, odom,
                                          density, dt)  # fmt: skip
            _shear_rows(M[a], n, b00, b01, b10, b11)
            if fix_ok[r, a, k]:
                Rf[0, 0] = Rf[1, 1] = var_fix[r, a]
                _fix_update(x[a], P[a], fix[r, a, k, 0], fix[r, a, k, 1], Rf, Kf, W)
                _fix_rows(M[a], Kf)
        broadcast[:] = False
        for e in range(links.shape[0]):
            s, t = links[e, 0], links[e, 1]
            if not range_ok[r, e, k]:
                continue
            free_s = fuse_with_fix or not fix_ok[r, s, k]
            free_t = fuse_with_fix or not fix_ok[r, t, k]
            heard_s, heard_t = delivered[r, s, t, k], delivered[r, t, s, k]
            exact, again = False, False
            if mutual[e]:
                again = partner[s] == t and partner[t] == s
                known = again or pristine[s] or pristine[t]
                exact = heard_s and heard_t and (free_s or free_t) and known
                again = again and exact
                if exact:
                    sent[r, s] += full + (n * n if again else 0)
                    sent[r, t] += full + (n * n if again else 0)
            for a in (s, t):  # each CI end fuses the other's prior
                prior_p[a, 0], prior_p[a, 1] = x[a, 0], x[a, 1]
                for p in range(2):
                    for q in range(2):
                        prior_P[a, p, q] = P[a, p, q]
            for end in range(2 if mutual[e] else 1):
                a, b = (s, t) if end == 0 else (t, s)
                if exact:
                    continue
                broadcast[b] = True
                if not ((heard_s if end == 0 else heard_t) and (free_s if end == 0 else free_t)):
                    continue
                nis, passed, fused = _dmv_ci(x[a], P[a], prior_p[b, 0], prior_p[b, 1],
                                             prior_P[b], ranges[r, e, k], var_r[r, e], gate, Kf,
                                             W)  # fmt: skip
                if not passed:
                    rejected[r] += 1
                elif fused:
                    nis_sum[r, a, k] += nis
                    nis_count[r, a, k] += 1
                    pristine[a] = pristine[b] = False
                    partner[a] = NONE
            if exact:
                for p in range(n):  # the cross-covariance: M_s C0_s M_t' where known, else 0
                    for q in range(n):
                        c = 0.0
                        if again:
                            for u in range(n):
                                for v in range(n):
                                    c += M[s, p, u] * C0[s, u, v] * M[t, q, v]
                        Pj[p, n + q] = c
                nis = _pair_update(x, P, s, t, ranges[r, e, k], var_r[r, e], X, Pj, Hrow, nz,
                                   Kv, AP)  # fmt: skip
                if not nis <= gate:
                    rejected[r] += 1
                    continue
                for p in range(n):
                    x[s, p], x[t, p] = X[p], X[n + p]
                    for q in range(n):
                        P[s, p, q], P[t, p, q] = Pj[p, q], Pj[n + p, n + q]
                        C0[s, p, q], C0[t, p, q] = Pj[p, n + q], Pj[n + p, q]
                        M[s, p, q] = M[t, p, q] = 1.0 if p == q else 0.0
                for a in (s, t):
                    nis_sum[r, a, k] += nis
                    nis_count[r, a, k] += 1
                pristine[s] = pristine[t] = False
                partner[s], partner[t] = t, s
        for a in range(N):
            if broadcast[a]:
                sent[r, a] += small
        _store_agents(xs, Ps, r, k, x, P)


@njit(cache=True, nogil=True)
def dmv_filter(start, stop, x0, P0, fix, fix_ok, var_fix, ranges, range_ok, var_r, links,
               mutual, delivered, motion, F, Q, odom, density, dt, fuse_with_fix, gate, small,
               full, xs, Ps, nis_sum, nis_count, rejected, sent):  # fmt: skip
    """``dmv`` over runs start..stop-1 (:meth:`baselines.dmv.DMV.estimate`'s numpy path),
    without the GIL; arrays as :func:`bda_filter`'s, and ``sent`` (R, N) the numbers each
    agent's messages carried (``small`` a CI broadcast, ``full`` an exact exchange's
    estimate), which here depend on the estimates (which ranges were exact)."""
    for r in range(start, stop):
        _dmv_run(r, x0, P0, fix, fix_ok, var_fix, ranges, range_ok, var_r, links, mutual,
                 delivered, motion, F, Q, odom, density, dt, fuse_with_fix, gate, small, full,
                 xs, Ps, nis_sum, nis_count, rejected, sent)  # fmt: skip


# --- gs-ci -------------------------------------------------------------------------------


@njit(cache=True)
def _gsci_run(r, x0, P0, fix, fix_ok, var_fix, ranges, range_ok, var_r, part_ptr, part_link,
              part_agent, nb_ptr, nb_agent, delivered, active, motion, F, Q, odom, density, dt,
              fuse_with_fix, gate, own_weight, xs, Ps, nis_sum, nis_count, rejected):  # fmt: skip
    """Run ``r`` of :func:`gsci_filter`."""
    N, n = x0.shape[1], x0.shape[2]
    D = N * n
    K1 = fix.shape[2]
    X = np.empty((N, D))
    P = np.zeros((N, D, D))
    Xs = np.empty((N, D))
    Y = np.empty((N, D, D))
    PH = np.empty((D, 2))
    info = np.empty((D, D))
    acc = np.empty(D)
    for i in range(N):
        for a in range(N):
            o = a * n
            for p in range(n):
                X[i, o + p] = x0[r, a, p]
                for q in range(n):
                    P[i, o + p, o + q] = P0[r, a, p, q]
    for k in range(K1):
        if k > 0:
            for i in range(N):
                for a in range(N):
                    _predict(X[i], P[i], a * n, n, r, a, k, motion, F, Q, odom, density, dt)
            for a in range(N):
                o = a * n
                Xa, Pa = X[a], P[a]
                if fix_ok[r, a, k]:  # K = P H' S^-1, X += K (z - p_a), P -= K S K'
                    s00 = Pa[o, o] + var_fix[r, a]
                    s11 = Pa[o + 1, o + 1] + var_fix[r, a]
                    s01, s10 = Pa[o, o + 1], Pa[o + 1, o]
                    det = s00 * s11 - s01 * s10
                    i00, i11, i01, i10 = s11 / det, s00 / det, -s01 / det, -s10 / det
                    e0, e1 = fix[r, a, k, 0] - Xa[o], fix[r, a, k, 1] - Xa[o + 1]
                    for p in range(D):
                        PH[p, 0], PH[p, 1] = Pa[p, o], Pa[p, o + 1]
                    for p in range(D):
                        k0 = PH[p, 0] * i00 + PH[p, 1] * i10
                        k1 = PH[p, 0] * i01 + PH[p, 1] * i11
                        Xa[p] += k0 * e0 + k1 * e1
                        for q in range(D):
                            Pa[p, q] -= k0 * PH[q, 0] + k1 * PH[q, 1]
                    _symmetrize(Pa)
                if fix_ok[r, a, k] and not fuse_with_fix:
                    continue
                for m in range(part_ptr[a], part_ptr[a + 1]):
                    e, j = part_link[m], part_agent[m]
                    if not (range_ok[r, e, k] and delivered[r, a, j, k]):
                        continue
                    oj = j * n
                    d, ux, uy = _line_of_sight(Xa[o] - Xa[oj], Xa[o + 1] - Xa[oj + 1])
                    for p in range(D):  # P H', H = u' at a, -u' at j
                        acc[p] = (Pa[p, o] * ux + Pa[p, o + 1] * uy) \
                            - (Pa[p, oj] * ux + Pa[p, oj + 1] * uy)  # fmt: skip
                    S = (acc[o] * ux + acc[o + 1] * uy) - (acc[oj] * ux + acc[oj + 1] * uy) \
                        + var_r[r, e]  # fmt: skip
                    nu = ranges[r, e, k] - d
                    nis = nu * nu / S
                    if not nis <= gate:
                        rejected[r] += 1
                        continue
                    for p in range(D):
                        Xa[p] += acc[p] * (nu / S)
                        for q in range(D):
                            Pa[p, q] -= acc[p] * acc[q] / S
                    _symmetrize(Pa)
                    nis_sum[r, a, k] += nis
                    nis_count[r, a, k] += 1
            # communication: CI of each agent's estimate with the neighbours' it heard
            for i in range(N):
                for p in range(D):
                    Xs[i, p] = X[i, p]
            for i in range(N):
                Y[i] = np.linalg.inv(P[i])
            for a in range(N):
                count = 0
                for m in range(nb_ptr[a], nb_ptr[a + 1]):
                    if delivered[r, a, nb_agent[m], k] and active[r, nb_agent[m], k]:
                        count += 1
                if count == 0:
                    continue
                wl = (1.0 - own_weight) / count
                for p in range(D):
                    acc[p] = 0.0
                    for q in range(D):
                        info[p, q] = own_weight * Y[a, p, q]
                        acc[p] += own_weight * Y[a, p, q] * Xs[a, q]
                for m in range(nb_ptr[a], nb_ptr[a + 1]):
                    ll = nb_agent[m]
                    if not (delivered[r, a, ll, k] and active[r, ll, k]):
                        continue
                    for p in range(D):
                        for q in range(D):
                            info[p, q] += wl * Y[ll, p, q]
                            acc[p] += wl * Y[ll, p, q] * Xs[ll, q]
                Pn = np.linalg.inv(info)
                _symmetrize(Pn)
                for p in range(D):
                    v = 0.0
                    for q in range(D):
                        v += Pn[p, q] * acc[q]
                    X[a, p] = v
                    for q in range(D):
                        P[a, p, q] = Pn[p, q]
        for a in range(N):
            o = a * n
            for p in range(n):
                xs[r, a, k, p] = X[a, o + p]
                for q in range(n):
                    Ps[r, a, k, p, q] = P[a, o + p, o + q]


@njit(cache=True, inline="always")
def _symmetrize(A):
    """A <- (A + A') / 2 in place."""
    for p in range(A.shape[0]):
        for q in range(p + 1, A.shape[0]):
            A[p, q] = A[q, p] = 0.5 * (A[p, q] + A[q, p])


@njit(cache=True, nogil=True)
def gsci_filter(start, stop, x0, P0, fix, fix_ok, var_fix, ranges, range_ok, var_r, part_ptr,
                part_link, part_agent, nb_ptr, nb_agent, delivered, active, motion, F, Q, odom,
                density, dt, fuse_with_fix, gate, own_weight, xs, Ps, nis_sum, nis_count,
                rejected):  # fmt: skip
    """``gs-ci`` over runs start..stop-1 (:meth:`baselines.gs_ci.GSCI.estimate`'s numpy
    path), without the GIL; the partners of agent a (link, agent) at part_ptr[a]:
    part_ptr[a+1] (TeamScenario.partners' order), its neighbours at nb_ptr[a]:nb_ptr[a+1]
    (ascending), ``active`` (R, N, K+1) who broadcasts in each epoch, ``own_weight`` the
    CI weight of an agent's own team estimate; the other arrays as :func:`bda_filter`'s."""
    for r in range(start, stop):
        _gsci_run(r, x0, P0, fix, fix_ok, var_fix, ranges, range_ok, var_r, part_ptr,
                  part_link, part_agent, nb_ptr, nb_agent, delivered, active, motion, F, Q,
                  odom, density, dt, fuse_with_fix, gate, own_weight, xs, Ps, nis_sum,
                  nis_count, rejected)  # fmt: skip
