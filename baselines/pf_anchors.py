"""The anchors of ``pf`` marginalized: each particle carries, in place of sampled anchor
states, a Gaussian N(mu^i, P^i) over every moving anchor's state (the numpy path; the
compiled one is :func:`coopfg.estimators.kernels_pf.pf_epoch`, tested equal).

A Rao-Blackwellized particle filter (Doucet, de Freitas, Murphy & Russell, "Rao-
Blackwellised particle filtering for dynamic Bayesian networks", UAI 2000; Schon,
Gustafsson & Nordlund, IEEE TSP 53(7), 2005): the particles sample the other agents' paths
x_O^i, and the anchors' conditional p(x_A | x_O^i, data) is kept in closed form, a Kalman
filter per particle. An anchor (``TeamScenario.anchors``) is fixed on its own schedule
(every epoch in a simulation; every ``--a1-fix-period`` seconds, 1 s by default, or as its
``fixes.csv`` says, on a recording), so its conditional is near-Gaussian, and sampling it
made the joint cloud the copies of a few ancestors (its precise fixes resampled everything;
issue #31 point 1). Per epoch and particle, in this order (the compiled epoch's too):

1. predict, mu <- f(mu), P <- F P F' + Q: the CV model's own F and Q (exact), or the
   unicycle's linearization at mu (:func:`coopfg.simulation.motion.unicycle_step`, the
   central EKF's);
2. each anchor's fix z (variance s^2), H its position: S = H P H' + s^2 I, d = z - H mu,
   K = P H' S^-1, mu <- mu + K d, P <- P - K S K', and the particle's log-weight
   l^i += -d' S^-1 d / 2 - log det S / 2 (the fix's predictive density given x_O^i);
3. each usable range r of a link with an anchor, in link order: with rho = |p_s - p_t| at
   mu and x_O^i, u = (p_s - p_t) / rho, H = +u' on p_s and -u' on p_t (the anchors' among
   them), g = P H', S_0 = H g and nu = r - rho, the range likelihood's two components
   (:mod:`coopfg.baselines.pf`: the share eps with c = 10 times the std) are predictive
   densities with S_c = S_0 + sigma^2 and S_0 + c^2 sigma^2:

       l^i += log[(1 - eps) N(nu; 0, S_1) + eps N(nu; 0, S_2)],

   and the posterior, a mixture of the two components' EKF updates with their
   responsibilities beta_c, is replaced by its mean and covariance (moment matching):
   with a = sum beta_c / S_c and b = sum beta_c / S_c^2,

       mu <- mu + g nu a,     P <- P - g g' (a - nu^2 (b - a^2));

   eps = 0 gives the EKF update, a = 1 / S_1;
4. the estimate of an anchor is the weighted mean of mu^i and the covariance
   sum w^i (P^i + (mu^i - mu)(mu^i - mu)') (the law of total covariance).

Where the anchor's covariance is small against the range's std (an anchor's fixes make it
so), the range's linearization at mu costs little; where it is not, the weights are off
(a review's Monte Carlo integral of the predictive density, sampled agent 2-5.5 m away:
their spread across particles 0.002 at an anchor std of 0.05 m against a range std of
0.5 m, 0.18 at 0.5 m against 0.5 m, 0.84 at 1.5 m against 0.3 m), and between sparse
fixes the anchor is an EKF rather than a Bayesian reference. A range between two
non-anchors stays a weight of the sampled states (:mod:`coopfg.baselines.pf`).
"""

from __future__ import annotations

import numpy as np

from coopfg.simulation.motion import unicycle_step


def slots(anchors, n: int) -> np.ndarray:
    """The joint state's indices of the anchors' states, anchor by anchor."""
    return np.concatenate([np.arange(a * n, (a + 1) * n) for a in anchors]).astype(np.int64)


def initial(X: np.ndarray, X0: np.ndarray, P0: np.ndarray, anchors, n: int) -> np.ndarray:
    """Every particle's anchors at the prior: their slots of X (R, M, D) set to x0 in place,
    and the anchors' joint covariance (R, M, A n, A n), P0's blocks."""
    idx = slots(anchors, n)
    X[..., idx] = X0[:, None, idx]
    M = X.shape[1]
    return np.repeat(P0[:, None][:, :, idx][..., idx], M, axis=1)


