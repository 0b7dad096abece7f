"""Compiled kernels of the UT filters (``ut-sci``, ``ut-ci``; the pair's and every agent's of
a team), one run at a time, in numba.

The equations are those of the numpy path, which stays the readable reference, module by
module: prediction and the fix update (:mod:`coopfg.estimators.decentralized`), the augmented scaled
UT and the ray transform (:mod:`coopfg.estimators.unscented`), the det-minimising omega by bisection
on the closed-form derivative and the SCI update in Joseph form (:mod:`coopfg.estimators.fusion`).
Here they are written out for 4-D states, 2-D positions and the block-diagonal augmented
covariance, which removes numpy's per-call overhead on tiny matrices (it dominates the
batched path). Tested equal to the numpy path to 1e-9 (``tests/test_kernels.py``).

Used when ``FilterConfig.engine`` is ``numba`` (or ``auto`` and numba imports).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

COINCIDENT_EPS = 1e-9


@njit(cache=True)
def _aba_t(A, B, out, tmp):
    """out = A B A' for 4 x 4 matrices (``tmp`` is scratch; ``out`` may be ``B``)."""
    for i in range(4):
        for j in range(4):
            s = 0.0
            for k in range(4):
                s += A[i, k] * B[k, j]
            tmp[i, j] = s
    for i in range(4):
        for j in range(4):
            s = 0.0
            for k in range(4):
                s += tmp[i, k] * A[j, k]
            out[i, j] = s


@njit(cache=True)
def _joseph_pos(P, K, R, out, W):
    """out = sym((I - K H) P (I - K H)' + K R K'), H = [I2 0], K (4, 2), R (2, 2);
    W (>= 3, 4, 4) is scratch; ``out`` may be ``P``."""
    A, M = W[0], W[1]
    for i in range(4):
        for j in range(4):
            A[i, j] = 1.0 if i == j else 0.0
        A[i, 0] -= K[i, 0]
        A[i, 1] -= K[i, 1]
    _aba_t(A, P, M, W[2])
    for i in range(4):
        for j in range(4):
            kr0 = K[i, 0] * R[0, 0] + K[i, 1] * R[1, 0]
            kr1 = K[i, 0] * R[0, 1] + K[i, 1] * R[1, 1]
            M[i, j] += kr0 * K[j, 0] + kr1 * K[j, 1]
    for i in range(4):
        for j in range(4):
            out[i, j] = 0.5 * (M[i, j] + M[j, i])


@njit(cache=True)
def _gain_pos(P, R, K):
    """K = P H' (H P H' + R)^-1 for H = [I2 0]; 2 x 2 inverse in closed form."""
    s00 = P[0, 0] + R[0, 0]
    s01 = P[0, 1] + R[0, 1]
    s10 = P[1, 0] + R[1, 0]
    s11 = P[1, 1] + R[1, 1]
    det = s00 * s11 - s01 * s10
    i00, i01, i10, i11 = s11 / det, -s01 / det, -s10 / det, s00 / det
    for i in range(4):
        K[i, 0] = P[i, 0] * i00 + P[i, 1] * i10
        K[i, 1] = P[i, 0] * i01 + P[i, 1] * i11


@njit(cache=True)
def _chol2(a, b, c):
    """Lower Cholesky factor (l00, l10, l11) of [[a, b], [b, c]]; for a singular (or, by
    rounding, slightly indefinite) matrix the triangular PSD root with clipped pivots."""
    if a > 0.0:
        l00 = math.sqrt(a)
        l10 = b / l00
        return l00, l10, math.sqrt(max(c - l10 * l10, 0.0))
    return 0.0, 0.0, math.sqrt(max(c, 0.0))


@njit(cache=True)
def _det3(a, i, j, k):
    return (
        a[i, i] * (a[j, j] * a[k, k] - a[j, k] * a[k, j])
        - a[i, j] * (a[j, i] * a[k, k] - a[j, k] * a[k, i])
        + a[i, k] * (a[j, i] * a[k, j] - a[j, j] * a[k, i])
    )


@njit(cache=True)
def _solve4(A, B, X, M):
    """X = A^-1 B (4 x 4) by Gaussian elimination with partial pivoting (M scratch)."""
    M[:, :] = A
    X[:, :] = B
    for c in range(4):
        p = c
        for r in range(c + 1, 4):
            if abs(M[r, c]) > abs(M[p, c]):
                p = r
        if p != c:
            for j in range(4):
                M[c, j], M[p, j] = M[p, j], M[c, j]
                X[c, j], X[p, j] = X[p, j], X[c, j]
        for r in range(c + 1, 4):
            f = M[r, c] / M[c, c]
            for j in range(c, 4):
                M[r, j] -= f * M[c, j]
            for j in range(4):
                X[r, j] -= f * X[c, j]
    for c in range(3, -1, -1):
        for j in range(4):
            s = X[c, j]
            for k in range(c + 1, 4):
                s -= M[c, k] * X[k, j]
            X[c, j] = s / M[c, c]


