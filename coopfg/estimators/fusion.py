"""Fusion of an estimate with an observation of part of its state: Kalman (Joseph form),
covariance intersection (CI) and split covariance intersection (SCI), batched.

Notation (DESIGN section 2): the prior (x, P) with P = Pd + Pi (dependent + independent
part) and an observation y of H x with covariance R = Rd + Ri.

SCI (Li & Nashashibi, "Split covariance intersection filter: theory and its application to
vehicle localization", IEEE T-ITS 2013; the paper's eq. (sci), written for a partial
observation through H):

    Pa = Pd / w + Pi          Pb = Rd / (1 - w) + Ri
    K  = Pa H' (H Pa H' + Pb)^-1
    x  <- x + K (y - H x)
    P  <- (I - K H) Pa (I - K H)' + K Pb K'          (= (I - K H) Pa for this gain)
    Pi <- (I - K H) Pi (I - K H)' + K Ri K'          Pd <- P - Pi

w in (0, 1) minimises det(P) = det(Pa) det(Pb) / det(H Pa H' + Pb), found by a batched
bisection on the sign of d log det P / dw (the objective is convex in w).

Where the prior has a dependent part (Pd != 0) the update uses w >= OMEGA_FLOOR (1e-3):
the minimiser on [OMEGA_FLOOR, 1), max(root, OMEGA_FLOOR), since the objective is convex.
Near w = 0, Pa = Pd / w + Pi is large along Pd and the update cancels it again in
(I - K H) Pa (I - K H)', so the rounding of Pd comes back multiplied by about 1 / w: at the
root's lower end (w ~ 2^-41, where the optimum discards the prior's dependent part because
the observation fixes that direction) by ~1e12. Measured on MR.CLAM dataset 7 (every
ordered pair, 10 runs, unicycle model): without the floor this path and the compiled
kernel (:mod:`coopfg.estimators.kernels`), the same equations in another order, disagreed
by up to 35 m on A2's position (``ut-sci-radial``, 4 -> 5) and 5.5 m (``ut-sci``, 4 -> 3);
with it, by at most 7.4e-8 m (floors of 1e-4 and 1e-2: 8.7e-6 and 2.2e-9 m; on Plaza1 the
two agree to 4e-11 with or without it). Where the floor binds (at most 1% of a filter's
updates on a MR.CLAM pair, 48 of 4,850 for ``ut-sci`` on 5 -> 3; 1 of 95,920 on 300 runs of
the paper's pool scenario; none on the default scenario or Plaza1) det P is at most 0.11%
above the unconstrained minimum. With Pd = 0 (no dependent part yet: the first range)
Pa = Pi for every w, nothing is amplified, and w keeps its root (w -> 0, Pb -> Rd + Ri).
CI is SCI with Pi = Ri = 0; the Kalman update is SCI with Pd = Rd = 0 (then w is moot).

The paper prints ``K = P1 (P1 + P2)^-1`` (full-state observation) and, in its
positioning update, puts ``P_iE`` inside the update of ``P_E``; both are resolved as above.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0


def _t(A: np.ndarray) -> np.ndarray:
    return np.swapaxes(A, -1, -2)


def symmetrize(A: np.ndarray) -> np.ndarray:
    return 0.5 * (A + _t(A))


def observe(H: np.ndarray, x: np.ndarray) -> np.ndarray:
    """H x, batched: H shared (m, n) or per run (B, m, n); x (B, n)."""
    if H.ndim == 2:
        return x @ H.T
    return np.einsum("bij,bj->bi", H, x)


def joseph(P: np.ndarray, K: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(I - K H) P (I - K H)' + K R K', batched (H shared (m, n) or per run (B, m, n))."""
    IKH = np.eye(P.shape[-1]) - K @ H
    return symmetrize(IKH @ P @ _t(IKH) + K @ R @ _t(K))