def predict(X: np.ndarray, PA: np.ndarray, anchors, model_name: str, n: int,
            motion: dict, Q_cv) -> None:  # fmt: skip
    """Step 1 of the module docstring, X's anchor slots and PA in place. ``motion``: the
    step's F (CV) or odom (R, N, 3) and sd (N, 3) (unicycle); ``Q_cv`` the CV model's Q."""
    R, M = X.shape[:2]
    A = len(anchors)
    Fb = np.zeros((R, M, A * n, A * n))
    Qb = np.zeros_like(Fb)
    for j, a in enumerate(anchors):
        o, b = a * n, slice(j * n, (j + 1) * n)
        if model_name == "cv":
            X[..., o: o + n] = X[..., o: o + n] @ motion["F"].T
            Fb[..., b, b], Qb[..., b, b] = motion["F"], Q_cv
        else:
            u = np.repeat(motion["odom"][:, a], M, axis=0)
            x_new, F, Q = unicycle_step(X[..., o: o + n].reshape(R * M, n), u,
                                        np.diag(motion["sd"][a] ** 2))  # fmt: skip
            X[..., o: o + n] = x_new.reshape(R, M, n)
            Fb[..., b, b], Qb[..., b, b] = F.reshape(R, M, n, n), Q.reshape(R, M, n, n)
    PA[...] = Fb @ PA @ np.swapaxes(Fb, -1, -2) + Qb


def fix_update(X: np.ndarray, PA: np.ndarray, anchors, n: int, meas: dict,
               lw: np.ndarray) -> None:  # fmt: skip
    """Step 2: each anchor's usable fix, X's anchor slots, PA and the log-weights lw
    (R, M) in place."""
    idx = slots(anchors, n)
    for j, a in enumerate(anchors):
        ok = meas["fix_ok"][:, a]
        if not ok.any():
            continue
        c = j * n
        mu = X[..., idx]
        g = PA[..., :, c: c + 2]  # P H'
        S = g[..., c: c + 2, :] + meas["fix_var"][:, a, None, None, None] * np.eye(2)
        Sinv = np.linalg.inv(S)
        d = meas["fix"][:, a, None, :] - mu[..., c: c + 2]
        K = g @ Sinv
        mu_new = mu + np.einsum("rmij,rmj->rmi", K, d)
        P_new = PA - K @ np.swapaxes(g, -1, -2)
        sel = ok[:, None]
        X[..., idx] = np.where(sel[..., None], mu_new, mu)
        PA[...] = np.where(sel[..., None, None], 0.5 * (P_new + np.swapaxes(P_new, -1, -2)),
                           PA)  # fmt: skip
        logw = -0.5 * np.einsum("rmi,rmij,rmj->rm", d, Sinv, d) - 0.5 * np.log(
            np.linalg.det(S))  # fmt: skip
        lw += np.where(sel, logw, 0.0)


def range_update(X: np.ndarray, PA: np.ndarray, anchors, n: int, s: int, t: int,
                 r: np.ndarray, ok: np.ndarray, std: np.ndarray, share: np.ndarray,
                 scale: float, lw: np.ndarray) -> None:  # fmt: skip
    """Step 3 for one link (s, t) with an anchor: the runs' range r (R,), usable where
    ``ok``, std and outlier share (R,); X's anchor slots, PA and lw in place."""
    idx = slots(anchors, n)
    pos = list(anchors)
    diff = X[..., s * n: s * n + 2] - X[..., t * n: t * n + 2]
    rho = np.hypot(diff[..., 0], diff[..., 1])
    u = diff / np.where(rho > 0.0, rho, 1.0)[..., None]
    H = np.zeros(X.shape[:2] + (len(pos) * n,))
    if s in pos:
        H[..., pos.index(s) * n: pos.index(s) * n + 2] += u
    if t in pos:
        H[..., pos.index(t) * n: pos.index(t) * n + 2] -= u
    g = np.einsum("rmij,rmj->rmi", PA, H)
    S0 = np.einsum("rmi,rmi->rm", H, g)
    nu = np.where(ok, r, 0.0)[:, None] - rho
    var = std[:, None] ** 2
    S1, S2 = S0 + var, S0 + scale**2 * var
    eps = share[:, None]
    with np.errstate(divide="ignore"):
        c1 = np.log1p(-eps) - 0.5 * nu**2 / S1 - 0.5 * np.log(S1)
        c2 = np.log(eps) - 0.5 * nu**2 / S2 - 0.5 * np.log(S2)
    plain = eps == 0.0
    ll = np.where(plain, c1, np.logaddexp(c1, c2))
    b1 = np.where(plain, 1.0, np.exp(c1 - ll))
    b2 = 1.0 - b1
    a = b1 / S1 + b2 / S2
    b = b1 / S1**2 + b2 / S2**2
    kappa = a - nu**2 * (b - a * a)
    use = ok[:, None] & (rho > 0.0)
    X[..., idx] += np.where(use[..., None], g * (nu * a)[..., None], 0.0)
    PA -= np.where(use[..., None, None], np.einsum("rmi,rmj->rmij", g, g)
                   * kappa[..., None, None], 0.0)  # fmt: skip
    lw += np.where(use, ll, 0.0)


def covariance(PA: np.ndarray, w: np.ndarray, j: int, n: int) -> np.ndarray:
    """sum_i w^i P^i of anchor j's block (R, n, n): what the anchors' spread of means
    leaves out of its covariance (step 4)."""
    b = slice(j * n, (j + 1) * n)
    return np.einsum("rm,rmij->rij", w, PA[..., b, b])