@njit(cache=True)
def _derivative(w, ci, e1, e2, e3, e4, a00, a11, a01, b00, b11, b01, c00, c11, c01):
    """d/dw log det P(w) with P*_i = 0 (see coopfg.estimators.fusion.SCIObjective.derivative)."""
    t = 1.0 / w
    s = 1.0 / (1.0 - w)
    if ci:
        d = -4.0 * t
    else:
        p = 1.0 + t * (e1 + t * (e2 + t * (e3 + t * e4)))
        dp = e1 + t * (2.0 * e2 + t * (3.0 * e3 + t * 4.0 * e4))
        d = -t * t * dp / p
    d += 2.0 * s  # Pb = P* s: d/dw log(s^2 det P*) = 2 s
    s00 = a00 * t + b00 + c00 * s
    s11 = a11 * t + b11 + c11 * s
    s01 = a01 * t + b01 + c01 * s
    tt, ss = t * t, s * s
    d00, d11, d01 = c00 * ss - a00 * tt, c11 * ss - a11 * tt, c01 * ss - a01 * tt
    return d - (d00 * s11 + s00 * d11 - 2.0 * s01 * d01) / (s00 * s11 - s01 * s01)


@njit(cache=True)
def _sci_range_update(x, P, Pi, y, Py, split, iterations, W, K, Pb, zero2):
    """SCI of (x, Pd + Pi) with y ~ (H x, P*), P*_d = P*, P*_i = 0 (ut-sci), or CI.
    W (>= 8, 4, 4), K (4, 2), Pb (2, 2) and zero2 (2, 2, zeros) are scratch."""
    Pd, Pu, N, Pa = W[3], W[4], W[5], W[6]
    for i in range(4):
        for j in range(4):
            if split:
                Pd[i, j] = P[i, j] - Pi[i, j]
                Pu[i, j] = Pi[i, j]
            else:
                Pd[i, j] = P[i, j]
                Pu[i, j] = 0.0
    ci = not split
    e1 = e2 = e3 = e4 = 0.0
    if split:
        # e_k of N = Pi^-1 Pd: sums of its k x k principal minors (coopfg.estimators.fusion)
        _solve4(Pu, Pd, N, W[7])
        e1 = N[0, 0] + N[1, 1] + N[2, 2] + N[3, 3]
        e2 = 0.0
        for i in range(4):
            for j in range(i + 1, 4):
                e2 += N[i, i] * N[j, j] - N[i, j] * N[j, i]
        e3 = _det3(N, 1, 2, 3) + _det3(N, 0, 2, 3) + _det3(N, 0, 1, 3) + _det3(N, 0, 1, 2)
        e4 = (
            N[0, 0] * _det3(N, 1, 2, 3)
            - N[0, 1] * (_det3_cols(N, 1, 0, 2, 3))
            + N[0, 2] * (_det3_cols(N, 1, 0, 1, 3))
            - N[0, 3] * (_det3_cols(N, 1, 0, 1, 2))
        )
        e1, e2, e3, e4 = max(e1, 0.0), max(e2, 0.0), max(e3, 0.0), max(e4, 0.0)
    a00, a11, a01 = Pd[0, 0], Pd[1, 1], Pd[0, 1]
    b00, b11, b01 = Pu[0, 0], Pu[1, 1], Pu[0, 1]
    c00, c11, c01 = Py[0, 0], Py[1, 1], Py[0, 1]
    a, b = 0.0, 1.0
    for _ in range(iterations):
        mid = 0.5 * (a + b)
        if _derivative(mid, ci, e1, e2, e3, e4, a00, a11, a01, b00, b11, b01, c00, c11, c01) > 0:
            b = mid
        else:
            a = mid
    w = 0.5 * (a + b)
    for i in range(4):
        for j in range(4):
            Pa[i, j] = Pd[i, j] / w + Pu[i, j]
    for i in range(2):
        for j in range(2):
            Pb[i, j] = Py[i, j] / (1.0 - w)
    _gain_pos(Pa, Pb, K)
    i0, i1 = y[0] - x[0], y[1] - x[1]
    for i in range(4):
        x[i] += K[i, 0] * i0 + K[i, 1] * i1
    _joseph_pos(Pa, K, Pb, P, W)
    _joseph_pos(Pu, K, zero2, Pi, W)
    return w


