"""The compiled engine of every decentralized filter: ``ut-sci``, ``ut-ci``, ``naive-ut-kf``,
``naive-ekf`` and an agent alone (``a2-only``, ``solo``), with the constant-velocity or the
unicycle model, on the pair or any team, in numba. One kernel, :func:`agents_filter`; the
pair runs through it as the team of two it is (:func:`coopfg.simulation.pair.generate`).

The equations are those of the numpy path, which stays the readable reference, function by
function (each docstring names the numpy function it equals):

* prediction: :func:`coopfg.estimators.decentralized.predict` with
  :meth:`coopfg.simulation.motion.ConstantVelocityModel.transition` (F_k, Q_k shared by the
  runs) or :func:`coopfg.simulation.motion.unicycle_step` (the odometry increment composed
  onto the pose, its Jacobian and the body-frame noise rotated into the world);
* the fix: :func:`coopfg.estimators.decentralized.fix_update` (Joseph form, the same gain on
  the independent part);
* the gate: :func:`coopfg.estimators.decentralized.range_nis`;
* the range rules: the augmented scaled UT and ray transform
  (:func:`coopfg.estimators.unscented.range_pseudo_measurement`), then SCI / CI with the
  det-minimising omega, the root of the closed-form derivative
  (:func:`coopfg.estimators.fusion.sci_update`; the numpy path bisects, the kernel finds
  the same root to the same tolerance by Brent's method, :func:`_omega_root`), or a
  Kalman update as if independent (``naive-ut-kf``:
  :func:`coopfg.estimators.fusion.kf_update`), or the EKF range update with the partner's
  covariance added to the range's (``naive-ekf``: :func:`coopfg.estimators.fusion.ekf_update`);
* the split between agents (:mod:`coopfg.estimators.split_schedule`): the schedule of
  :func:`coopfg.estimators.split_schedule.split_schedule`, computed once on the Python side
  and passed in, :func:`coopfg.estimators.decentralized.unrevealed` (:func:`_unrevealed`)
  and the parts :meth:`coopfg.estimators.decentralized.AgentState.fused` carries.

They are written out for 2-D positions in 3- or 4-state vectors without per-call
allocation, which removes numpy's per-call overhead on tiny matrices (it dominates the
batched path). The entry points release the GIL and take a range of runs, and the engine
gives each of its threads a share of the runs (each run is independent, so the result
does not depend on the thread count; numba's own parallel loop cost a third of the
compile time, measured 23.5 s against 15.5 s for the loop body alone). Tested equal to the numpy
path to 1e-9 for every rule, both motion models, the pair and teams
(``tests/test_kernels.py``).

The small helpers of the CV prediction, the fix, the Joseph update, the EKF range update,
the joint EKF's update and the store are inlined into the run loops at numba's level
(``inline="always"``): called,
each is a function of its own that LLVM neither unrolls nor proves free of aliasing with
its caller's arrays; inlined, the run loop's own scratch arrays are seen to be distinct.
The arithmetic is the same operation for operation (results bit for bit), and it cost
3.7 s more compile time (18.0 -> 21.7 s) for 0.63 -> 0.43 us per pair step without
ranges, 1.10 -> 0.83 with naive-ut-kf, 1.62 -> 1.43 with ut-sci (single thread, 1000
pool runs; inlining only the Joseph update, the gain and the fix kept most of the
compile time and lost most of the gain). Inlining the minors and omega's derivative as
well, which numba compiled once per distinct literal argument (seven and two copies),
won the compile time back: 22.7 and 26.4 s before, 19.2 and 17.5 s after (interleaved).
Inlining the SCI update and the sigma points too was 7-12% faster on ut-sci and ut-ci
(two measurements) for 8 s more compile time, and was not done.

Used when ``FilterConfig.engine`` is ``numba`` (or ``auto`` and numba imports); the Python
side is :mod:`coopfg.estimators.engine`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from coopfg.estimators.fusion import (  # compile-time constants here
    GRID_LEVELS,
    GRID_POINTS,
    OMEGA_FLOOR,
    ROOT_STEPS,
    ROOT_WALKS,
)

COINCIDENT_EPS = 1e-9

#: the range rules of :func:`agents_filter`
RULE_SCI, RULE_CI, RULE_UT_KF, RULE_EKF, RULE_NONE, RULE_SCI_RADIAL = 0, 1, 2, 3, 4, 5
RULE_DCI, RULE_ICI = 6, 7
#: the motion models of :func:`agents_filter`
MOTION_CV, MOTION_UNICYCLE = 0, 1
#: what of a fusion's independent noise stays the receiver's own
#: (:attr:`coopfg.estimators.decentralized.Broadcast.keep`: 'all', 'range', 'none')
KEEP_ALL, KEEP_RANGE, KEEP_NONE = 0, 1, 2


@njit(cache=True, inline="always")
def _line_of_sight(dx, dy):
    """The length of the difference (dx, dy) of two positions and its unit vector; +x where
    they coincide (within COINCIDENT_EPS), as
    :func:`coopfg.estimators.ranging.range_and_direction`."""
    d = math.sqrt(dx * dx + dy * dy)
    if d > COINCIDENT_EPS:
        return d, dx / d, dy / d
    return d, 1.0, 0.0


@njit(cache=True, inline="always")
def _along(A, hx, hy):
    """h' A h for h = (hx, hy) and the 2 x 2 block A[:2, :2]: a variance along a line of sight."""
    return hx * (A[0, 0] * hx + A[0, 1] * hy) + hy * (A[1, 0] * hx + A[1, 1] * hy)


@njit(cache=True, inline="always")
def _joseph_pos(P, K, R, out, W):
    """out = sym((I - K H) P (I - K H)' + K R K'), H = [I2 0], K (n, 2), R (2, 2)
    (:func:`coopfg.estimators.fusion.joseph`); W (>= 2, n, n) is scratch; ``out`` may be
    ``P``. With H = [I2 0], A P = P - K P[0:2, :] and (A P) A' = A P - (A P)[:, 0:2] K'."""
    n = P.shape[0]
    AP, M = W[0], W[1]
    for i in range(n):
        for j in range(n):
            AP[i, j] = P[i, j] - (K[i, 0] * P[0, j] + K[i, 1] * P[1, j])
    for i in range(n):
        kr0 = K[i, 0] * R[0, 0] + K[i, 1] * R[1, 0]
        kr1 = K[i, 0] * R[0, 1] + K[i, 1] * R[1, 1]
        for j in range(n):
            M[i, j] = (AP[i, j] - (AP[i, 0] * K[j, 0] + AP[i, 1] * K[j, 1])
                       + (kr0 * K[j, 0] + kr1 * K[j, 1]))  # fmt: skip
    for i in range(n):
        for j in range(n):
            out[i, j] = 0.5 * (M[i, j] + M[j, i])


@njit(cache=True, inline="always")
def _gain_pos(P, R, K):
    """K = P H' (H P H' + R)^-1 for H = [I2 0] (:func:`coopfg.estimators.fusion.kalman_gain`);
    2 x 2 inverse in closed form."""
    s00 = P[0, 0] + R[0, 0]
    s01 = P[0, 1] + R[0, 1]
    s10 = P[1, 0] + R[1, 0]
    s11 = P[1, 1] + R[1, 1]
    det = s00 * s11 - s01 * s10
    i00, i01, i10, i11 = s11 / det, -s01 / det, -s10 / det, s00 / det
    for i in range(P.shape[0]):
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


