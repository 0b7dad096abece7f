"""``pf``: a particle filter over the joint state of the team, the Bayesian reference of
the causal estimators: its estimate is the posterior mean under the model, also where the
posterior is a ring or has two modes and the MAP (iSAM2) or a Gaussian filter is not the
best causal estimate (issue #31).

Sequential importance resampling (Gordon, Salmond & Smith, "Novel approach to
nonlinear/non-Gaussian Bayesian state estimation", IEE Proc. F 140(2), 1993; Doucet &
Johansen, "A tutorial on particle filtering and smoothing", 2009). Per run, M particles
of the joint state X = [x_0, ..., x_{N-1}] with log-weights l^i; per epoch k:

1. propagate each agent, a fix z (isotropic variance s^2) entering the proposal (the
   locally optimal proposal where the fix is linear in the noise; Doucet, Godsill &
   Andrieu 2000) and its predictive density added to l^i:

   - CV, velocities marginalized (the mixed linear/nonlinear filter of Schon, Gustafsson
     & Nordlund, IEEE TSP 53(7), 2005): a particle holds its position p and its
     velocity's conditional mean v-hat, the run one conditional covariance Sigma per
     agent (:func:`cv_step`). With C = F_v Sigma F_v' + Q (F_v = F[:, 2:]) the joint
     predictive covariance and m = F [p; v-hat] its mean, p <- m_p + L e with L L' = C_pp,
     or with a fix p <- m_p + K d + L e, d = z - m_p, S = C_pp + s^2 I, K = C_pp S^-1,
     L L' = C_pp - K C_pp, l^i += -d' S^-1 d / 2; then v-hat <- m_v + G (p - m_p),
     G = C_vp C_pp^-1, and Sigma <- C_vv - G C_pv;
   - unicycle, x <- x * u_k * Exp(n), n = [n_xy, phi] ~ N(0, dt_k diag(q_fwd, q_lat,
     q_turn)) (the model of :mod:`coopfg.simulation.motion`, exactly GTSAM's
     ``BetweenFactorPose2``): phi from its prior, n_xy from its prior or, with a fix, from
     its exact posterior given phi (:func:`unicycle_proposal`), l^i += log N(z; p', S);

2. weight by every usable range of link (s, t), l^i += log p(r | d^i),
   d^i = |p_s^i - p_t^i|, with

       p(r | d) = (1 - eps) N(r; d, sigma^2) + eps N(r; d, (c sigma)^2),   c = 10,

   the share eps of ranges from a broad component: a mixture where the filters have a
   hard gate, so no range is lost to an estimate that a wrong mode drives. eps is each
   link's measured share (:func:`outlier_shares`: on a recording the fitted sensor
   models' count of outliers by the rule of succession, measured outside the judged
   window when cross-fitted; 0, the plain Gaussian, in a simulation's exact model), or
   ``pf_outlier_share`` where that is larger. Without it a recording's gross ranges
   collapse the cloud: on MR.CLAM 2 -> 1 (whole, 1 run; 10 of the fit's 115 ranges
   outliers, std 0.037 m) ANEES 2e28 with eps = 0, 6.3 with the measured share (RMSE
   0.983 -> 0.962 m);
3. normalise, w^i = exp(l^i) / sum exp(l^j); the estimate is the weighted mean
   (the heading's circular) and the weighted covariance of each agent's block (the
   heading's deviations wrapped; with CV, Sigma added to the velocity's: the law of total
   covariance);
4. resample where the effective sample size 1 / sum (w^i)^2 is below half the particles:
   systematic (Kitagawa 1996; Douc, Cappe & Moulines 2005), M ordered points (u + i) / M
   with one u ~ U[0, 1) per run and epoch, the weights reset to equal; then one
   Metropolis-Hastings move of each particle in its newest noise (:func:`move`).

It is centralized (it sees every measurement, whatever the communication graph delivered,
as ``central-ekf`` and ``isam2`` do) and joint over every agent; a team beyond
:data:`MAX_MOVING` moving agents besides its anchors is refused (the particles a good
approximation needs grow exponentially with the sampled dimension). Epoch 0 is the prior
(x0, P0), as for every estimator.

Reproducible wherever it runs: each run's draws come from a generator seeded by the run's
initial estimates (:func:`run_seed`), so a run gives the same numbers in any chunk, on any
worker, and no later measurement changes an earlier estimate.

The draws are made here, per epoch (numpy's PCG64), and both engines run on them: the
compiled epoch (:func:`coopfg.estimators.kernels_pf.pf_epoch`) and the numpy path
(:func:`numpy_epoch`), tested equal; the move runs in numpy for both.

The anchors (fixed on their own schedule) are not sampled: each particle carries a Gaussian of their
states, predicted, fixed and ranged in closed form (a Rao-Blackwellized filter,
:mod:`coopfg.baselines.pf_anchors`); the particles sample the other agents. Sampling an
anchor too, its precise fixes resampled the joint cloud at every fix and made the others'
clouds copies of a few ancestors: on the default scenario (10 runs x 200 epochs, 2000
particles) A2's RMSE was 1.17x iSAM2's with ANEES 7.8; marginalized, 1.008x with 2.37
(iSAM2 2.30; :attr:`ParticleFilter.marginalize_anchors` turns it off).

What it is not yet: precise ranges between sampled agents against a broad prior still
leave a handful of particles at an epoch, and the move refreshes only the newest step's
noise (the particle counts measured: ``docs/estimators.md``).
"""

