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
golden-section search on log det(P) (the objective is unimodal in w).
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


def joseph(P: np.ndarray, K: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(I - K H) P (I - K H)' + K R K', batched (H shared (m, n) or per run (B, m, n))."""
    IKH = np.eye(P.shape[-1]) - K @ H
    return symmetrize(IKH @ P @ _t(IKH) + K @ R @ _t(K))


def kalman_gain(P: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
    """K = P H' (H P H' + R)^-1, batched (solved, never inverted)."""
    PHt = P @ _t(H)
    S = H @ PHt + R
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
    return ekf_update(x, P, z - x @ H.T, H, R)


def _logdet(A: np.ndarray) -> np.ndarray:
    sign, val = np.linalg.slogdet(A)
    return np.where(sign > 0, val, np.inf)


def _split_parts(w, Pd, Pi, Rd, Ri):
    w = w[:, None, None]
    return Pd / w + Pi, Rd / (1.0 - w) + Ri


def sci_logdet(w: np.ndarray, Pd, Pi, Rd, Ri, H) -> np.ndarray:
    """log det P(w) = log det Pa + log det Pb - log det (H Pa H' + Pb), batched over w."""
    Pa, Pb = _split_parts(w, Pd, Pi, Rd, Ri)
    S = H @ Pa @ H.T + Pb
    return _logdet(Pa) + _logdet(Pb) - _logdet(S)


def optimal_omega(Pd, Pi, Rd, Ri, H, iterations: int = 40) -> np.ndarray:
    """Batched golden-section minimisation of det P(w) over w in (0, 1).

    After ``iterations`` steps the bracket has width 0.618^iterations; the midpoint is
    returned. Only interior points are evaluated, so w is never exactly 0 or 1.
    """
    B = Pd.shape[0]
    a = np.zeros(B)
    b = np.ones(B)
    c = b - GOLDEN * (b - a)
    d = a + GOLDEN * (b - a)
    fc = sci_logdet(c, Pd, Pi, Rd, Ri, H)
    fd = sci_logdet(d, Pd, Pi, Rd, Ri, H)
    for _ in range(iterations):
        left = fc <= fd  # minimum in [a, d]
        b = np.where(left, d, b)
        a = np.where(left, a, c)
        c_new = np.where(left, b - GOLDEN * (b - a), d)
        d_new = np.where(left, c, a + GOLDEN * (b - a))
        probe = np.where(left, c_new, d_new)
        f_probe = sci_logdet(probe, Pd, Pi, Rd, Ri, H)
        fc, fd = np.where(left, f_probe, fd), np.where(left, fc, f_probe)
        c, d = c_new, d_new
    return 0.5 * (a + b)


@dataclass
class Fused:
    """Result of a fusion: state, covariance and its split, and the weight used."""

    x: np.ndarray
    P: np.ndarray
    Pi: np.ndarray
    Pd: np.ndarray
    omega: np.ndarray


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

    Shapes: x (B, n), Pd/Pi (B, n, n), y (B, m), Rd/Ri (B, m, m), H (m, n).
    ``omega`` (B,) overrides the det-minimising weight.
    """
    if omega is None:
        omega = optimal_omega(Pd, Pi, Rd, Ri, H, iterations)
    Pa, Pb = _split_parts(omega, Pd, Pi, Rd, Ri)
    K = kalman_gain(Pa, H, Pb)
    x_new = x + np.einsum("bij,bj->bi", K, y - x @ H.T)
    P = joseph(Pa, K, H, Pb)
    Pi_new = joseph(Pi, K, H, Ri)
    return Fused(x_new, P, Pi_new, P - Pi_new, omega)


def ci_update(
    x: np.ndarray, P: np.ndarray, y: np.ndarray, R: np.ndarray, H: np.ndarray, iterations: int = 40
) -> Fused:
    """Covariance intersection: SCI with both estimates fully dependent (Pi = Ri = 0)."""
    return sci_update(x, P, np.zeros_like(P), y, R, np.zeros_like(R), H, iterations=iterations)