@njit(cache=True, inline="always")
def _det3(a, i, j, k):
    """The principal minor of rows and columns (i, j, k)."""
    return (
        a[i, i] * (a[j, j] * a[k, k] - a[j, k] * a[k, j])
        - a[i, j] * (a[j, i] * a[k, k] - a[j, k] * a[k, i])
        + a[i, k] * (a[j, i] * a[k, j] - a[j, j] * a[k, i])
    )


@njit(cache=True)
def _solve(A, B, X, M):
    """X = A^-1 B (n x n) by Gaussian elimination with partial pivoting (M scratch)."""
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            M[i, j] = A[i, j]
            X[i, j] = B[i, j]
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(M[r, c]) > abs(M[p, c]):
                p = r
        if p != c:
            for j in range(n):
                tmp = M[c, j]
                M[c, j] = M[p, j]
                M[p, j] = tmp
                tmp = X[c, j]
                X[c, j] = X[p, j]
                X[p, j] = tmp
        for r in range(c + 1, n):
            f = M[r, c] / M[c, c]
            for j in range(c, n):
                M[r, j] -= f * M[c, j]
            for j in range(n):
                X[r, j] -= f * X[c, j]
    for c in range(n - 1, -1, -1):
        for j in range(n):
            s = X[c, j]
            for k in range(c + 1, n):
                s -= M[c, k] * X[k, j]
            X[c, j] = s / M[c, c]


@njit(cache=True, inline="always")
def _det_lu(A, M):
    """det A (n x n) by Gaussian elimination with partial pivoting, the pivot's reciprocal
    scaling its column, as LAPACK's getf2 (numpy's det) takes it: the product of the
    pivots (M, n x n, scratch). 57 ns on 4 x 4 (measured; the cofactor form 15 ns)."""
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            M[i, j] = A[i, j]
    det = 1.0
    for c in range(n):
        p = c
        big = abs(M[c, c])
        for r in range(c + 1, n):
            v = abs(M[r, c])
            if v > big:
                p, big = r, v
        if big == 0.0:
            return 0.0
        if p != c:
            det = -det
            for j in range(c, n):
                M[c, j], M[p, j] = M[p, j], M[c, j]
        pivot = M[c, c]
        det *= pivot
        inv = 1.0 / pivot
        for r in range(c + 1, n):
            f = M[r, c] * inv
            for j in range(c + 1, n):
                M[r, j] -= f * M[c, j]
    return det


@njit(cache=True)
def _char_coefficients(N, M):
    """e_1..e_4 of det(I + t N) = 1 + e_1 t + e_2 t^2 + e_3 t^3 + e_4 t^4: the sums of the
    k x k principal minors of N (3 x 3 or 4 x 4; e_4 = 0 for 3 states; M scratch of N's
    shape). The last, det N,
    by LU as numpy's :func:`coopfg.estimators.fusion.char_coefficients4` takes it: where
    N's entries span many orders (an independent part far below the dependent one, as
    right after a broadcast has made it dependent) the cofactor expansion cancels
    (measured: e_4 8.05e8 against 4.356e8, and an omega 1.3% off the root)."""
    n = N.shape[0]
    e1 = 0.0
    for i in range(n):
        e1 += N[i, i]
    e2 = 0.0
    for i in range(n):
        for j in range(i + 1, n):
            e2 += N[i, i] * N[j, j] - N[i, j] * N[j, i]
    if n == 3:
        return e1, e2, _det_lu(N, M), 0.0
    e3 = _det3(N, 1, 2, 3) + _det3(N, 0, 2, 3) + _det3(N, 0, 1, 3) + _det3(N, 0, 1, 2)
    return e1, e2, e3, _det_lu(N, M)


@njit(cache=True, inline="always")
def _scaled_derivative(w, ci, n, e1, e2, e3, e4, a00, a11, a01, b00, b11, b01, c00, c11,
                       c01):  # fmt: skip
    """d/dw log det P(w) with P*_i = 0 (see coopfg.estimators.fusion.SCIObjective.derivative),
    for an n-state prior (CI: log det(Pd / w) = const - n log w), multiplied by
    p(w) det S(w) > 0: the root is the same, and the product saves two divisions.
    p = det(Pd / w + Pi) / det(Pi) = 1 + e1 t + ... + e4 t^4 (t = 1 / w; 1 for CI), S the
    position block of Pa + Pb."""
    inv = 1.0 / (w * (1.0 - w))  # one division for both t and s
    t = (1.0 - w) * inv
    s = w * inv
    if ci:
        p = 1.0
        d = -n * t
    else:
        p = 1.0 + t * (e1 + t * (e2 + t * (e3 + t * e4)))
        dp = e1 + t * (2.0 * e2 + t * (3.0 * e3 + t * 4.0 * e4))
        d = -t * t * dp  # d/dw log p, times p
    d += 2.0 * s * p  # Pb = P* s: d/dw log(s^2 det P*) = 2 s, times p
    s00 = a00 * t + b00 + c00 * s
    s11 = a11 * t + b11 + c11 * s
    s01 = a01 * t + b01 + c01 * s
    tt, ss = t * t, s * s
    d00, d11, d01 = c00 * ss - a00 * tt, c11 * ss - a11 * tt, c01 * ss - a01 * tt
    return d * (s00 * s11 - s01 * s01) - (d00 * s11 + s00 * d11 - 2.0 * s01 * d01) * p


@njit(cache=True, inline="always")
def _radial_scaled_derivative(w, e1, e2, e3, e4, rd, ri, hdh, hih):
    """d/dw log det P(w) of the line-of-sight SCI (:func:`_sci_radial_update`) times
    p pb S > 0: -t^2 p' pb S + R_d s^2 p S - dS p pb."""
    inv = 1.0 / (w * (1.0 - w))
    t, s = (1.0 - w) * inv, w * inv
    p = 1.0 + t * (e1 + t * (e2 + t * (e3 + t * e4)))
    dp = e1 + t * (2.0 * e2 + t * (3.0 * e3 + t * 4.0 * e4))
    pb = rd * s + ri
    S = hdh * t + hih + pb
    dS = rd * s * s - hdh * t * t
    return -t * t * dp * pb * S + rd * s * s * p * S - dS * p * pb


@njit(cache=True, inline="always")
def _omega_derivative(radial, w, c):
    """The scaled derivative whose root is omega: :func:`_scaled_derivative` (SCI, CI) with
    c = (ci, n, e1..e4, a00, a11, a01, b00, b11, b01, c00, c11, c01), or
    :func:`_radial_scaled_derivative` with c = (e1..e4, rd, ri, hdh, hih, ...)."""
    if radial:
        return _radial_scaled_derivative(w, c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7])
    return _scaled_derivative(w, c[0] != 0.0, c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8],
                              c[9], c[10], c[11], c[12], c[13], c[14])  # fmt: skip