@njit(cache=True)
def _det3_cols(a, r0, c0, c1, c2):
    """Determinant of rows (r0, r0+1, r0+2) and columns (c0, c1, c2) of a 4 x 4 matrix."""
    r1, r2 = r0 + 1, r0 + 2
    return (
        a[r0, c0] * (a[r1, c1] * a[r2, c2] - a[r1, c2] * a[r2, c1])
        - a[r0, c1] * (a[r1, c0] * a[r2, c2] - a[r1, c2] * a[r2, c0])
        + a[r0, c2] * (a[r1, c0] * a[r2, c1] - a[r1, c1] * a[r2, c0])
    )


@njit(cache=True)
def _predict(x, P, F, Q, xn, tmp):
    """x <- F x, P <- F P F' + Q in place (xn, tmp scratch)."""
    for i in range(4):
        xn[i] = 0.0
        for j in range(4):
            xn[i] += F[i, j] * x[j]
    x[:] = xn
    _aba_t(F, P, P, tmp)
    for i in range(4):
        for j in range(4):
            P[i, j] += Q[i, j]


@njit(cache=True)
def _fix_update(x, P, zx, zy, Rf, K, W):
    """Joseph-form position fix in place; leaves the gain in K (for the split)."""
    _gain_pos(P, Rf, K)
    i0, i1 = zx - x[0], zy - x[1]
    for i in range(4):
        x[i] += K[i, 0] * i0 + K[i, 1] * i1
    _joseph_pos(P, K, Rf, P, W)


@njit(cache=True)
def _ut_scratch(S):
    """The scratch arrays of :func:`_ut_range_update` for S sigma points (its docstring):
    K, sig, Y, W, L, xn (4,), y, Py, Pb, zero2."""
    return (np.empty((4, 2)), np.empty((S, 5)), np.empty((S, 2)), np.empty((8, 4, 4)),
            np.zeros((5, 5)), np.empty(4), np.empty(2), np.empty((2, 2)), np.empty((2, 2)),
            np.zeros((2, 2)))  # fmt: skip


@njit(cache=True)
def _ut_range_update(x, P, Pi, p1x, p1y, P1, r, vr, Wm, Wc, gamma2, split, iterations,
                     gate, sig, Y, W, L, K, y, Py, Pb, zero2):  # fmt: skip
    """One range r (variance vr) to a partner at (p1x, p1y) with position covariance P1
    (2, 2): its NIS against the predicted positions (returned), then, unless it exceeds
    ``gate`` (coopfg.estimators.gate: the range is rejected), the UT pseudo-measurement
    y*, P* of the augmented [p1, p2, r] and the SCI (or CI) update of x, P, Pi in place.
    The rest are scratch: sig (S, 5), Y (S, 2), W (8, 4, 4), L (5, 5, zero off the blocks),
    K (4, 2), y (2,), Py, Pb (2, 2), zero2 (2, 2, zeros)."""
    S = Wm.shape[0]
    # NIS of the range against the predicted positions
    dx, dy = x[0] - p1x, x[1] - p1y
    dist = math.hypot(dx, dy)
    if dist > COINCIDENT_EPS:
        hx, hy = dx / dist, dy / dist
    else:
        hx, hy = 1.0, 0.0
    s_r = (
        hx * (P[0, 0] * hx + P[0, 1] * hy)
        + hy * (P[1, 0] * hx + P[1, 1] * hy)
        + hx * (P1[0, 0] * hx + P1[0, 1] * hy)
        + hy * (P1[1, 0] * hx + P1[1, 1] * hy)
        + vr
    )
    nis = (r - dist) ** 2 / s_r
    if nis > gate:
        return nis
    # sigma points of m = [p1, p2, r], C = blockdiag(P1, P2, var_r)
    m = (p1x, p1y, x[0], x[1], r)
    l1 = _chol2(
        gamma2 * P1[0, 0],
        gamma2 * 0.5 * (P1[0, 1] + P1[1, 0]),
        gamma2 * P1[1, 1],
    )
    l2 = _chol2(gamma2 * P[0, 0], gamma2 * 0.5 * (P[0, 1] + P[1, 0]), gamma2 * P[1, 1])
    lr = math.sqrt(gamma2 * vr)
    L[0, 0] = l1[0]
    L[1, 0] = l1[1]
    L[1, 1] = l1[2]
    L[2, 2] = l2[0]
    L[3, 2] = l2[1]
    L[3, 3] = l2[2]
    L[4, 4] = lr
    for j in range(5):
        sig[0, j] = m[j]
    for i in range(5):
        for j in range(5):
            sig[1 + i, j] = m[j] + L[j, i]
            sig[6 + i, j] = m[j] - L[j, i]
    # T(s) = s_A1 + s_r (s_A2 - s_A1) / ||s_A2 - s_A1||, coincident-safe
    cx, cy = sig[0, 2] - sig[0, 0], sig[0, 3] - sig[0, 1]
    cd = math.hypot(cx, cy)
    if cd > COINCIDENT_EPS:
        ux0, uy0 = cx / cd, cy / cd
    else:
        ux0, uy0 = 1.0, 0.0
    for s in range(S):
        ddx, ddy = sig[s, 2] - sig[s, 0], sig[s, 3] - sig[s, 1]
        dd = math.hypot(ddx, ddy)
        if dd > COINCIDENT_EPS:
            ux, uy = ddx / dd, ddy / dd
        else:
            ux, uy = ux0, uy0
        Y[s, 0] = sig[s, 0] + sig[s, 4] * ux
        Y[s, 1] = sig[s, 1] + sig[s, 4] * uy
    y[0] = y[1] = 0.0
    for s in range(S):
        y[0] += Wm[s] * Y[s, 0]
        y[1] += Wm[s] * Y[s, 1]
    Py[0, 0] = Py[0, 1] = Py[1, 1] = 0.0
    for s in range(S):
        e0, e1 = Y[s, 0] - y[0], Y[s, 1] - y[1]
        Py[0, 0] += Wc[s] * e0 * e0
        Py[0, 1] += Wc[s] * e0 * e1
        Py[1, 1] += Wc[s] * e1 * e1
    Py[1, 0] = Py[0, 1]
    _sci_range_update(x, P, Pi, y, Py, split, iterations, W, K, Pb, zero2)
    return nis