from __future__ import annotations

import hashlib

import numpy as np
from coopfg.baselines import pf_anchors

from coopfg.config import ConfigError
from coopfg.estimators.base import Estimates, Estimator
from coopfg.estimators.engine import use_kernel
from coopfg.estimators.kernels import MOTION_CV, MOTION_UNICYCLE
from coopfg.estimators.messages import raw_measurement_numbers
from coopfg.simulation import se2
from coopfg.simulation.motion import MotionModel, motion_model
from coopfg.simulation.team import TeamScenario

#: the most sampled agents (moving, no anchor) it runs on
MAX_MOVING = 3
#: the broad component's standard deviation over the range's
OUTLIER_SCALE = 10.0
#: resample where the effective sample size falls below this share of the particles
RESAMPLE_BELOW = 0.5
#: the move's step b in noise space (:func:`move`): a proposal that keeps 87% of the
#: particle's noise and replaces the rest
PCN_STEP = 0.5
#: the compiled epoch's name (:meth:`ParticleFilter.kernel`)
PF_KERNEL = "pf_epoch"


def run_seed(team: TeamScenario, r: int) -> int:
    """The seed of run r's draws: a digest of what the run gives the estimator before its
    first epoch (its initial estimates and their covariances), so the same run draws the
    same numbers in any batch of runs, and no later measurement changes an earlier
    estimate (the filter stays causal)."""
    h = hashlib.blake2b(digest_size=8)
    for a in (team.x0[r], team.P0[r]):
        h.update(np.ascontiguousarray(a).tobytes())
    return int.from_bytes(h.digest(), "little")


def range_log_likelihood(q: np.ndarray, std, share, scale: float = OUTLIER_SCALE):
    """log p(r | d) up to a constant (module docstring), q = (r - d)^2 / std^2, with the
    outlier share ``share`` (a number, or per run broadcasting as ``std``); where it is 0,
    the plain Gaussian -q / 2."""
    share = np.asarray(share, dtype=float)
    with np.errstate(divide="ignore"):
        a = np.log1p(-share) - 0.5 * q - np.log(std)
        b = np.log(share) - 0.5 * q / scale**2 - np.log(scale * std)
    return np.where(share == 0.0, -0.5 * q, np.logaddexp(a, b))


def outlier_shares(team: TeamScenario, least: float) -> np.ndarray:
    """The outlier share of each run's links (R, E) that ``pf`` weighs ranges with: the
    team's measured one (a recording's fitted sensor models, ``range_outlier_share``; 0 in
    a simulation), or ``least`` (``FilterConfig.pf_outlier_share``) where that is more."""
    measured = (np.zeros(team.range_std.shape) if team.range_outlier_share is None
                else team.range_outlier_share)  # fmt: skip
    return np.ascontiguousarray(np.maximum(measured, least), dtype=float)