def inv_small(S: np.ndarray) -> np.ndarray:
    """Inverse of a batch of 1 x 1 or 2 x 2 matrices in closed form (LAPACK's per-matrix
    call costs ~50 times more at this size); larger ones through np.linalg.inv."""
    m = S.shape[-1]
    if m == 1:
        return 1.0 / S
    if m == 2:
        det = _det2(S)
        out = np.empty_like(S)
        out[..., 0, 0] = S[..., 1, 1] / det
        out[..., 1, 1] = S[..., 0, 0] / det
        out[..., 0, 1] = -S[..., 0, 1] / det
        out[..., 1, 0] = -S[..., 1, 0] / det
        return out
    return np.linalg.inv(S)


def kalman_gain(P: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
    """K = P H' (H P H' + R)^-1, batched; S is at most 2 x 2 here, inverted in closed form."""
    PHt = P @ _t(H)
    S = H @ PHt + R
    if S.shape[-1] <= 2:
        return PHt @ inv_small(S)
    return _t(np.linalg.solve(_t(S), _t(PHt)))


def ekf_update(
    x: np.ndarray, P: np.ndarray, innovation: np.ndarray, H: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Extended) Kalman update in Joseph form given the innovation z - h(x) and the
    Jacobian H of h at x. Returns (x, P, K); K so that callers can reuse the gain."""
    K = kalman_gain(P, H, R)
    x_new = x + np.einsum("bij,bj->bi", K, innovation)
    return x_new, joseph(P, K, H, R), K


def kf_update(
    x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray, H: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear Kalman update in Joseph form, z = H x + v, v ~ N(0, R). Returns (x, P, K)."""
    return ekf_update(x, P, z - observe(H, x), H, R)


#: the smallest omega SCI fuses with where the prior has a dependent part (module docstring)
OMEGA_FLOOR = 1e-3


def _logdet(A: np.ndarray) -> np.ndarray:
    sign, val = np.linalg.slogdet(A)
    return np.where(sign > 0, val, np.inf)


def _split_parts(w, Pd, Pi, Rd, Ri):
    w = w[:, None, None]
    return Pd / w + Pi, Rd / (1.0 - w) + Ri


def sci_logdet(w: np.ndarray, Pd, Pi, Rd, Ri, H) -> np.ndarray:
    """log det P(w) = log det Pa + log det Pb - log det (H Pa H' + Pb), batched over w."""
    Pa, Pb = _split_parts(w, Pd, Pi, Rd, Ri)
    S = H @ Pa @ _t(H) + Pb
    return _logdet(Pa) + _logdet(Pb) - _logdet(S)


def sci_logdet_derivative(w: np.ndarray, Pd, Pi, Rd, Ri, H) -> np.ndarray:
    """d/dw log det P(w) for any shapes, from d log det A = tr(A^-1 dA):

    tr(Pa^-1 dPa) + tr(Pb^-1 dPb) - tr(S^-1 (H dPa H' + dPb)),
    dPa = -Pd / w^2,  dPb = Rd / (1 - w)^2,  S = H Pa H' + Pb.
    """
    Pa, Pb = _split_parts(w, Pd, Pi, Rd, Ri)
    ww = w[:, None, None]
    dPa = -Pd / ww**2
    dPb = Rd / (1.0 - ww) ** 2
    S = H @ Pa @ _t(H) + Pb
    dS = H @ dPa @ _t(H) + dPb

    def tr_solve(A, B):
        return np.trace(np.linalg.solve(A, B), axis1=-2, axis2=-1)

    return tr_solve(Pa, dPa) + tr_solve(Pb, dPb) - tr_solve(S, dS)


def _det2(M: np.ndarray) -> np.ndarray:
    return M[..., 0, 0] * M[..., 1, 1] - M[..., 0, 1] * M[..., 1, 0]


def char_coefficients4(N: np.ndarray) -> tuple[np.ndarray, ...]:
    """e1..e4 of the eigenvalues of 4 x 4 matrices N (B, 4, 4): the sums of their k x k
    principal minors, so det(I + t N) = 1 + e1 t + e2 t^2 + e3 t^3 + e4 t^4."""
    a = [[N[:, i, j] for j in range(4)] for i in range(4)]
    e1 = a[0][0] + a[1][1] + a[2][2] + a[3][3]
    # 2 x 2 minors m2[i][j] = a_ii a_jj - a_ij a_ji (i < j)
    e2 = sum(a[i][i] * a[j][j] - a[i][j] * a[j][i] for i in range(4) for j in range(i + 1, 4))

    def det3(i: int, j: int, k: int) -> np.ndarray:
        return (
            a[i][i] * (a[j][j] * a[k][k] - a[j][k] * a[k][j])
            - a[i][j] * (a[j][i] * a[k][k] - a[j][k] * a[k][i])
            + a[i][k] * (a[j][i] * a[k][j] - a[j][j] * a[k][i])
        )

    e3 = det3(1, 2, 3) + det3(0, 2, 3) + det3(0, 1, 3) + det3(0, 1, 2)
    e4 = np.linalg.det(N)
    return e1, e2, e3, e4


class SCIObjective:
    """log det P(w) for a batch, with the per-batch work done once so that each evaluation
    costs O(n) scalar operations per run instead of three determinants.

    With t = 1/w and s = 1/(1 - w):

    - log det(Pd t + Pi) = log det Pi + log(1 + e1 t + e2 t^2 + ... + en t^n), e_k the
      elementary symmetric polynomials of the eigenvalues of N = Pi^-1 Pd (sums of its k x k
      principal minors; all >= 0 since N is similar to the PSD L^-1 Pd L^-T), when every
      Pi is positive definite; = log det Pd + n log t when every Pi is zero (plain CI);
    - det(Rd s + Ri) and det(H Pd H' t + H Pi H' + Ri + Rd s) are 2 x 2, in closed form.

    Other shapes (m != 2, or a singular nonzero Pi) fall back to :func:`sci_logdet`.
    Tested equal to :func:`sci_logdet`.
    """

    def __init__(self, Pd, Pi, Rd, Ri, H):
        self.args = (Pd, Pi, Rd, Ri, H)
        self.fast = H.ndim == 2 and H.shape[0] == 2
        if not self.fast:
            return
        n = Pd.shape[-1]
        self.n = n
        if not Pi.any():
            self.coef = None
            self.logdet_a = _logdet(Pd)
        else:
            sign, self.logdet_a = np.linalg.slogdet(Pi)
            if np.any(sign <= 0) or n != 4:
                self.fast = False
                return
            self.coef = np.clip(char_coefficients4(np.linalg.solve(Pi, Pd)), 0.0, None)
        # Pb = Rd s + Ri: det = s^2 det Rd + s cross + det Ri
        self.det_rd, self.det_ri = _det2(Rd), _det2(Ri)
        self.cross = (
            Rd[:, 0, 0] * Ri[:, 1, 1] + Rd[:, 1, 1] * Ri[:, 0, 0] - 2.0 * Rd[:, 0, 1] * Ri[:, 0, 1]
        )
        # S = A t + B + C s, entries (00, 11, 01)
        A = H @ Pd @ H.T
        B = H @ Pi @ H.T + Ri
        self.S = [(A[:, i, j], B[:, i, j], Rd[:, i, j]) for i, j in ((0, 0), (1, 1), (0, 1))]

    def __call__(self, w: np.ndarray) -> np.ndarray:
        if not self.fast:
            return sci_logdet(w, *self.args)
        t = 1.0 / w
        s = 1.0 / (1.0 - w)
        if self.coef is None:
            f = self.logdet_a + self.n * np.log(t)
        else:
            e1, e2, e3, e4 = self.coef
            f = self.logdet_a + np.log1p(t * (e1 + t * (e2 + t * (e3 + t * e4))))
        det_b = s * s * self.det_rd + s * self.cross + self.det_ri
        (a0, b0, c0), (a1, b1, c1), (a2, b2, c2) = self.S
        s00 = a0 * t + b0 + c0 * s
        s11 = a1 * t + b1 + c1 * s
        s01 = a2 * t + b2 + c2 * s
        det_s = s00 * s11 - s01 * s01
        with np.errstate(invalid="ignore", divide="ignore"):
            out = f + np.log(det_b) - np.log(det_s)
        return np.where((det_b > 0) & (det_s > 0), out, np.inf)

    def derivative(self, w: np.ndarray) -> np.ndarray:
        """d/dw log det P(w) (fast shapes only), with dt/dw = -t^2, ds/dw = s^2:

        Pa term: -t^2 p'(t)/p(t), p(t) = 1 + e1 t + ... + e4 t^4 (CI: -n t);
        Pb term: s^2 (2 s det Rd + cross) / det Pb;
        S term: -(dS00 S11 + S00 dS11 - 2 S01 dS01) / det S, dSij = -a_ij t^2 + c_ij s^2.
        """
        t = 1.0 / w
        s = 1.0 / (1.0 - w)
        if self.coef is None:
            d = -self.n * t
        else:
            e1, e2, e3, e4 = self.coef
            p = 1.0 + t * (e1 + t * (e2 + t * (e3 + t * e4)))
            dp = e1 + t * (2.0 * e2 + t * (3.0 * e3 + t * 4.0 * e4))
            d = -t * t * dp / p
        det_b = s * s * self.det_rd + s * self.cross + self.det_ri
        d = d + s * s * (2.0 * s * self.det_rd + self.cross) / det_b
        (a0, b0, c0), (a1, b1, c1), (a2, b2, c2) = self.S
        s00, s11, s01 = a0 * t + b0 + c0 * s, a1 * t + b1 + c1 * s, a2 * t + b2 + c2 * s
        tt, ss = t * t, s * s
        d00, d11, d01 = c0 * ss - a0 * tt, c1 * ss - a1 * tt, c2 * ss - a2 * tt
        return d - (d00 * s11 + s00 * d11 - 2.0 * s01 * d01) / (s00 * s11 - s01 * s01)


def optimal_omega(Pd, Pi, Rd, Ri, H, iterations: int = 40) -> np.ndarray:
    """Batched minimisation of det P(w) over w in (0, 1).

    Bisection on the sign of d/dw log det P (log det P is convex in w): after
    ``iterations`` halvings the bracket is 2^-iterations wide (1e-12 for 40) and its
    midpoint is returned. The root of the derivative is well conditioned where the
    minimum of det P, flat to second order, is not: comparing det values pins w only to
    ~1e-8, enough to move P by ~1e-5, so two implementations that compare values disagree
    there, while the derivative's sign pins w to rounding. Shapes without the closed-form
    objective use the general derivative :func:`sci_logdet_derivative`; where a matrix in
    it is singular, golden section on :func:`sci_logdet`.
    """
    objective = SCIObjective(Pd, Pi, Rd, Ri, H)
    B = Pd.shape[0]
    if objective.fast:
        derivative = objective.derivative
    else:

        def derivative(w: np.ndarray) -> np.ndarray:
            return sci_logdet_derivative(w, Pd, Pi, Rd, Ri, H)

    a = np.zeros(B)
    b = np.ones(B)
    try:
        for _ in range(iterations):
            mid = 0.5 * (a + b)
            with np.errstate(divide="ignore", invalid="ignore"):
                rising = derivative(mid) > 0  # the minimum lies to the left
            b = np.where(rising, mid, b)
            a = np.where(rising, a, mid)
        return 0.5 * (a + b)
    except np.linalg.LinAlgError:  # a singular Pa, Pb or S: compare values instead
        return _golden_omega(objective, B, iterations)


def _golden_omega(objective, B: int, iterations: int) -> np.ndarray:
    """Golden-section search of ``objective`` on (0, 1), batched."""
    a = np.zeros(B)
    b = np.ones(B)
    c = b - GOLDEN * (b - a)
    d = a + GOLDEN * (b - a)
    fc = objective(c)
    fd = objective(d)
    for _ in range(iterations):
        left = fc <= fd  # minimum in [a, d]
        b = np.where(left, d, b)
        a = np.where(left, a, c)
        c_new = np.where(left, b - GOLDEN * (b - a), d)
        d_new = np.where(left, c, a + GOLDEN * (b - a))
        probe = np.where(left, c_new, d_new)
        f_probe = objective(probe)
        fc, fd = np.where(left, f_probe, fd), np.where(left, fc, f_probe)
        c, d = c_new, d_new
    return 0.5 * (a + b)


@dataclass
class Fused:
    """Result of a fusion: state, covariance and its split, the weight used and the gain
    (which a team's bookkeeping applies to the other parts it carries)."""

    x: np.ndarray
    P: np.ndarray
    Pi: np.ndarray
    Pd: np.ndarray
    omega: np.ndarray
    K: np.ndarray | None = None


def sci_update(
    x: np.ndarray,
    Pd: np.ndarray,
    Pi: np.ndarray,
    y: np.ndarray,
    Rd: np.ndarray,
    Ri: np.ndarray,
    H: np.ndarray,
    omega: np.ndarray | None = None,
    iterations: int = 40,
) -> Fused:
    """Split covariance intersection of (x, Pd + Pi) with y ~ (H x, Rd + Ri); see module doc.

    Shapes: x (B, n), Pd/Pi (B, n, n), y (B, m), Rd/Ri (B, m, m), H (m, n) or per run
    (B, m, n). ``omega`` (B,) overrides the det-minimising weight, which is kept at or
    above :data:`OMEGA_FLOOR` where Pd != 0 (module docstring).
    """
    if omega is None:
        omega = optimal_omega(Pd, Pi, Rd, Ri, H, iterations)
        dependent = np.any(Pd != 0.0, axis=(-2, -1))
        omega = np.where(dependent, np.maximum(omega, OMEGA_FLOOR), omega)
    Pa, Pb = _split_parts(omega, Pd, Pi, Rd, Ri)
    K = kalman_gain(Pa, H, Pb)
    x_new = x + np.einsum("bij,bj->bi", K, y - observe(H, x))
    P = joseph(Pa, K, H, Pb)
    Pi_new = joseph(Pi, K, H, Ri)
    return Fused(x_new, P, Pi_new, P - Pi_new, omega, K)


def ci_update(
    x: np.ndarray, P: np.ndarray, y: np.ndarray, R: np.ndarray, H: np.ndarray, iterations: int = 40
) -> Fused:
    """Covariance intersection: SCI with both estimates fully dependent (Pi = Ri = 0)."""
    return sci_update(x, P, np.zeros_like(P), y, R, np.zeros_like(R), H, iterations=iterations)


def ici_information(w: np.ndarray, P: np.ndarray, R: np.ndarray, H: np.ndarray):
    """The fused information of inverse covariance intersection of a prior (x, P) with an
    observation y ~ (H x, R) whose errors share unknown common information (Noack, Sijs,
    Reinhardt & Hanebeck, "Decentralized data fusion with inverse covariance intersection",
    Automatica 79, 2017; the common information bounded in the observation's space, as the
    full-state form bounds it in the state's):

        Gamma = w H P H' + (1 - w) R,       C^-1 = P^-1 + H' (R^-1 - Gamma^-1) H

    (with H = I: P^-1 + R^-1 - (w P + (1 - w) R)^-1, the paper's form). Returns (C^-1,
    R^-1, Gamma^-1), batched over w (B,)."""
    Ht = _t(H)
    HPH = H @ P @ Ht
    Gamma = w[:, None, None] * HPH + (1.0 - w)[:, None, None] * R
    R_inv, G_inv = np.linalg.inv(R), np.linalg.inv(Gamma)
    return np.linalg.inv(P) + Ht @ (R_inv - G_inv) @ H, R_inv, G_inv


def ici_logdet(w: np.ndarray, P, R, H) -> np.ndarray:
    """log det C(w) of :func:`ici_information` (the objective its weight minimises), by the
    determinant lemma in the observation's space, A = H P H':

        log det C = log det P - log det(I + (R^-1 - Gamma^-1) A)

    (m x m; closed-form inverses for m <= 2, so that the weight's search costs no n x n
    inversion; tested equal to the information form)."""
    sign, logdet_p = np.linalg.slogdet(P)
    out = logdet_p + _ici_shrink(w, H @ P @ _t(H), R)
    return np.where(sign > 0, out, np.inf)


def _ici_shrink(w: np.ndarray, A: np.ndarray, R: np.ndarray) -> np.ndarray:
    """-log det(I + (R^-1 - Gamma^-1) A), Gamma = w A + (1 - w) R: what the fusion takes off
    log det P (inf where the matrix is not positive)."""
    return _ICIShrink(A, R)(w)


class _ICIShrink:
    """:func:`_ici_shrink` as a function of w alone, w (B,) or a grid (B, G) per run; the
    2 x 2 entries written out."""

    def __init__(self, A: np.ndarray, R: np.ndarray):
        self.A, self.R, self.m = A, R, A.shape[-1]
        self.R_inv = inv_small(R)

    def __call__(self, w: np.ndarray) -> np.ndarray:
        A, R = self.A, self.R
        if self.m != 2:
            wb = w.reshape(len(w), -1)
            Gamma = wb[..., None, None] * A[:, None] + (1.0 - wb)[..., None, None] * R[:, None]
            M = np.eye(self.m) + (self.R_inv[:, None] - np.linalg.inv(Gamma)) @ A[:, None]
            det_m = np.linalg.det(M).reshape(w.shape)
        else:
            def e(M, i, j):
                return M[:, i, j] if w.ndim == 1 else M[:, i, j, None]

            v = 1.0 - w
            g00 = w * e(A, 0, 0) + v * e(R, 0, 0)
            g11 = w * e(A, 1, 1) + v * e(R, 1, 1)
            g01 = w * e(A, 0, 1) + v * e(R, 0, 1)
            g10 = w * e(A, 1, 0) + v * e(R, 1, 0)
            det_g = g00 * g11 - g01 * g10
            Ri = self.R_inv
            d00 = e(Ri, 0, 0) - g11 / det_g
            d11 = e(Ri, 1, 1) - g00 / det_g
            d01 = e(Ri, 0, 1) + g01 / det_g
            d10 = e(Ri, 1, 0) + g10 / det_g
            m00 = 1.0 + d00 * e(A, 0, 0) + d01 * e(A, 1, 0)
            m01 = d00 * e(A, 0, 1) + d01 * e(A, 1, 1)
            m10 = d10 * e(A, 0, 0) + d11 * e(A, 1, 0)
            m11 = 1.0 + d10 * e(A, 0, 1) + d11 * e(A, 1, 1)
            det_m = m00 * m11 - m01 * m10
        with np.errstate(invalid="ignore", divide="ignore"):
            out = -np.log(det_m)
        return np.where(det_m > 0, out, np.inf)


#: the nested grids of :func:`grid_omega`: points per level and levels (each level's
#: bracket, two steps of the last, is 8 times narrower: the finest step 1 / (16 8^5) ~ 1.9e-6;
#: det C is flat there, within ~3e-12 of its minimum, a review measured)
GRID_POINTS, GRID_LEVELS = 17, 6
#: the moves of the finest bracket towards the slope's root, and the regula-falsi steps
#: to it (:func:`grid_omega`)
ROOT_WALKS, ROOT_STEPS = 2, 2


def grid_omega(objective, B: int, points: int = GRID_POINTS, levels: int = GRID_LEVELS,
               slope=None) -> np.ndarray:  # fmt: skip
    """The w in [0, 1] minimising ``objective`` (of w (B, G)), batched, by nested grids:
    ``points`` equally spaced on [0, 1], then on the two steps around the best of them,
    ``levels`` times. It makes no convexity assumption at the first level and costs
    ``levels`` batched calls (a golden section, one call per step, costs ten times more
    in numpy's per-call overhead).

    ``slope`` (the objective's derivative, of w (B,)): then w is the root of the slope near
    the finest bracket, [best - step, best + step]: where the slope has one sign at both
    ends the bracket moves by its width towards the root (twice at most: near-equal grid
    points, whose order a round-off decides, can put the best one on the root's other
    side), and two steps of regula falsi take w to the root where the slope changes sign
    (elsewhere the best grid point: a minimum at 0 or 1). That makes w continuous in the
    inputs: the grids alone leave such points a step apart (the compiled engine, whose
    round-off differs, left the numpy path by 6e-7 m), and the objective is too flat at
    that step to compare them (its slope is not)."""
    lo, hi = np.zeros(B), np.ones(B)
    best = np.zeros(B)
    t = np.linspace(0.0, 1.0, points)
    for _ in range(levels):
        grid = lo[:, None] + (hi - lo)[:, None] * t
        f = objective(grid)
        i = np.argmin(f, axis=1)
        best = grid[np.arange(B), i]
        step = (hi - lo) / (points - 1)
        lo, hi = np.maximum(best - step, 0.0), np.minimum(best + step, 1.0)
    if slope is None:
        return best
    s_lo, s_hi = slope(lo), slope(hi)
    for _ in range(ROOT_WALKS):
        right = (s_lo < 0.0) & (s_hi < 0.0) & (hi < 1.0)
        left = (s_lo > 0.0) & (s_hi > 0.0) & (lo > 0.0)
        if not (right.any() or left.any()):
            break
        width = hi - lo
        lo, hi = (np.where(right, hi, np.where(left, np.maximum(lo - width, 0.0), lo)),
                  np.where(right, np.minimum(hi + width, 1.0), np.where(left, lo, hi)))  # fmt: skip
        s_lo, s_hi = slope(lo), slope(hi)
    ok = (s_lo < 0.0) & (s_hi > 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        for _ in range(ROOT_STEPS):  # regula falsi, keeping the root bracketed
            w = lo - s_lo * (hi - lo) / np.where(ok, s_hi - s_lo, 1.0)
            s_w = slope(np.where(ok, w, best))
            below = s_w < 0.0
            lo, s_lo = np.where(below, w, lo), np.where(below, s_w, s_lo)
            hi, s_hi = np.where(below, hi, w), np.where(below, s_hi, s_w)
    return np.where(ok, w, best)


def ici_slope(w: np.ndarray, A: np.ndarray, R: np.ndarray) -> np.ndarray:
    """d/dw of :func:`_ici_shrink`, -log det M with M = I + (R^-1 - Gamma^-1) A, Gamma = w A +
    (1 - w) R, for 2 x 2 A, R and w (B,): dGamma^-1/dw = -Gamma^-1 (A - R) Gamma^-1, so

        d/dw (-log det M) = -tr(M^-1 Gamma^-1 (A - R) Gamma^-1 A)."""
    W = w[:, None, None]
    G_inv = inv_small(W * A + (1.0 - W) * R)
    M = np.eye(2) + (inv_small(R) - G_inv) @ A
    dM = G_inv @ (A - R) @ G_inv @ A
    return -np.einsum("bij,bji->b", inv_small(M), dM)


def ici_update(x: np.ndarray, P: np.ndarray, y: np.ndarray, R: np.ndarray, H: np.ndarray,
               omega: np.ndarray | None = None) -> Fused:  # fmt: skip
    """Inverse covariance intersection of (x, P) with y ~ (H x, R), batched
    (:func:`ici_information`), in its gain form

        C = (C^-1)^-1,   K = C H' (R^-1 - (1 - w) Gamma^-1),   x <- x + K (y - H x)

    (the two weights C (P^-1 - w H' Gamma^-1 H) and K sum to the identity on x, so the
    estimate is unbiased for every w; with H = I it is the paper's x = K_a x_a + K_b x_b).
    ``omega`` (B,) overrides the weight, otherwise the one in [0, 1] that minimises
    det C, by nested grids refined on its slope where the observation is 2-D
    (:func:`grid_omega`, :func:`ici_slope`; tested against a brute-force search).
    w = 0 leaves the prior as it is (Gamma = R). Pi, Pd: 0, C (everything dependent, as
    CI)."""
    if omega is None:
        A = H @ P @ _t(H)
        slope = (lambda w: ici_slope(w, A, R)) if A.shape[-1] == 2 else None
        omega = grid_omega(_ICIShrink(A, R), x.shape[0], slope=slope)
    info, R_inv, G_inv = ici_information(omega, P, R, H)
    C = symmetrize(np.linalg.inv(info))
    K = C @ _t(H) @ (R_inv - (1.0 - omega)[:, None, None] * G_inv)
    x_new = x + np.einsum("bij,bj->bi", K, y - observe(H, x))
    return Fused(x_new, C, np.zeros_like(C), C, omega, K)