@njit(cache=True)
def _omega_root(radial, iterations, c):
    """The omega in (0, 1) where the increasing scaled derivative crosses zero, to within
    2^-(iterations+1): the point :func:`coopfg.estimators.fusion.optimal_omega`'s bisection
    of ``iterations`` halvings returns. Bisection until it holds a point on each side
    (usually two or three halvings; never the ends, where the derivative loses its sign
    to round-off: measured -7e23 at 1 - 2^-41 for a root at 0.754), then Brent's method
    (scipy's brentq; Brent 1973, ch. 4) in that bracket, in about a fifth of the
    evaluations (40 halvings were a third of ut-sci's time per step). Where no point of the
    other side turns up, the bisection's own result."""
    a, b, fa, fb = 0.0, 1.0, 0.0, 0.0
    for _ in range(iterations):
        if a > 0.0 and b < 1.0:
            break
        mid = 0.5 * (a + b)
        g = _omega_derivative(radial, mid, c)
        if g > 0.0:
            b, fb = mid, g
        else:
            a, fa = mid, g
    if not (a > 0.0 and b < 1.0):
        return 0.5 * (a + b)
    if fa == 0.0:
        return a
    xpre, xcur, fpre, fcur = a, b, fa, fb
    xtol = 0.5 ** (iterations + 1)  # within 2^-(iterations+1) of the root, as the bisection
    xblk = fblk = spre = scur = 0.0
    for _ in range(4 * iterations):
        if fpre * fcur < 0.0:
            xblk, fblk = xpre, fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre, xcur, xblk = xcur, xblk, xcur
            fpre, fcur, fblk = fcur, fblk, fcur
        delta = 0.5 * xtol
        sbis = 0.5 * (xblk - xcur)
        if fcur == 0.0 or abs(sbis) < delta:
            return xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:  # secant
                stry = -fcur * (xcur - xpre) / (fcur - fpre)
            else:  # inverse quadratic interpolation
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2.0 * abs(stry) < min(abs(spre), 3.0 * abs(sbis) - delta):
                spre, scur = scur, stry
            else:
                spre, scur = sbis, sbis
        else:
            spre, scur = sbis, sbis
        xpre, fpre = xcur, fcur
        if abs(scur) > delta:
            xcur += scur
        else:
            xcur += delta if sbis > 0.0 else -delta
        fcur = _omega_derivative(radial, xcur, c)
    return xcur


@njit(cache=True, inline="always")
def _nonzero(A):
    """Whether any entry of A is nonzero."""
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            if A[i, j] != 0.0:
                return True
    return False


@njit(cache=True)
def _weighted_prior(Pd, Pu, w, Pa):
    """Pa = Pd / w + Pi, the prior side of SCI at weight w (Pu holds Pi)."""
    n = Pd.shape[0]
    for i in range(n):
        for j in range(n):
            Pa[i, j] = Pd[i, j] / w + Pu[i, j]


@njit(cache=True)
def _sci_range_update(x, P, Pi, Pk, carry, y, Py, split, iterations, W, K, Pb, zero2):
    """SCI of (x, Pd + Pi) with y ~ (H x, P*), P*_d = P*, P*_i = 0 (ut-sci), or CI
    (:func:`coopfg.estimators.fusion.sci_update`, omega at least ``OMEGA_FLOOR`` where
    Pd != 0); with ``carry`` Pk (the part of Pi kept after the epoch) by the same gain,
    nothing of y* kept (:meth:`coopfg.estimators.decentralized.AgentState.fused`). W (>= 8,
    n, n), K (n, 2), Pb (2, 2) and zero2 (2, 2, zeros) are scratch."""
    n = x.shape[0]
    Pd, Pu, N, Pa = W[3], W[4], W[5], W[6]
    for i in range(n):
        for j in range(n):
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
        _solve(Pu, Pd, N, W[7])
        e1, e2, e3, e4 = _char_coefficients(N, W[7])
        e1, e2, e3, e4 = max(e1, 0.0), max(e2, 0.0), max(e3, 0.0), max(e4, 0.0)
    a00, a11, a01 = Pd[0, 0], Pd[1, 1], Pd[0, 1]
    b00, b11, b01 = Pu[0, 0], Pu[1, 1], Pu[0, 1]
    c00, c11, c01 = Py[0, 0], Py[1, 1], Py[0, 1]
    w = _omega_root(False, iterations, (1.0 if ci else 0.0, float(n), e1, e2, e3, e4, a00, a11,
                                        a01, b00, b11, b01, c00, c11, c01))  # fmt: skip
    if w < OMEGA_FLOOR and _nonzero(Pd):
        w = OMEGA_FLOOR
    _weighted_prior(Pd, Pu, w, Pa)
    for i in range(2):
        for j in range(2):
            Pb[i, j] = Py[i, j] / (1.0 - w)
    _gain_pos(Pa, Pb, K)
    i0, i1 = y[0] - x[0], y[1] - x[1]
    for i in range(n):
        x[i] += K[i, 0] * i0 + K[i, 1] * i1
    _joseph_pos(Pa, K, Pb, P, W)
    _joseph_pos(Pu, K, zero2, Pi, W)
    if carry:
        _joseph_pos(Pk, K, zero2, Pk, W)
    return w


@njit(cache=True)
def _sci_radial_update(x, P, Pi, Pk, Ps, keep, carry_sent, y, Py, hx, hy, vr, P1i, iterations,
                       W, K, R2):  # fmt: skip
    """``ut-sci-radial``'s update (:mod:`coopfg.estimators.ut_sci_radial`): the
    line-of-sight component z = u' y* of the pseudo-measurement, H = u' [I2 0],
    var = u' P* u split into R_i = min(var_r + u' P1_i u, var) and R_d = var - R_i, fused by
    SCI (:func:`coopfg.estimators.fusion.sci_update`) with omega the root of
    d/dw log det P(w) = -t^2 p'/p + R_d s^2 / pb - (-t^2 h Pd h' + R_d s^2) / S
    (pb = R_d s + R_i, S = t h Pd h' + h Pi h' + pb; multiplied by p pb S > 0;
    :func:`_omega_root`; at least ``OMEGA_FLOOR`` where Pd != 0, as ``sci_update``);
    Pk and (``carry_sent``) Ps, the parts of Pi kept and broadcast after the epoch, carried
    by the same gain with the part of R_i that ``keep`` keeps: all, min(var_r, R_i) or none
    (:meth:`coopfg.estimators.decentralized.Broadcast.kept`). W (>= 8, n, n), K (n, 2) and
    R2 (2, 2) are scratch."""
    n = x.shape[0]
    Pd, Pu, N, Pa = W[3], W[4], W[5], W[6]
    for i in range(n):
        for j in range(n):
            Pd[i, j] = P[i, j] - Pi[i, j]
            Pu[i, j] = Pi[i, j]
    z = hx * y[0] + hy * y[1]
    var = _along(Py, hx, hy)
    indep = vr + _along(P1i, hx, hy)
    ri = min(indep, var)
    rd = var - ri
    _solve(Pu, Pd, N, W[7])
    e1, e2, e3, e4 = _char_coefficients(N, W[7])
    e1, e2, e3, e4 = max(e1, 0.0), max(e2, 0.0), max(e3, 0.0), max(e4, 0.0)
    hdh = _along(Pd, hx, hy)
    hih = _along(Pu, hx, hy)
    w = _omega_root(True, iterations, (e1, e2, e3, e4, rd, ri, hdh, hih, 0.0, 0.0, 0.0, 0.0,
                                       0.0, 0.0, 0.0))  # fmt: skip
    if w < OMEGA_FLOOR and _nonzero(Pd):
        w = OMEGA_FLOOR
    _weighted_prior(Pd, Pu, w, Pa)
    pb = rd / (1.0 - w) + ri
    S = _along(Pa, hx, hy) + pb
    innovation = z - (hx * x[0] + hy * x[1])
    for i in range(n):
        k = (Pa[i, 0] * hx + Pa[i, 1] * hy) / S
        x[i] += k * innovation
        K[i, 0], K[i, 1] = k * hx, k * hy  # the gain of H = [I2 0] on u's direction
    R2[0, 0], R2[1, 1] = pb * hx * hx, pb * hy * hy
    R2[0, 1] = R2[1, 0] = pb * hx * hy
    _joseph_pos(Pa, K, R2, P, W)
    R2[0, 0], R2[1, 1] = ri * hx * hx, ri * hy * hy
    R2[0, 1] = R2[1, 0] = ri * hx * hy
    _joseph_pos(Pu, K, R2, Pi, W)
    if keep != KEEP_ALL:
        kept = min(vr, ri) if keep == KEEP_RANGE else 0.0
        R2[0, 0], R2[1, 1] = kept * hx * hx, kept * hy * hy
        R2[0, 1] = R2[1, 0] = kept * hx * hy
    _joseph_pos(Pk, K, R2, Pk, W)
    if carry_sent:
        _joseph_pos(Ps, K, R2, Ps, W)
    return w