def _root(C: np.ndarray) -> np.ndarray:
    """L with L L' = C for stacked symmetric positive semi-definite C (..., m, m)."""
    lam, V = np.linalg.eigh(0.5 * (C + np.swapaxes(C, -1, -2)))
    return V * np.sqrt(np.clip(lam, 0.0, None))[..., None, :]


def cv_step(F: np.ndarray, Q: np.ndarray, Sigma: np.ndarray, fix_var: np.ndarray,
            fix_ok: np.ndarray) -> dict:  # fmt: skip
    """The CV model's step for velocities marginalized (module docstring), every run and
    agent at once: with Sigma (R, N, 2, 2) the velocity's conditional covariance before
    it, the joint predictive covariance C = F_v Sigma F_v' + Q, F_v = F[:, 2:]; the
    position's proposal root Lc (of C_pp, or with a fix, of C_pp - K C_pp, K = C_pp S^-1,
    S = C_pp + var I), K, S^-1, the gain G = C_vp C_pp^-1 of the velocity on the sampled
    position, and Sigma after it, C_vv - G C_pv."""
    Fv = F[:, 2:]
    C = Fv @ Sigma @ Fv.T + Q
    Cpp, Cpv, Cvv = C[..., :2, :2], C[..., :2, 2:], C[..., 2:, 2:]
    S = Cpp + fix_var[..., None, None] * np.eye(2)
    Sinv = np.linalg.inv(S)
    K = Cpp @ Sinv
    Lc = np.where(fix_ok[..., None, None], _root(Cpp - K @ Cpp), _root(Cpp))
    G = np.swapaxes(np.linalg.solve(Cpp, Cpv), -1, -2)
    return {"K": K, "Lc": Lc, "Sinv": Sinv, "G": G, "Sigma": Cvv - G @ Cpv}