@njit(cache=True)
def ut_filter(
    x2_0,
    P2_0,
    x1,
    P1,
    fix2,
    fix_ok,
    ranges,
    range_ok,
    var_r,
    var_fix,
    F,
    Q,
    Wm,
    Wc,
    gamma2,
    split,
    fuse_with_fix,
    iterations,
    gate,
    xs,
    Ps,
    nis,
    rejected,
):
    """Run the UT filter over every run; writes xs (R, K+1, 4), Ps (R, K+1, 4, 4), nis of
    the ranges fused and, per run, the ranges whose NIS exceeded ``gate`` (rejected).
    F, Q (K+1, 4, 4) are the per-epoch transition and process noise (Scenario.transitions)."""
    R, K1 = xs.shape[0], xs.shape[1]
    S = Wm.shape[0]
    for r in range(R):
        x = x2_0[r].copy()
        P = P2_0[r].copy()
        Pi = P2_0[r].copy()
        xs[r, 0] = x
        Ps[r, 0] = P
        Rf = np.eye(2) * var_fix[r]
        K, sig, Y, W, L, xn, y, Py, Pb, zero2 = _ut_scratch(S)
        for k in range(1, K1):
            # predict: x = F x, P = F P F' + Q, Pi = F Pi F' + Q
            _predict(x, P, F[k], Q[k], xn, W[0])
            _aba_t(F[k], Pi, Pi, W[0])
            for i in range(4):
                for j in range(4):
                    Pi[i, j] += Q[k, i, j]
            fix = fix_ok[r, k]
            if fix:
                _fix_update(x, P, fix2[r, k, 0], fix2[r, k, 1], Rf, K, W)
                _joseph_pos(Pi, K, Rf, Pi, W)  # the same gain on the independent part
            if range_ok[r, k] and (fuse_with_fix or not fix):
                v = _ut_range_update(
                    x, P, Pi, x1[r, k, 0], x1[r, k, 1], P1[r, k], ranges[r, k], var_r[r], Wm, Wc,
                    gamma2, split, iterations, gate, sig, Y, W, L, K, y, Py, Pb, zero2,
                )  # fmt: skip
                if v > gate:
                    rejected[r] += 1
                else:
                    nis[r, k] = v
            xs[r, k] = x
            Ps[r, k] = P