@njit(cache=True, inline="always")
def _shear_block(P, o, nb, b00, b01, b10, b11):
    """P <- F P F' in place where F is the identity but for the agent block [o, o + nb)
    (nb = 3 or 4), whose F = I + D with D zero but for D[0:2, 2:] = B: the form of both
    motion models' Jacobians (CV: B = dt I2; unicycle: B = [-w_y, w_x]', b01 = b11 unused).
    F P adds B P[2:, :] to the block's rows 0 and 1; (F P) F' adds (F P)[:, 2:] B' to its
    columns 0 and 1. On an agent's own P, o = 0 and nb = n; on a joint P, the agent's block."""
    D = P.shape[0]
    for j in range(D):
        P[o, j] += b00 * P[o + 2, j] + (b01 * P[o + 3, j] if nb == 4 else 0.0)
        P[o + 1, j] += b10 * P[o + 2, j] + (b11 * P[o + 3, j] if nb == 4 else 0.0)
    for i in range(D):
        P[i, o] += b00 * P[i, o + 2] + (b01 * P[i, o + 3] if nb == 4 else 0.0)
        P[i, o + 1] += b10 * P[i, o + 2] + (b11 * P[i, o + 3] if nb == 4 else 0.0)


@njit(cache=True, inline="always")
def _cv_state_step(x, o, F):
    """x[o:o+4] <- F x[o:o+4] for the CV model's F = [[I, B], [0, I]], B = dt I2
    (:func:`coopfg.simulation.models.cv_transitions`); returns B's entries."""
    b00, b01, b10, b11 = F[0, 2], F[0, 3], F[1, 2], F[1, 3]
    x[o] += b00 * x[o + 2] + b01 * x[o + 3]
    x[o + 1] += b10 * x[o + 2] + b11 * x[o + 3]
    return b00, b01, b10, b11


@njit(cache=True)
def _unicycle_state_step(x, o, u0, u1, u2):
    """The pose x[o:o+3] = [px, py, theta] composed with the odometry increment u
    (:func:`coopfg.simulation.se2.compose`); returns w = R(theta) u_xy: the step's Jacobian
    is F = I with F[0:2, 2] = [-w_y, w_x] (:func:`coopfg.simulation.motion.unicycle_step`)."""
    c, s = math.cos(x[o + 2]), math.sin(x[o + 2])
    wx = c * u0 - s * u1
    wy = s * u0 + c * u1
    x[o] += wx
    x[o + 1] += wy
    x[o + 2] += u2
    return wx, wy


@njit(cache=True)
def _add_unicycle_noise(P, o, theta, q0, q1, q2):
    """P[o:o+3, o:o+3] += G diag(q0, q1, q2) G', G the rotation by the new heading theta
    (:func:`coopfg.simulation.motion.unicycle_step`'s Q; q = density * dt)."""
    c, s = math.cos(theta), math.sin(theta)
    q01 = c * s * q0 - s * c * q1
    P[o, o] += c * c * q0 + s * s * q1
    P[o, o + 1] += q01
    P[o + 1, o] += q01
    P[o + 1, o + 1] += s * s * q0 + c * c * q1
    P[o + 2, o + 2] += q2


@njit(cache=True, inline="always")
def _predict_cv(x, P, Pi, Ps, F, Q, with_pi, with_ps):
    """x <- F x, P <- F P F' + Q, and (``with_pi``, ``with_ps``) Pi, Ps <- F . F' + Q in
    place (:func:`coopfg.estimators.decentralized.predict` with
    :meth:`coopfg.simulation.motion.ConstantVelocityModel.transition`)."""
    b00, b01, b10, b11 = _cv_state_step(x, 0, F)
    _shear_block(P, 0, 4, b00, b01, b10, b11)
    for i in range(4):
        for j in range(4):
            P[i, j] += Q[i, j]
    if with_pi:
        _shear_block(Pi, 0, 4, b00, b01, b10, b11)
        for i in range(4):
            for j in range(4):
                Pi[i, j] += Q[i, j]
    if with_ps:
        _shear_block(Ps, 0, 4, b00, b01, b10, b11)
        for i in range(4):
            for j in range(4):
                Ps[i, j] += Q[i, j]


@njit(cache=True)
def _predict_unicycle(x, P, Pi, Ps, u0, u1, u2, q0, q1, q2, with_pi, with_ps):
    """x <- x (+) u, P <- F P F' + Q, and (``with_pi``, ``with_ps``) Pi, Ps <- F . F' + Q
    in place (:func:`coopfg.estimators.decentralized.predict` with
    :func:`coopfg.simulation.motion.unicycle_step`)."""
    wx, wy = _unicycle_state_step(x, 0, u0, u1, u2)
    _shear_block(P, 0, 3, -wy, 0.0, wx, 0.0)
    _add_unicycle_noise(P, 0, x[2], q0, q1, q2)
    if with_pi:
        _shear_block(Pi, 0, 3, -wy, 0.0, wx, 0.0)
        _add_unicycle_noise(Pi, 0, x[2], q0, q1, q2)
    if with_ps:
        _shear_block(Ps, 0, 3, -wy, 0.0, wx, 0.0)
        _add_unicycle_noise(Ps, 0, x[2], q0, q1, q2)


@njit(cache=True)
def _unrevealed(A):
    """A <- the part of the independent part A (n, n) that a broadcast of the position
    does not reveal, in place: zero but for the other states' block
    A_vv - A_vp A_pp^-1 A_pv; 0 where A_pp is singular
    (:func:`coopfg.estimators.decentralized.unrevealed`)."""
    n = A.shape[0]
    s00, s01, s10, s11 = A[0, 0], A[0, 1], A[1, 0], A[1, 1]
    det = s00 * s11 - s01 * s10
    if det > 0.0:
        i00, i01, i10, i11 = s11 / det, -s01 / det, -s10 / det, s00 / det
        for i in range(2, n):
            for j in range(2, n):
                A[i, j] -= (A[i, 0] * (i00 * A[0, j] + i01 * A[1, j])
                            + A[i, 1] * (i10 * A[0, j] + i11 * A[1, j]))  # fmt: skip
        for i in range(2, n):
            for j in range(i + 1, n):
                v = 0.5 * (A[i, j] + A[j, i])
                A[i, j] = v
                A[j, i] = v
    else:
        for i in range(2, n):
            for j in range(2, n):
                A[i, j] = 0.0
    for i in range(n):
        for j in range(2):
            A[i, j] = A[j, i] = 0.0


@njit(cache=True, inline="always")
def _fix_update(x, P, zx, zy, Rf, K, W):
    """Joseph-form position fix in place; leaves the gain in K (for the split)."""
    _gain_pos(P, Rf, K)
    i0, i1 = zx - x[0], zy - x[1]
    for i in range(x.shape[0]):
        x[i] += K[i, 0] * i0 + K[i, 1] * i1
    _joseph_pos(P, K, Rf, P, W)


