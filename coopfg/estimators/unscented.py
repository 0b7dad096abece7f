"""The scaled unscented transform, batched, and the range-to-position map of the paper.

Paper eq. (sig), (wgh), (utmc); Julier, "The scaled unscented transformation" (ACC 2002);
Wan & van der Merwe (2000). With n the dimension:

    lambda = alpha^2 (n + kappa) - n
    X_0 = m,   X_i = m + (sqrt((n + lambda) P))_i,   X_{i+n} = m - (sqrt((n + lambda) P))_i
    W0m = lambda / (n + lambda),   W0c = W0m + 1 - alpha^2 + beta,   Wi = 1 / (2 (n + lambda))
    y = sum_i Wm_i f(X_i),   Py = sum_i Wc_i (f(X_i) - y)(f(X_i) - y)'

The matrix square root is the lower Cholesky factor L (P = L L'), whose columns are the
rows of the upper factor that filterpy's ``MerweScaledSigmaPoints`` uses, so the points
are the same, in the same order.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: Below this separation [m] the direction from A1 to A2 is undefined (see ``range_to_position``).
COINCIDENT_EPS = 1e-9


@dataclass(frozen=True)
class SigmaWeights:
    """Weights of the scaled sigma-point set for dimension n."""

    n: int
    alpha: float
    beta: float
    kappa: float

    @property
    def lam(self) -> float:
        return self.alpha**2 * (self.n + self.kappa) - self.n

    @property
    def Wm(self) -> np.ndarray:
        c = 0.5 / (self.n + self.lam)
        w = np.full(2 * self.n + 1, c)
        w[0] = self.lam / (self.n + self.lam)
        return w

    @property
    def Wc(self) -> np.ndarray:
        w = self.Wm.copy()
        w[0] += 1 - self.alpha**2 + self.beta
        return w


def clipped_cholesky(A: np.ndarray) -> np.ndarray:
    """Lower-triangular L with L L' = A for positive-semidefinite A (B, n, n), batched: the
    Cholesky recursion with every non-positive pivot set to zero and its column left empty.

        d_j = A_jj - sum_{k<j} L_jk^2;  L_jj = sqrt(d_j) if d_j > 0 else 0;
        L_ij = (A_ij - sum_{k<j} L_ik L_jk) / L_jj  (i > j; 0 where L_jj = 0)

    It equals the Cholesky factor where A is positive definite, keeps a block-diagonal A
    block-diagonal, and is what the compiled kernel's ``_chol2`` does for 2 x 2 blocks.
    """
    B, n, _ = A.shape
    L = np.zeros_like(A)
    for j in range(n):
        d = A[:, j, j] - np.einsum("bk,bk->b", L[:, j, :j], L[:, j, :j])
        ok = d > 0.0
        L[:, j, j] = np.sqrt(np.where(ok, d, 0.0))
        rest = A[:, j + 1 :, j] - np.einsum("bik,bk->bi", L[:, j + 1 :, :j], L[:, j, :j])
        L[:, j + 1 :, j] = np.where(ok[:, None], rest / np.where(ok, L[:, j, j], 1.0)[:, None], 0)
    return L


def psd_sqrt(P: np.ndarray) -> np.ndarray:
    """A square root L with L L' = P, batched over leading axes.

    The lower Cholesky factor; where a matrix fails it (a singular or slightly indefinite
    input), :func:`clipped_cholesky` for that matrix alone, so the transform never fails on
    a degenerate covariance and one degenerate run never changes the square roots of the
    others (batch invariance; the compiled kernel factors run by run, the same way).
    """
    P = 0.5 * (P + np.swapaxes(P, -1, -2))
    try:
        return np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        pass
    flat = P.reshape(-1, *P.shape[-2:])
    out = np.empty_like(flat)
    bad = np.zeros(len(flat), dtype=bool)
    for i, A in enumerate(flat):
        try:
            out[i] = np.linalg.cholesky(A)
        except np.linalg.LinAlgError:
            bad[i] = True
    out[bad] = clipped_cholesky(flat[bad])
    return out.reshape(P.shape)


def sigma_points(mean: np.ndarray, cov: np.ndarray, weights: SigmaWeights) -> np.ndarray:
    """Sigma points (B, 2n+1, n) of means (B, n) and covariances (B, n, n)."""
    n = weights.n
    L = psd_sqrt((n + weights.lam) * cov)  # (B, n, n); column i is the i-th offset
    offsets = np.swapaxes(L, -1, -2)  # (B, n, n); row i is the i-th offset
    return np.concatenate(
        [mean[:, None, :], mean[:, None, :] + offsets, mean[:, None, :] - offsets], axis=1
    )


def unscented_transform(
    mean: np.ndarray,
    cov: np.ndarray,
    fn: Callable[[np.ndarray], np.ndarray],
    weights: SigmaWeights,
) -> tuple[np.ndarray, np.ndarray]:
    """Mean (B, m) and covariance (B, m, m) of fn(x), x ~ (mean, cov), batched.

    ``fn`` maps sigma points (B, 2n+1, n) to (B, 2n+1, m).
    """
    Y = fn(sigma_points(mean, cov, weights))
    y = np.einsum("s,bsm->bm", weights.Wm, Y)
    dY = Y - y[:, None, :]
    Py = np.einsum("s,bsi,bsj->bij", weights.Wc, dY, dY)
    return y, Py


def range_to_position(sigmas: np.ndarray) -> np.ndarray:
    """The paper's transform T: A2 on the ray from A1 through A2, at the sampled range.

        T(s) = s_A1 + s_r (s_A2 - s_A1) / ||s_A2 - s_A1||

    for augmented points s = [s_A1 (2), s_A2 (2), s_r (1)], sigmas (B, S, 5) -> (B, S, 2).
    The paper prints ``X_A2 + X_r + u/d``, which adds a range to a position; its text
    (and DESIGN section 2) describe the ray above, which is what is implemented.

    Coincident agents: where ||s_A2 - s_A1|| < COINCIDENT_EPS the direction is undefined.
    Such a point takes the direction of the central sigma point (the mean, index 0); if the
    means coincide too, the +x axis. The output is always finite.
    """
    p1 = sigmas[..., 0:2]
    diff = sigmas[..., 2:4] - p1
    d = np.linalg.norm(diff, axis=-1, keepdims=True)
    ok = d > COINCIDENT_EPS
    unit = diff / np.where(ok, d, 1.0)
    centre = unit[:, :1, :]
    centre_ok = ok[:, :1, :]
    fallback = np.where(centre_ok, centre, np.array([1.0, 0.0]))
    unit = np.where(ok, unit, fallback)
    return p1 + sigmas[..., 4:5] * unit


def augmented_prior(
    p1: np.ndarray, P1: np.ndarray, p2: np.ndarray, P2: np.ndarray, r: np.ndarray, var_r: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """m = [p1, p2, r], C = blockdiag(P1, P2, var_r) (paper's x_AUG, P_AUG), batched."""
    B = p1.shape[0]
    m = np.concatenate([p1, p2, r[:, None]], axis=1)
    C = np.zeros((B, 5, 5))
    C[:, 0:2, 0:2] = P1
    C[:, 2:4, 2:4] = P2
    C[:, 4, 4] = var_r
    return m, C


def range_pseudo_measurement(
    p1: np.ndarray,
    P1: np.ndarray,
    p2: np.ndarray,
    P2: np.ndarray,
    r: np.ndarray,
    var_r: np.ndarray,
    weights: SigmaWeights,
) -> tuple[np.ndarray, np.ndarray]:
    """The UT's estimate (y*, P*) of A2's position from A1's broadcast and one range.

    p1, P1: A1's broadcast position and its covariance; p2, P2: A2's predicted position and
    covariance; r, var_r: the range and its variance. Shapes (B, 2), (B, 2, 2), (B,).
    """
    m, C = augmented_prior(p1, P1, p2, P2, r, var_r)
    return unscented_transform(m, C, range_to_position, weights)