def propagate(X: np.ndarray, eps: np.ndarray, model: MotionModel, k: int, motion: dict,
              meas: dict, lw: np.ndarray, agents=None):  # fmt: skip
    """Every particle (R, M, D) through step k-1 -> k with noise eps (R, M, D); with the CV
    model (particles [p, v-hat] per agent) an agent's fix enters the position's proposal,
    its weight -d' S^-1 d / 2 added to the log-weights ``lw`` (R, M) in place (module
    docstring). ``agents``: the sampled ones (default all); the others' slots are copied."""
    n = model.dim
    out = X.copy()
    for a in range(X.shape[-1] // n) if agents is None else agents:
        s = slice(a * n, (a + 1) * n)
        if model.name == "cv":
            m = X[..., s] @ motion["F"].T
            K, Lc, Sinv, G = (motion[q][:, a] for q in ("K", "Lc", "Sinv", "G"))
            ok = meas["fix_ok"][:, a, None]
            d = meas["fix"][:, a, None, :] - m[..., :2]
            p = m[..., :2] + np.where(ok[..., None], np.einsum("rij,rmj->rmi", K, d), 0.0)
            p = p + np.einsum("rij,rmj->rmi", Lc, eps[..., a * n: a * n + 2])
            lw += np.where(ok, -0.5 * np.einsum("rmi,rij,rmj->rm", d, Sinv, d), 0.0)
            out[..., a * n: a * n + 2] = p
            out[..., a * n + 2: a * n + 4] = m[..., 2:] + np.einsum("rij,rmj->rmi", G,
                                                                    p - m[..., :2])
        else:
            out[..., s] = unicycle_proposal(X[..., s], eps[..., s], motion["odom"][:, a],
                                            motion["sd"][a], meas["fix"][:, a],
                                            meas["fix_var"][:, a], meas["fix_ok"][:, a], lw)
    return out


def unicycle_proposal(x, e, odom, sd, z, var, ok, lw):
    """One agent's poses x (R, M, 3) through x * u * Exp(n), n = [n_xy, phi], with the
    noise e (R, M, 3): phi = sd_theta e_theta from its prior, and n_xy from its prior
    N(0, Dg), Dg = diag(sd_u^2, sd_v^2), or where the agent has a fix z (variance ``var``,
    runs where ``ok``) from its posterior given the fix. Given phi the new position is
    affine in n_xy, p = p' + A n_xy with p' the pose x * u's and A = R(theta') V(phi) (V the
    SE(2) exponential's, :func:`coopfg.simulation.se2.expmap`), so that posterior is exact:
    S = A Dg A' + var I, K = Dg A' S^-1, n_xy = K (z - p') + L e_xy with L L' = Dg - K A Dg,
    and the weight N(z; p', S) (its log-determinant included: it depends on phi) is added
    to ``lw`` (R, M) in place. The returned poses are (R, M, 3)."""
    moved = se2.compose(x, np.broadcast_to(odom[:, None, :], x.shape))
    phi = sd[2] * e[..., 2]
    small = np.abs(phi) < 1e-6
    safe = np.where(small, 1.0, phi)
    va = np.where(small, 1.0 - phi**2 / 6, np.sin(safe) / safe)
    vb = np.where(small, phi / 2, (1.0 - np.cos(safe)) / safe)
    c, s_ = np.cos(moved[..., 2]), np.sin(moved[..., 2])
    # A = R(theta') V(phi), V = [[va, -vb], [vb, va]]
    A = np.stack([np.stack([c * va - s_ * vb, -c * vb - s_ * va], -1),
                  np.stack([s_ * va + c * vb, -s_ * vb + c * va], -1)], -2)  # fmt: skip
    Dg = np.array([sd[0] ** 2, sd[1] ** 2])
    n_xy = sd[:2] * e[..., :2]
    if ok.any():
        d = z[:, None, :] - moved[..., :2]
        S = np.einsum("rmij,j,rmkj->rmik", A, Dg, A) + var[:, None, None, None] * np.eye(2)
        Sinv = np.linalg.inv(S)
        K = Dg[:, None] * np.einsum("rmji,rmjk->rmik", A, Sinv)
        C = np.diag(Dg) - np.einsum("rmij,rmjk->rmik", K, A) * Dg
        post = np.einsum("rmij,rmj->rmi", K, d) + np.einsum("rmij,rmj->rmi", _root2(C),
                                                             e[..., :2])  # fmt: skip
        n_xy = np.where(ok[:, None, None], post, n_xy)
        logw = -0.5 * np.einsum("rmi,rmij,rmj->rm", d, Sinv, d) - 0.5 * np.log(
            np.linalg.det(S))  # fmt: skip
        lw += np.where(ok[:, None], logw, 0.0)
    out = np.empty_like(x)
    out[..., :2] = moved[..., :2] + np.einsum("rmij,rmj->rmi", A, n_xy)
    out[..., 2] = moved[..., 2] + phi
    return out


def _root2(C: np.ndarray) -> np.ndarray:
    """The lower Cholesky factor of stacked symmetric positive definite 2 x 2 matrices, in
    closed form (as the kernel computes it)."""
    L = np.zeros_like(C)
    L[..., 0, 0] = np.sqrt(C[..., 0, 0])
    L[..., 1, 0] = C[..., 1, 0] / L[..., 0, 0]
    L[..., 1, 1] = np.sqrt(C[..., 1, 1] - L[..., 1, 0] ** 2)
    return L


def advance(X: np.ndarray, PA, eps: np.ndarray, model: MotionModel, k: int, motion: dict,
            meas: dict, share, anchors=(), Q_cv=None):  # fmt: skip
    """Every particle through epoch k's step and measurements (steps 1-2 of the module
    docstring, without the normalisation): the particles, the anchors' covariances (None
    without anchors) and the log-likelihood (R, M) the epoch adds to each weight. The
    sampled agents are propagated with the noise eps; the marginalized anchors predicted,
    fixed and ranged in closed form (:mod:`coopfg.baselines.pf_anchors`)."""
    lw = np.zeros(X.shape[:2])
    others = [a for a in range(X.shape[-1] // model.dim) if a not in anchors]
    X = propagate(X, eps, model, k, motion, meas, lw, others)
    if len(anchors):
        PA = PA.copy()
        pf_anchors.predict(X, PA, anchors, model.name, model.dim, motion, Q_cv)
        pf_anchors.fix_update(X, PA, anchors, model.dim, meas, lw)
    lw += measurement_log_likelihood(X, model, meas, share, anchors, PA)
    return X, PA, lw


def numpy_epoch(X, logw, eps, u, model, k, motion, meas, share, anchors=(), PA=None,
                Q_cv=None):  # fmt: skip
    """The readable form of one epoch (module docstring), on every run: the particles,
    the anchors' covariances and log-weights after it, each agent's weighted mean (R, N, n)
    and covariance, whether each run resampled and each particle's ancestor. ``meas``: the
    epoch's fix, fix_ok, fix_var, ranges, rng_ok, range_std and the links."""
    n = model.dim
    R, M, D = X.shape
    X, PA, ll = advance(X, PA, eps, model, k, motion, meas, share, anchors, Q_cv)
    lw = logw + ll
    w = np.exp(lw - lw.max(axis=1, keepdims=True))
    c = np.cumsum(w, axis=1)
    w, c = w / c[:, -1:], c / c[:, -1:]
    mean, cov = weighted_moments(X, w, n)
    for j, a in enumerate(anchors):
        cov[:, a] += pf_anchors.covariance(PA, w, j, n)
    resample = 1.0 / (w**2).sum(axis=1) < RESAMPLE_BELOW * M
    new_logw = np.log(w)
    ancestors = np.broadcast_to(np.arange(M), (R, M)).copy()
    for r in np.flatnonzero(resample):
        pos = (u[r] + np.arange(M)) / M
        ancestors[r] = np.minimum(np.searchsorted(c[r], pos, side="left"), M - 1)
        X[r] = X[r, ancestors[r]]
        if PA is not None:
            PA[r] = PA[r, ancestors[r]]
        new_logw[r] = 0.0
    return X, PA, new_logw, mean, cov, resample, ancestors


def measurement_log_likelihood(X: np.ndarray, model: MotionModel, meas: dict, share,
                               anchors=(), PA=None) -> np.ndarray:  # fmt: skip
    """Each particle's log-likelihood (R, M) of the epoch's measurements that the proposal
    leaves to the weights: every usable range (the fixes are in the proposal, module
    docstring); ``share`` the outlier share, one number or per run and link (R, E). A
    link with a marginalized anchor updates that anchor's Gaussian (X's anchor slots and
    PA in place) and adds its predictive density
    (:func:`coopfg.baselines.pf_anchors.range_update`)."""
    n = model.dim
    R, M, D = X.shape
    share = np.broadcast_to(share, meas["range_std"].shape)
    lw = np.zeros((R, M))
    for e, (s, t) in enumerate(meas["links"]):
        ok = meas["rng_ok"][:, e]
        if s in anchors or t in anchors:
            pf_anchors.range_update(X, PA, anchors, n, int(s), int(t), meas["ranges"][:, e],
                                    ok, meas["range_std"][:, e], share[:, e], OUTLIER_SCALE,
                                    lw)  # fmt: skip
            continue
        d = np.hypot(*np.moveaxis(X[..., s * n: s * n + 2] - X[..., t * n: t * n + 2], -1, 0))
        std, eps = meas["range_std"][:, e, None], share[:, e, None]
        with np.errstate(invalid="ignore"):
            q = (np.where(ok, meas["ranges"][:, e], 0.0)[:, None] - d) ** 2 / std**2
        lw += np.where(ok[:, None], range_log_likelihood(q, std, eps), 0.0)
    return lw


#: the per-run arrays of a step's motion and measurement dictionaries (first axis: runs)
_PER_RUN = ("K", "Lc", "Sinv", "G", "odom", "fix", "fix_ok", "fix_var", "ranges", "rng_ok",
            "range_std")  # fmt: skip


def _runs_of(d: dict, rows: np.ndarray) -> dict:
    return {key: v[rows] if key in _PER_RUN else v for key, v in d.items()}


def move(X: np.ndarray, before: np.ndarray, eps: np.ndarray, ancestors: np.ndarray,
         runs: np.ndarray, model: MotionModel, k: int, motion: dict, meas: dict, share,
         xi: np.ndarray, v: np.ndarray, anchors=(), PA=None, PA_before=None,
         Q_cv=None):  # fmt: skip
    """The resampled ``runs``' particles after one Metropolis-Hastings move each (module
    docstring): each particle is its ancestor's state before the epoch (``before``) carried
    by the noise e it was drawn with; the move proposes e' = sqrt(1 - b^2) e + b xi (the
    preconditioned Crank-Nicolson step, which leaves the noise's N(0, I) invariant) and
    takes it with probability min(1, L(e') / L(e)), L what the weights carry of the noise:
    the proposal's fix weight (:func:`unicycle_proposal`'s depends on the heading noise; the
    CV model's on the ancestor only, where it cancels) and the ranges'
    (:func:`measurement_log_likelihood`); v (R, M) the uniform draws. The move leaves
    the filtering distribution invariant and keeps each particle near its own mode; it
    breaks up the copies resampling made. With marginalized anchors (the sampled agents'
    noise moves; the anchors' Gaussians follow in closed form) it returns the anchors'
    covariances too: (X, PA)."""
    if runs.size == 0:
        return X, PA
    rows = runs[:, None]
    start, e = before[rows, ancestors[runs]], eps[rows, ancestors[runs]]
    start_PA = None if PA is None else PA_before[rows, ancestors[runs]]
    mo, me = _runs_of(motion, runs), _runs_of(meas, runs)
    share = np.broadcast_to(share, meas["range_std"].shape)[runs]
    # the resampled particles again, then the proposal
    current, PA_cur, ll = advance(start, start_PA, e, model, k, mo, me, share, anchors, Q_cv)
    b = PCN_STEP
    e_new = np.sqrt(1.0 - b * b) * e + b * xi[runs]
    proposed, PA_new, ll_new = advance(start, start_PA, e_new, model, k, mo, me, share,
                                       anchors, Q_cv)  # fmt: skip
    with np.errstate(invalid="ignore"):
        take = np.log(v[runs]) < ll_new - ll
    out = X.copy()
    out[runs] = np.where(take[..., None], proposed, current)
    if PA is None:
        return out, None
    out_PA = PA.copy()
    out_PA[runs] = np.where(take[..., None, None], PA_new, PA_cur)
    return out, out_PA


def weighted_moments(X: np.ndarray, w: np.ndarray, n: int):
    """Each agent's weighted mean (R, N, n) and covariance (R, N, n, n) from particles
    (R, M, D) with normalised weights (R, M); a heading (n = 3) circularly."""
    R, M, D = X.shape
    Xa = X.reshape(R, M, D // n, n)
    mean = np.einsum("rm,rmad->rad", w, Xa)
    if n == 3:
        mean[..., 2] = np.arctan2(np.einsum("rm,rma->ra", w, np.sin(Xa[..., 2])),
                                  np.einsum("rm,rma->ra", w, np.cos(Xa[..., 2])))  # fmt: skip
    dev = Xa - mean[:, None]
    if n == 3:
        dev[..., 2] = se2.wrap(dev[..., 2])
    return mean, np.einsum("rm,rmap,rmaq->rapq", w, dev, dev)


def initial_particles(model: MotionModel, X0: np.ndarray, P0: np.ndarray, rngs, M: int):
    """Every run's M initial particles (R, M, D) from the prior N(x0, P0) and, with the CV
    model, the velocities' conditional covariance (R, N, 2, 2): positions drawn, each
    velocity its conditional mean x0_v + P0_vp P0_pp^-1 (p - x0_p), Sigma_0 = P0_vv -
    P0_vp P0_pp^-1 P0_pv; None for the unicycle (every component drawn). X0 (R, D), P0
    (R, D, D): the model's joint prior."""
    n, N = model.dim, len(model.agents)
    R, D = X0.shape
    eps = np.stack([g.standard_normal((M, D)) for g in rngs])
    if model.name != "cv":
        return X0[:, None] + np.einsum("rij,rmj->rmi", _root(P0), eps), None
    X = np.empty((R, M, D))
    Sigma = np.empty((R, N, 2, 2))
    for a in range(N):
        o = a * n
        Pa = P0[:, o: o + n, o: o + n]
        Ppp, Ppv = Pa[:, :2, :2], Pa[:, :2, 2:]
        G = np.swapaxes(np.linalg.solve(Ppp, Ppv), -1, -2)
        p = X0[:, None, o: o + 2] + np.einsum("rij,rmj->rmi", _root(Ppp), eps[..., o: o + 2])
        X[..., o: o + 2] = p
        X[..., o + 2: o + 4] = X0[:, None, o + 2: o + 4] + np.einsum(
            "rij,rmj->rmi", G, p - X0[:, None, o: o + 2])
        Sigma[:, a] = Pa[:, 2:, 2:] - G @ Ppv
    return X, Sigma


class ParticleFilter(Estimator):
    name = "pf"
    summary = ("particle filter on the joint state (the posterior mean; <= 3 moving agents"
               " besides the anchors)")

    consistency_caveat = (
        "a particle approximation: consistent on the pair, where one agent is sampled, but"
        " optimistic at the default particle count where two or more are (teams); on a"
        " recording the posterior mean under fitted models, optimistic where they are off"
    )

    #: sample only the non-anchors and keep each moving anchor's state in closed form, a
    #: Gaussian per particle (:mod:`coopfg.baselines.pf_anchors`); False samples every agent
    marginalize_anchors = True

    def anchors_of(self, team: TeamScenario) -> tuple[int, ...]:
        """The agents whose states are marginalized: the moving anchors, fixed on their own
        schedule (none where :attr:`marginalize_anchors` is off)."""
        if not self.marginalize_anchors:
            return ()
        static = set(team.static_agents)
        return tuple(a for a in range(team.agents) if team.anchors[a] and a not in static)

    def estimate(self, team: TeamScenario) -> Estimates:
        anchors = self.anchors_of(team)
        moving = team.agents - len(team.static_agents) - len(anchors)
        if moving > MAX_MOVING:
            raise ConfigError("estimators", f"pf runs on teams of at most {MAX_MOVING} moving "
                              f"agents besides the anchors (the joint state's particles); "
                              f"this team has {moving}", "pf")  # fmt: skip
        fc = self.filter_config
        model = motion_model(team, fc.motion)
        n, N, R, K, M = model.dim, team.agents, team.runs, team.epochs, fc.pf_particles
        D = N * n
        rngs = [np.random.default_rng(run_seed(team, r)) for r in range(R)]
        X0, P0 = model.joint_initial()
        X, Sigma = initial_particles(model, X0, P0, rngs, M)
        PA = pf_anchors.initial(X, X0, P0, anchors, n) if anchors else None
        logw = np.zeros((R, M))
        xs, Ps = np.empty((R, N, K + 1, n)), np.empty((R, N, K + 1, n, n))
        for a in range(N):
            xs[:, a, 0] = X0[:, a * n: (a + 1) * n]
            Ps[:, a, 0] = P0[:, a * n: (a + 1) * n, a * n: (a + 1) * n]
        fix_ok, rng_ok = team.usable_fix(), team.usable_ranges()
        fix_var = team.model_fix_std**2
        links = np.asarray(team.links, dtype=np.int64).reshape(-1, 2)
        compiled = self.kernel() is not None
        if compiled:
            from coopfg.estimators.kernels_pf import pf_epoch
        F, Q = team.transitions() if model.name == "cv" else (None, None)
        share = outlier_shares(team, fc.pf_outlier_share)
        sampled = np.array([a not in anchors for a in range(N)])
        anchor_ids = np.asarray(anchors, dtype=np.int64)
        resamples = 0
        for k in range(1, K + 1):
            eps = np.stack([g.standard_normal((M, D)) for g in rngs])
            u = np.array([g.random() for g in rngs])
            meas = {"fix": np.nan_to_num(team.fix[:, :, k]), "fix_ok": fix_ok[:, :, k],
                    "fix_var": fix_var, "ranges": np.nan_to_num(team.ranges[:, :, k]),
                    "rng_ok": rng_ok[:, :, k], "range_std": team.model_range_std,
                    "links": links}  # fmt: skip
            xi = np.stack([g.standard_normal((M, D)) for g in rngs])
            v = np.stack([g.random(M) for g in rngs])
            motion = self._motion(model, k, F, Q, Sigma, meas)
            Q_cv = Q[k] if model.name == "cv" else None
            before = X.copy()
            PA_before = None if PA is None else PA.copy()
            if compiled:
                mean, cov = np.empty((R, N, n)), np.empty((R, N, n, n))
                done = np.zeros(R, dtype=bool)
                ancestors = np.empty((R, M), dtype=np.int64)
                pf_epoch(X, logw, eps, u, MOTION_CV if model.name == "cv" else MOTION_UNICYCLE,
                         motion["F"], motion["odom"], motion["sd"], motion["K"], motion["Lc"],
                         motion["Sinv"], motion["G"], n, meas["fix"], meas["fix_ok"], fix_var,
                         meas["ranges"], meas["rng_ok"], meas["range_std"], links,
                         share, OUTLIER_SCALE, RESAMPLE_BELOW, sampled, anchor_ids,
                         np.zeros((1, 1, 1, 1)) if PA is None else PA,
                         np.zeros((n, n)) if Q_cv is None else np.ascontiguousarray(Q_cv),
                         mean, cov, done, ancestors)  # fmt: skip
            else:
                X, PA, logw, mean, cov, done, ancestors = numpy_epoch(
                    X, logw, eps, u, model, k, motion, meas, share, anchors, PA, Q_cv)
            X, PA = move(X, before, eps, ancestors, np.flatnonzero(done), model, k, motion,
                         meas, share, xi, v, anchors, PA, PA_before, Q_cv)  # fmt: skip
            if model.name == "cv":  # each sampled particle's velocity is N(v-hat, Sigma)
                Sigma = motion["Sigma"]
                cov[:, sampled, 2:, 2:] += Sigma[:, sampled]
            resamples += int(done.sum())
            xs[:, :, k], Ps[:, :, k] = mean, cov
        skipped = {**team.skipped_counts(), "pf_resamples": resamples}
        return Estimates(self.name, xs, Ps, skipped, motion=model.name,
                         sent=raw_measurement_numbers(team, model.name))  # fmt: skip

    @staticmethod
    def _motion(model: MotionModel, k: int, F, Q, Sigma, meas) -> dict:
        """Step k's motion arrays, as both engines take them."""
        R, N = model.sc.runs, model.sc.agents
        if model.name == "cv":
            return {"F": np.ascontiguousarray(F[k]), "odom": np.zeros((R, N, 3)),
                    "sd": np.zeros((N, 3)),
                    **cv_step(F[k], Q[k], Sigma, meas["fix_var"], meas["fix_ok"])}  # fmt: skip
        odom = np.stack([model.sc.odom[:, a, k] for a in range(N)], axis=1)
        sd = np.stack([np.sqrt(np.diag(model.noise(k, a))) for a in range(N)])
        none = np.zeros((R, N, 2, 2))
        return {"F": np.eye(4), "odom": np.ascontiguousarray(odom), "sd": sd,
                **{q: none for q in ("K", "Lc", "Sinv", "G")}}  # fmt: skip

    def kernel(self) -> str | None:
        """The compiled epoch, for this class only (a subclass runs the numpy path it may
        change)."""
        return PF_KERNEL if type(self) is ParticleFilter and use_kernel(
            self.filter_config.engine) else None  # fmt: skip