@njit(cache=True, inline="always")
def _ekf_range_update(x, P, hx, hy, innovation, R_eff, K, W):
    """The EKF range update with h = [u', 0], S = h P h' + R_eff, K = P h' / S, in Joseph
    form (:func:`coopfg.estimators.fusion.ekf_update`, as ``naive-ekf`` calls it): the
    position update of :func:`_joseph_pos` with the gain K h' (n, 2) and R = R_eff h h'."""
    n = x.shape[0]
    S = hx * (P[0, 0] * hx + P[1, 0] * hy) + hy * (P[0, 1] * hx + P[1, 1] * hy) + R_eff
    for i in range(n):
        k = (P[i, 0] * hx + P[i, 1] * hy) / S
        x[i] += k * innovation
        K[i, 0], K[i, 1] = k * hx, k * hy
    R = W[2]
    R[0, 0], R[1, 1] = R_eff * hx * hx, R_eff * hy * hy
    R[0, 1] = R[1, 0] = R_eff * hx * hy
    _joseph_pos(P, K, R[:2, :2], P, W)


@njit(cache=True, inline="always")
def _dci_range_update(x, P, hx, hy, innovation, P1, vr, w, K, W):
    """``dci``'s fixed-weight CI range update (:func:`baselines.dci.dci_update`): the EKF
    range update of the CI-bounded prior P / w with the partner's term u' P1 u / (1 - w)
    added to the range's variance."""
    n = x.shape[0]
    for i in range(n):
        for j in range(n):
            P[i, j] = P[i, j] / w
    partner = _along(P1, hx, hy)
    _ekf_range_update(x, P, hx, hy, innovation, partner / (1.0 - w) + vr, K, W)


@njit(cache=True, inline="always")
def _ici_m(d00, d01, d10, d11, a00, a01, a10, a11):
    """The entries of I + D A (2 x 2), D = R^-1 - Gamma^-1: the matrix whose determinant
    ICI's weight maximises and whose inverse its gain takes."""
    return (1.0 + d00 * a00 + d01 * a10, d00 * a01 + d01 * a11, d10 * a00 + d11 * a10,
            1.0 + d10 * a01 + d11 * a11)  # fmt: skip


@njit(cache=True, inline="always")
def _ici_shrink(w, a00, a01, a10, a11, r00, r01, r10, r11, i00, i01, i10, i11):
    """-log det(I + (R^-1 - Gamma^-1) A), Gamma = w A + (1 - w) R, of 2 x 2 A and R (R^-1 =
    [[i00, i01], [i10, i11]]): the objective of ICI's weight, written as
    :class:`coopfg.estimators.fusion._ICIShrink` writes it (inf where not positive)."""
    v = 1.0 - w
    g00 = w * a00 + v * r00
    g11 = w * a11 + v * r11
    g01 = w * a01 + v * r01
    g10 = w * a10 + v * r10
    det_g = g00 * g11 - g01 * g10
    if det_g == 0.0:
        return math.inf
    d00 = i00 - g11 / det_g
    d11 = i11 - g00 / det_g
    d01 = i01 + g01 / det_g
    d10 = i10 + g10 / det_g
    m00, m01, m10, m11 = _ici_m(d00, d01, d10, d11, a00, a01, a10, a11)
    det_m = m00 * m11 - m01 * m10
    if det_m > 0.0:
        return -math.log(det_m)
    return math.inf


@njit(cache=True, inline="always")
def _ici_slope(w, a00, a01, a10, a11, r00, r01, r10, r11, i00, i01, i10, i11):
    """d/dw of :func:`_ici_shrink` (:func:`coopfg.estimators.fusion.ici_slope`):
    -tr(M^-1 Gamma^-1 (A - R) Gamma^-1 A), M = I + (R^-1 - Gamma^-1) A; 0 where Gamma is
    singular (no root is taken there)."""
    v = 1.0 - w
    g00, g11 = w * a00 + v * r00, w * a11 + v * r11
    g01, g10 = w * a01 + v * r01, w * a10 + v * r10
    det_g = g00 * g11 - g01 * g10
    if det_g == 0.0:
        return 0.0
    j00, j11, j01, j10 = g11 / det_g, g00 / det_g, -g01 / det_g, -g10 / det_g
    d00, d01, d10, d11 = i00 - j00, i01 - j01, i10 - j10, i11 - j11
    m00, m01, m10, m11 = _ici_m(d00, d01, d10, d11, a00, a01, a10, a11)
    det_m = m00 * m11 - m01 * m10
    if det_m == 0.0:
        return 0.0
    # N = Gamma^-1 (A - R) Gamma^-1 A
    c00, c01, c10, c11 = a00 - r00, a01 - r01, a10 - r10, a11 - r11
    u00, u01 = j00 * c00 + j01 * c10, j00 * c01 + j01 * c11
    u10, u11 = j10 * c00 + j11 * c10, j10 * c01 + j11 * c11
    t00, t01 = u00 * j00 + u01 * j10, u00 * j01 + u01 * j11
    t10, t11 = u10 * j00 + u11 * j10, u10 * j01 + u11 * j11
    n00, n01 = t00 * a00 + t01 * a10, t00 * a01 + t01 * a11
    n10, n11 = t10 * a00 + t11 * a10, t10 * a01 + t11 * a11
    # tr(M^-1 N), M^-1 = [[m11, -m01], [-m10, m00]] / det_m
    return -((m11 * n00 - m01 * n10) + (-m10 * n01 + m00 * n11)) / det_m