@njit(cache=True)
def team_ut_filter(
    x0, P0, fix, fix_ok, var_fix, ranges, range_ok, var_r, delivered, part_ptr, part_link,
    part_agent, F, Q, Wm, Wc, gamma2, split, fuse_with_fix, iterations, gate, xs, Ps, nis_sum,
    nis_count, rejected,
):  # fmt: skip
    """Every agent's UT filter of a team over every run (its numpy path:
    coopfg.estimators.decentralized.filter_agents with the ut-sci / ut-ci rule). Per epoch:
    every agent predicts and takes its fix; the broadcasts (position and its covariance)
    are taken; then each agent a fuses the ranges of its partners part_agent[m] over links
    part_link[m], m in part_ptr[a]:part_ptr[a+1] (TeamScenario.partners' order), where the
    range is usable, the partner's broadcast delivered, and (unless fuse_with_fix) a has no
    fix this epoch. Arrays as TeamScenario's: x0 (R, N, 4), fix (R, N, K+1, 2), ranges
    (R, E, K+1), delivered (R, N, N, K+1); writes xs, Ps, nis_sum, nis_count and the ranges
    the gate rejected, per run and agent (R, N)."""
    R, N, K1 = xs.shape[0], xs.shape[1], xs.shape[2]
    S = Wm.shape[0]
    x = np.empty((N, 4))
    P = np.empty((N, 4, 4))
    Pi = np.empty((N, 4, 4))
    sent_p = np.empty((N, 2))
    sent_P = np.empty((N, 2, 2))
    K, sig, Y, W, L, xn, y, Py, Pb, zero2 = _ut_scratch(S)
    Rf = np.zeros((2, 2))
    for r in range(R):
        for a in range(N):
            x[a] = x0[r, a]
            P[a] = P0[r, a]
            Pi[a] = P0[r, a]
            xs[r, a, 0] = x[a]
            Ps[r, a, 0] = P[a]
        for k in range(1, K1):
            for a in range(N):
                # predict: x = F x, P = F P F' + Q, Pi = F Pi F' + Q; then the fix
                _predict(x[a], P[a], F[k], Q[k], xn, W[0])
                _aba_t(F[k], Pi[a], Pi[a], W[0])
                for i in range(4):
                    for j in range(4):
                        Pi[a, i, j] += Q[k, i, j]
                if fix_ok[r, a, k]:
                    Rf[0, 0] = Rf[1, 1] = var_fix[r, a]
                    _fix_update(x[a], P[a], fix[r, a, k, 0], fix[r, a, k, 1], Rf, K, W)
                    _joseph_pos(Pi[a], K, Rf, Pi[a], W)
            for a in range(N):
                sent_p[a, 0], sent_p[a, 1] = x[a, 0], x[a, 1]
                for i in range(2):
                    for j in range(2):
                        sent_P[a, i, j] = P[a, i, j]
            for a in range(N):
                if fix_ok[r, a, k] and not fuse_with_fix:
                    continue
                for m in range(part_ptr[a], part_ptr[a + 1]):
                    e, j = part_link[m], part_agent[m]
                    if not (range_ok[r, e, k] and delivered[r, a, j, k]):
                        continue
                    v = _ut_range_update(
                        x[a], P[a], Pi[a], sent_p[j, 0], sent_p[j, 1], sent_P[j],
                        ranges[r, e, k], var_r[r, e], Wm, Wc, gamma2, split, iterations, gate,
                        sig, Y, W, L, K, y, Py, Pb, zero2,
                    )
                    if v > gate:
                        rejected[r, a] += 1
                    else:
                        nis_sum[r, a, k] += v
                        nis_count[r, a, k] += 1
            for a in range(N):
                xs[r, a, k] = x[a]
                Ps[r, a, k] = P[a]


@njit(cache=True)
def a1_filter(x1_0, P1_0, fix1, fix_ok, var_fix, F, Q, xs, Ps):
    """A1's Kalman filter (its numpy path: coopfg.estimators.agent1.a1_track) over every
    run: CV prediction with the per-epoch F, Q (K+1, 4, 4), a Joseph-form position fix
    where ``fix_ok``; writes xs (R, K+1, 4), Ps (R, K+1, 4, 4)."""
    R, K1 = xs.shape[0], xs.shape[1]
    K = np.empty((4, 2))
    W = np.empty((3, 4, 4))
    xn = np.empty(4)
    for r in range(R):
        x = x1_0[r].copy()
        P = P1_0[r].copy()
        Rf = np.eye(2) * var_fix[r]
        xs[r, 0] = x
        Ps[r, 0] = P
        for k in range(1, K1):
            _predict(x, P, F[k], Q[k], xn, W[0])
            if fix_ok[r, k]:
                _fix_update(x, P, fix1[r, k, 0], fix1[r, k, 1], Rf, K, W)
            xs[r, k] = x
            Ps[r, k] = P