@njit(cache=True, inline="always")
def _ici_update(x, P, y, Py, K, W):
    """Inverse covariance intersection of (x, P) with the position observation y ~ (p, Py)
    in place (:func:`coopfg.estimators.fusion.ici_update`, H the position map): w by the
    same nested grids and the root of its slope (:func:`coopfg.estimators.fusion.grid_omega`),
    then, with A = P_pos,
    D = Py^-1 - Gamma^-1 and M = (I + D A)^-1 D (2 x 2), the push-through form of
    C = (P^-1 + H' D H)^-1 that inverts no n x n matrix:

        C = P - P H' M H P,    K = C H' E = P H' (I + D A)^-1 E,   E = Py^-1 - (1 - w) Gamma^-1.
    """
    n = x.shape[0]
    a00, a01, a10, a11 = P[0, 0], P[0, 1], P[1, 0], P[1, 1]
    r00, r01, r10, r11 = Py[0, 0], Py[0, 1], Py[1, 0], Py[1, 1]
    det_r = r00 * r11 - r01 * r10
    i00, i11, i01, i10 = r11 / det_r, r00 / det_r, -r01 / det_r, -r10 / det_r
    lo, hi, best, f0 = 0.0, 1.0, 0.0, math.inf
    for _ in range(GRID_LEVELS):
        span = hi - lo
        for g in range(GRID_POINTS):
            w = lo + span * (g * (1.0 / (GRID_POINTS - 1)))
            f = _ici_shrink(w, a00, a01, a10, a11, r00, r01, r10, r11, i00, i01, i10, i11)
            if g == 0 or f < f0:  # the first minimum, as np.argmin
                f0, best = f, w
        step = span / (GRID_POINTS - 1)
        lo, hi = max(best - step, 0.0), min(best + step, 1.0)
    # the slope's root near the finest bracket (grid_omega): the bracket moved towards it
    # where both ends have one sign, then regula falsi
    s_lo = _ici_slope(lo, a00, a01, a10, a11, r00, r01, r10, r11, i00, i01, i10, i11)
    s_hi = _ici_slope(hi, a00, a01, a10, a11, r00, r01, r10, r11, i00, i01, i10, i11)
    for _ in range(ROOT_WALKS):
        right = s_lo < 0.0 and s_hi < 0.0 and hi < 1.0
        left = s_lo > 0.0 and s_hi > 0.0 and lo > 0.0
        if not (right or left):
            break
        width = hi - lo
        if right:
            lo, hi = hi, min(hi + width, 1.0)
        else:
            lo, hi = max(lo - width, 0.0), lo
        s_lo = _ici_slope(lo, a00, a01, a10, a11, r00, r01, r10, r11, i00, i01, i10, i11)
        s_hi = _ici_slope(hi, a00, a01, a10, a11, r00, r01, r10, r11, i00, i01, i10, i11)
    if s_lo < 0.0 and s_hi > 0.0:
        for _ in range(ROOT_STEPS):
            w = lo - s_lo * (hi - lo) / (s_hi - s_lo)
            s_w = _ici_slope(w, a00, a01, a10, a11, r00, r01, r10, r11, i00, i01, i10, i11)
            if s_w < 0.0:
                lo, s_lo = w, s_w
            else:
                hi, s_hi = w, s_w
        best = w
    w, v = best, 1.0 - best
    g00, g11 = w * a00 + v * r00, w * a11 + v * r11
    g01, g10 = w * a01 + v * r01, w * a10 + v * r10
    det_g = g00 * g11 - g01 * g10
    j00, j11, j01, j10 = g11 / det_g, g00 / det_g, -g01 / det_g, -g10 / det_g  # Gamma^-1
    d00, d01, d10, d11 = i00 - j00, i01 - j01, i10 - j10, i11 - j11
    b00, b01, b10, b11 = _ici_m(d00, d01, d10, d11, a00, a01, a10, a11)
    det_b = b00 * b11 - b01 * b10
    m00 = (b11 * d00 - b01 * d10) / det_b
    m01 = (b11 * d01 - b01 * d11) / det_b
    m10 = (b00 * d10 - b10 * d00) / det_b
    m11 = (b00 * d11 - b10 * d01) / det_b
    # T = I - M A = (I + D A)^-1, then T E (the inverse, not the difference, which cancels
    # where Py is ill-conditioned: the state 0.04 m off at cond(Py) = 1e7, a review found)
    t00, t01, t10, t11 = b11 / det_b, -b01 / det_b, -b10 / det_b, b00 / det_b
    e00, e01, e10, e11 = i00 - v * j00, i01 - v * j01, i10 - v * j10, i11 - v * j11
    q00, q01 = t00 * e00 + t01 * e10, t00 * e01 + t01 * e11
    q10, q11 = t10 * e00 + t11 * e10, t10 * e01 + t11 * e11
    PH = W[0]  # its first two columns: P H' before the update
    for i in range(n):
        PH[i, 0], PH[i, 1] = P[i, 0], P[i, 1]
    e0, e1 = y[0] - x[0], y[1] - x[1]
    for i in range(n):
        K[i, 0] = PH[i, 0] * q00 + PH[i, 1] * q10
        K[i, 1] = PH[i, 0] * q01 + PH[i, 1] * q11
        x[i] += K[i, 0] * e0 + K[i, 1] * e1
    for i in range(n):
        u0 = PH[i, 0] * m00 + PH[i, 1] * m10
        u1 = PH[i, 0] * m01 + PH[i, 1] * m11
        for j in range(n):
            P[i, j] -= u0 * PH[j, 0] + u1 * PH[j, 1]
    for i in range(n):
        for j in range(i + 1, n):
            P[i, j] = P[j, i] = 0.5 * (P[i, j] + P[j, i])


@njit(cache=True)
def _scratch(S, n):
    """The scratch arrays of :func:`_range_update` for S sigma points and n states:
    K, sig, Y, W, L, y, Py, Pb, zero2."""
    return (np.empty((n, 2)), np.empty((S, 5)), np.empty((S, 2)), np.empty((8, n, n)),
            np.zeros((5, 5)), np.empty(2), np.empty((2, 2)), np.empty((2, 2)),
            np.zeros((2, 2)))  # fmt: skip


@njit(cache=True)
def _range_update(x, P, Pi, Pk, Ps, keep, carry, carry_sent, p1x, p1y, P1, P1i, r, vr, rule,
                  weight, Wm, Wc, gamma2, iterations, gate, sig, Y, W, L, K, y, Py, Pb,
                  zero2):  # fmt: skip
    """One range r (variance vr) to a partner at (p1x, p1y) with position covariance P1
    (2, 2) (P1i its part independent of the receiver): its NIS against the predicted
    positions (returned;
    :func:`coopfg.estimators.decentralized.range_nis`), then, unless it exceeds ``gate``
    (the range is rejected), the update of x, P, Pi in place by ``rule``: the EKF update
    (RULE_EKF), the fixed-weight CI update with the receiver's weight ``weight``
    (RULE_DCI), or the UT pseudo-measurement y*, P* of the augmented [p1, p2, r] fused by
    SCI, CI, ICI or a Kalman update (RULE_SCI, RULE_CI, RULE_ICI, RULE_UT_KF), or its
    line-of-sight component fused by SCI (RULE_SCI_RADIAL). SCI carries the split's
    bookkeeping by the same gain (``carry``: Pk; line-of-sight SCI: Pk and, ``carry_sent``, Ps, with
    ``keep``).
    The rest are scratch: sig (S, 5), Y (S, 2), W (8, n, n), L (5, 5, zero off the blocks),
    K (n, 2), y (2,), Py, Pb (2, 2), zero2 (2, 2, zeros)."""
    S = Wm.shape[0]
    # NIS of the range against the predicted positions
    dist, hx, hy = _line_of_sight(x[0] - p1x, x[1] - p1y)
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
    if rule == RULE_EKF:
        R_eff = vr + _along(P1, hx, hy)
        _ekf_range_update(x, P, hx, hy, r - dist, R_eff, K, W)
        return nis
    if rule == RULE_DCI:
        _dci_range_update(x, P, hx, hy, r - dist, P1, vr, weight, K, W)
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
    cd = math.sqrt(cx * cx + cy * cy)
    if cd > COINCIDENT_EPS:
        ux0, uy0 = cx / cd, cy / cd
    else:
        ux0, uy0 = 1.0, 0.0
    for s in range(S):
        ddx, ddy = sig[s, 2] - sig[s, 0], sig[s, 3] - sig[s, 1]
        dd = math.sqrt(ddx * ddx + ddy * ddy)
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
    if rule == RULE_UT_KF:
        _fix_update(x, P, y[0], y[1], Py, K, W)  # a linear position update with R = P*
        return nis
    if rule == RULE_ICI:
        _ici_update(x, P, y, Py, K, W)
        return nis
    if rule == RULE_SCI_RADIAL:
        _sci_radial_update(x, P, Pi, Pk, Ps, keep, carry_sent, y, Py, hx, hy, vr, P1i,
                           iterations, W, K, Pb)  # fmt: skip
        return nis
    _sci_range_update(x, P, Pi, Pk, carry, y, Py, rule == RULE_SCI, iterations, W, K, Pb,
                      zero2)  # fmt: skip
    return nis


@njit(cache=True, inline="always")
def _store(xs, Ps, r, m, k, x, P, o, n):
    """xs[r, m, k] = x[o:o+n], Ps[r, m, k] = P[o:o+n, o:o+n] element by element (a slice
    assignment may copy through a temporary first, an allocation per epoch)."""
    for i in range(n):
        xs[r, m, k, i] = x[o + i]
        for j in range(n):
            Ps[r, m, k, i, j] = P[o + i, o + j]


@njit(cache=True)
def _agents_run(
    r, x0, P0, fix, fix_ok, var_fix, ranges, range_ok, var_r, delivered, part_ptr, part_link,
    part_agent, part_keep, reset_kept, reset_sent, slot, motion, F, Q, odom, density, dt, rule,
    weight, Wm, Wc, gamma2, fuse_with_fix, iterations, gate, xs, Ps, nis_sum, nis_count,
    rejected,
):  # fmt: skip
    """Run ``r`` of :func:`agents_filter`."""
    N, n = x0.shape[1], x0.shape[2]
    K1 = fix.shape[2]
    S = Wm.shape[0]
    x = np.empty((N, n))
    P = np.empty((N, n, n))
    Pi = np.empty((N, n, n))
    Pk = np.empty((N, n, n))  # during an epoch's fusions, the part of Pi kept after them
    Pt = np.empty((N, n, n))  # the independent part broadcast (line-of-sight SCI)
    sent_p = np.empty((N, 2))
    sent_P = np.empty((N, 2, 2))
    sent_Pi = np.empty((N, 2, 2))
    K, sig, Y, W, L, y, Py, Pb, zero2 = _scratch(S, n)
    Rf = np.zeros((2, 2))
    # Pi, the part of P independent of the partners, is read only by SCI: an agent's own
    # when it fuses a range (it has partners and, unless fuse_with_fix, an epoch without a
    # fix in this run); line-of-sight SCI also reads the broadcast one (Pt) of an agent
    # whose broadcasts a partner fuses; elsewhere they are not kept (the estimates do not
    # depend on them)
    keep_pi = np.zeros(N, dtype=np.bool_)
    keep_sent = np.zeros(N, dtype=np.bool_)
    for a in range(N):
        fuses = False
        if part_ptr[a + 1] > part_ptr[a]:
            for k in range(1, K1):
                if fuse_with_fix or not fix_ok[r, a, k]:
                    fuses = True
                    break
        keep_pi[a] = (rule == RULE_SCI or rule == RULE_SCI_RADIAL) and fuses
    if rule == RULE_SCI_RADIAL:
        for m in range(part_agent.shape[0]):
            keep_sent[part_agent[m]] = True
    # the part of Pi kept after an epoch's fusions (Pk): ut-sci keeps nothing of its
    # pseudo-measurement, so Pk is Pi but where a broadcast was given up
    keep_kept = np.zeros(N, dtype=np.bool_)
    for a in range(N):
        keep_kept[a] = keep_pi[a] and rule == RULE_SCI_RADIAL
        if keep_pi[a] and not keep_kept[a]:
            for k in range(1, K1):
                if reset_kept[r, a, k]:
                    keep_kept[a] = True
                    break
    for a in range(N):
        for i in range(n):  # element by element: no broadcasting code to compile
            x[a, i] = x0[r, a, i]
            for j in range(n):
                P[a, i, j] = Pi[a, i, j] = Pt[a, i, j] = P0[r, a, i, j]
        if slot[a] >= 0:
            _store(xs, Ps, r, slot[a], 0, x[a], P[a], 0, n)
    for k in range(1, K1):
        for a in range(N):
            if rule == RULE_NONE and slot[a] < 0:
                continue
            if motion == MOTION_CV:
                _predict_cv(x[a], P[a], Pi[a], Pt[a], F[k], Q[k], keep_pi[a], keep_sent[a])
            else:
                _predict_unicycle(x[a], P[a], Pi[a], Pt[a], odom[r, a, k, 0], odom[r, a, k, 1],
                                  odom[r, a, k, 2], density[a, 0] * dt[k],
                                  density[a, 1] * dt[k], density[a, 2] * dt[k],
                                  keep_pi[a], keep_sent[a])  # fmt: skip
            if fix_ok[r, a, k]:
                Rf[0, 0] = Rf[1, 1] = var_fix[r, a]
                _fix_update(x[a], P[a], fix[r, a, k, 0], fix[r, a, k, 1], Rf, K, W)
                if keep_pi[a]:
                    _joseph_pos(Pi[a], K, Rf, Pi[a], W)
                if keep_sent[a]:
                    _joseph_pos(Pt[a], K, Rf, Pt[a], W)
        if rule != RULE_NONE:
            for a in range(N):
                sent_p[a, 0], sent_p[a, 1] = x[a, 0], x[a, 1]
                for i in range(2):
                    for j in range(2):
                        sent_P[a, i, j] = P[a, i, j]
                        sent_Pi[a, i, j] = Pt[a, i, j] if keep_sent[a] else 0.0
            for a in range(N):  # what stays independent after this epoch
                if keep_kept[a]:
                    for i in range(n):
                        for j in range(n):
                            Pk[a, i, j] = Pi[a, i, j]
                    if reset_kept[r, a, k]:
                        _unrevealed(Pk[a])
                if keep_sent[a] and reset_sent[r, a, k]:
                    _unrevealed(Pt[a])
            for a in range(N):
                if fix_ok[r, a, k] and not fuse_with_fix:
                    continue
                for m in range(part_ptr[a], part_ptr[a + 1]):
                    e, j = part_link[m], part_agent[m]
                    if not (range_ok[r, e, k] and delivered[r, a, j, k]):
                        continue
                    v = _range_update(
                        x[a], P[a], Pi[a], Pk[a], Pt[a], part_keep[m], keep_kept[a],
                        keep_sent[a], sent_p[j, 0], sent_p[j, 1], sent_P[j], sent_Pi[j],
                        ranges[r, e, k], var_r[r, e], rule, weight, Wm, Wc, gamma2,
                        iterations, gate,
                        sig, Y, W, L, K, y, Py, Pb, zero2,
                    )  # fmt: skip
                    if v > gate:
                        rejected[r, a] += 1
                    elif slot[a] >= 0:
                        nis_sum[r, slot[a], k] += v
                        nis_count[r, slot[a], k] += 1
            for a in range(N):
                if keep_kept[a]:
                    for i in range(n):
                        for j in range(n):
                            Pi[a, i, j] = Pk[a, i, j]
        for a in range(N):
            if slot[a] >= 0:
                _store(xs, Ps, r, slot[a], k, x[a], P[a], 0, n)


@njit(cache=True, nogil=True)
def agents_filter(
    start, stop, x0, P0, fix, fix_ok, var_fix, ranges, range_ok, var_r, delivered, part_ptr,
    part_link, part_agent, part_keep, reset_kept, reset_sent, slot, motion, F, Q, odom,
    density, dt, rule, weight, Wm, Wc, gamma2, fuse_with_fix, iterations, gate, xs, Ps,
    nis_sum, nis_count, rejected,
):  # fmt: skip
    """Every agent's filter over runs start..stop-1 (its numpy path:
    coopfg.estimators.decentralized.filter_agents); without the GIL, so that threads can
    share the runs (:func:`coopfg.estimators.engine.run_split`). Per epoch: every agent
    predicts (``motion`` MOTION_CV: x = F_k x with F, Q (K+1, n, n); MOTION_UNICYCLE: the
    odometry increment odom (R, N, K+1, 3) with q = density (N, 3) * dt (K+1,)) and takes
    its fix; the broadcasts (position, its covariance and its independent part) are taken;
    then, unless ``rule`` is RULE_NONE, each agent a fuses the ranges of its partners
    part_agent[m] over links part_link[m], m in part_ptr[a]:part_ptr[a+1]
    (TeamScenario.partners' order), where the range is usable, the partner's broadcast
    delivered, and (unless fuse_with_fix) a has no fix this epoch (``weight``: the rule's
    one parameter, RULE_DCI's own CI weight). The split's bookkeeping
    (coopfg.estimators.split_schedule.split_schedule): reset_kept, reset_sent (R, N, K+1)
    bool, whether an agent's Pi and broadcast part keep only what its epoch-k broadcast
    does not reveal after epoch k, part_keep[m] what of a fusion stays its own (KEEP_*).
    Arrays as TeamScenario's: x0 (R, N, n), fix (R, N, K+1, 2), ranges (R, E, K+1),
    delivered (R, N, N, K+1). An agent with slot[a] >= 0 has its x, P and NIS written to
    xs, Ps (R, M, K+1, n[, n]), nis_sum, nis_count (R, M, K+1) at that slot; with
    RULE_NONE only those agents are filtered. ``rejected`` (R, N): the ranges the gate
    turned away."""
    for r in range(start, stop):
        _agents_run(
            r, x0, P0, fix, fix_ok, var_fix, ranges, range_ok, var_r, delivered, part_ptr,
            part_link, part_agent, part_keep, reset_kept, reset_sent, slot, motion, F, Q, odom,
            density, dt, rule, weight, Wm, Wc, gamma2, fuse_with_fix, iterations, gate, xs,
            Ps, nis_sum, nis_count, rejected,
        )  # fmt: skip


@njit(cache=True, inline="always")
def _joint_update(X, P, Hrow, nz, innovation, var, K, AP):
    """The Kalman update of the joint state X, P by one scalar observation with Jacobian
    row Hrow (D,) and variance var, in Joseph form (:func:`coopfg.estimators.fusion.ekf_update`):
    S = h P h' + var, K = P h' / S, P <- sym((I - K h) P (I - K h)' + K var K').
    ``nz`` holds, in increasing order, the indices where Hrow may be nonzero (a fix: one; a
    range: four), so that every sum over h runs over them alone, in the order of the dense
    sums it equals (a zero among them adds nothing)."""
    D = X.shape[0]
    S = var
    for i in nz:
        for j in nz:
            S += Hrow[i] * P[i, j] * Hrow[j]
    for i in range(D):
        s = 0.0
        for j in nz:
            s += P[i, j] * Hrow[j]
        K[i] = s / S
    for i in range(D):
        X[i] += K[i] * innovation
    # A P = P - K (h P); (A P) A' = A P - (A P h') K'
    for j in range(D):
        hp = 0.0
        for m in nz:
            hp += Hrow[m] * P[m, j]
        for i in range(D):
            AP[i, j] = P[i, j] - K[i] * hp
    for i in range(D):
        aph = 0.0
        for m in nz:
            aph += AP[i, m] * Hrow[m]
        for j in range(D):
            P[i, j] = AP[i, j] - aph * K[j] + K[i] * var * K[j]
    for i in range(D):
        for j in range(i + 1, D):
            v = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = v
            P[j, i] = v
    return S


@njit(cache=True)
def _central_run(
    r, X0, P0, fix, fix_ok, var_fix, ranges, range_ok, var_r, links, slot, motion, F, Q,
    odom, density, dt, gate, xs, Ps, nis_sum, nis_count, rejected,
):  # fmt: skip
    """Run ``r`` of :func:`central_ekf_filter`."""
    D = X0.shape[1]
    N = fix.shape[1]
    n = D // N
    K1 = fix.shape[2]
    E = links.shape[0]
    X = X0[r].copy()
    P = P0[r].copy()
    Hrow = np.zeros(D)
    K = np.empty(D)
    AP = np.empty((D, D))
    for a in range(N):
        if slot[a] >= 0:
            o = a * n
            _store(xs, Ps, r, slot[a], 0, X, P, o, n)
    for k in range(1, K1):
        for a in range(N):
            o = a * n
            if motion == MOTION_CV:
                b00, b01, b10, b11 = _cv_state_step(X, o, F[k])
                _shear_block(P, o, n, b00, b01, b10, b11)
                for i in range(n):
                    for j in range(n):
                        P[o + i, o + j] += Q[k, i, j]
            else:
                wx, wy = _unicycle_state_step(X, o, odom[r, a, k, 0], odom[r, a, k, 1],
                                              odom[r, a, k, 2])  # fmt: skip
                _shear_block(P, o, n, -wy, 0.0, wx, 0.0)
                _add_unicycle_noise(P, o, X[o + 2], density[a, 0] * dt[k],
                                    density[a, 1] * dt[k], density[a, 2] * dt[k])  # fmt: skip
        for a in range(N):
            if fix_ok[r, a, k]:
                o = a * n
                for c in range(2):  # x then y: independent, sequential = joint
                    Hrow[o + c] = 1.0
                    _joint_update(X, P, Hrow, (o + c,), fix[r, a, k, c] - X[o + c],
                                  var_fix[r, a], K, AP)  # fmt: skip
                    Hrow[o + c] = 0.0
        for e in range(E):
            if not range_ok[r, e, k]:
                continue
            s_, t_ = links[e, 0], links[e, 1]
            os_, ot = s_ * n, t_ * n
            d, ux, uy = _line_of_sight(X[os_] - X[ot], X[os_ + 1] - X[ot + 1])
            Hrow[os_], Hrow[os_ + 1], Hrow[ot], Hrow[ot + 1] = ux, uy, -ux, -uy
            innov = ranges[r, e, k] - d
            S = var_r[r, e]
            for i in (os_, os_ + 1, ot, ot + 1):
                for j in (os_, os_ + 1, ot, ot + 1):
                    S += Hrow[i] * P[i, j] * Hrow[j]
            v = innov * innov / S
            if v > gate:
                rejected[r] += 1
            else:
                for a in (s_, t_):
                    if slot[a] >= 0:
                        nis_sum[r, slot[a], k] += v
                        nis_count[r, slot[a], k] += 1
                lo, hi = min(os_, ot), max(os_, ot)
                _joint_update(X, P, Hrow, (lo, lo + 1, hi, hi + 1), innov, var_r[r, e], K, AP)
            Hrow[os_] = Hrow[os_ + 1] = Hrow[ot] = Hrow[ot + 1] = 0.0
        for a in range(N):
            if slot[a] >= 0:
                o = a * n
                _store(xs, Ps, r, slot[a], k, X, P, o, n)


@njit(cache=True, nogil=True)
def central_ekf_filter(start, stop, X0, P0, fix, fix_ok, var_fix, ranges, range_ok, var_r,
                       links, slot, motion, F, Q, odom, density, dt, gate, xs, Ps, nis_sum,
                       nis_count, rejected):  # fmt: skip
    """One EKF over the team's joint state X = [x_0, ..., x_{N-1}] (n states each) with
    every raw measurement, over runs start..stop-1 without the GIL (its numpy path:
    coopfg.baselines.central_ekf.CentralEKF): per epoch every agent's block
    predicts (``motion`` as in :func:`agents_filter`), every agent's usable fix in agent
    order, then every usable range of link e = (s, t) in link order, linearised at the
    current estimate (h: -u' at t's position, u' at s's, u from p_t to p_s), gated on its
    NIS against the joint prediction. X0 (R, N n), P0 (R, N n, N n); an agent with
    slot[a] >= 0 has its block of X, P and the NIS of its ranges written at that slot;
    ``rejected`` (R,): the ranges the gate turned away."""
    for r in range(start, stop):
        _central_run(
            r, X0, P0, fix, fix_ok, var_fix, ranges, range_ok, var_r, links, slot, motion, F,
            Q, odom, density, dt, gate, xs, Ps, nis_sum, nis_count, rejected,
        )  # fmt: skip
