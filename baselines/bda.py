"""``bda``: Luft, Schubert, Roumeliotis & Burgard's recursive decentralized localization with
approximate cross-covariances (also called LS-BDA or the interlaced KF).

L. Luft, T. Schubert, S. I. Roumeliotis, W. Burgard, "Recursive decentralized localization
for multi-robot systems with asynchronous pairwise communication", IJRR 37(10), 2018.

Each agent i holds its estimate x_i, its covariance S_i = Sigma_ii and, per other agent k,
a factor sigma_ik of their cross-covariance, Sigma_ik = sigma_ik sigma_ki' (i holds
sigma_ik, k holds sigma_ki). Per epoch, in this order:

1. propagation: x_i <- f(x_i), S_i <- F_i S_i F_i' + Q_i, sigma_ik <- F_i sigma_ik for every k
   (F sigma_ik sigma_ki' F_k' is the propagated cross-covariance: exact);
2. a private update (own fix, gain K): the Kalman update of x_i, S_i (Joseph form) and
   sigma_ik <- (I - K H) sigma_ik for every k (exact);
3. a range on link (s, t), r = ||p_s - p_t|| + v, linearised at the current estimates,
   H = [u' at s, -u' at t]: the two ends exchange x, S and the factor each keeps for the
   other, build the pair's joint covariance with Sigma_st = sigma_st sigma_ts', and run one
   EKF update of [x_s; x_t] (Joseph form). Then each end scales its factors of every third
   agent k, sigma_ik <- S_i+ (S_i-)^-1 sigma_ik (the one approximation: the exact update is
   Sigma_ik+ = Sigma_ik - K_i (H_i Sigma_ik + H_j Sigma_jk), the map gives
   Sigma_ik - K_i (H_i Sigma_ik + H_j Sigma_ji Sigma_ii^-1 Sigma_ik), equal where
   H_j (Sigma_jk - Sigma_ji Sigma_ii^-1 Sigma_ik) = 0), and the pair stores
   sigma_st <- Sigma_st+, sigma_ts <- I.

Every update moves only the agents that take part: a fix moves the agent fixed, not the
partners correlated with it (a Schmidt, "consider", update of the others), so with fixes
``bda`` is not the central EKF even for two agents, but its covariance is still its own
error's. With two agents nothing is approximated: ``bda`` of a team of two is the joint EKF
whose updates move only the agents that take part (tested to 1e-9, with fixes, one-way
links and lost broadcasts), and without fixes on a lossless mutual team of two the central
EKF itself (tested). With three or more it is not guaranteed consistent (measured mildly
optimistic on mutual all-to-all teams of four: ANEES 2.3).

Choices where the paper is silent, for the team model of :mod:`coopfg.simulation.team`:

- **When a range is a joint update.** On a mutual link the range enters once, into both
  ends, when the exchange succeeds (both broadcasts of the epoch delivered) and one end at
  least fuses ranges in that epoch (no fix of its own, or ``fuse_range_with_fix``): without
  loss the ranges fused are those of ``decentralized_measurements``, each once (the range
  rules fuse a mutual range once at each end). Ranges are taken in link order, after the fixes,
  as ``central-ekf`` takes them.
- **One-way links.** On a one-way link only its source fuses the range: it updates alone
  with the target's message, taking its own blocks of the joint update (a Schmidt,
  "consider", update: the target's estimate is used, not changed), its
  third-agent factors scaled as above, and its factor for the target solved from
  Sigma_st+ = sigma_st sigma_ts', sigma_st <- Sigma_st+ (sigma_ts')^-1. A link starts with
  its source holding the zero factor and its target the identity, sigma_st = 0,
  sigma_ts = I, and propagation and private updates keep sigma_ts invertible, so this is
  exact: on the paper's pair A2's updates with A1's broadcast are the exact Schmidt
  updates (tested). (The pseudo-inverse stands in for the inverse, for safety.)
- **Lost broadcasts.** A mutual range needs the exchange: where either broadcast of the
  epoch was lost, neither end fuses it (the paper's pairwise communication either happens
  or does not). An end updating alone there would need its partner's factor to be
  invertible, which after a joint update (sigma_ts <- I, sigma_st <- Sigma_st+, of low
  rank) it is not: the update could no longer be represented exactly.
- **Gate.** The NIS of a range is taken against the joint prediction with the approximated
  cross-covariance (:mod:`coopfg.estimators.gate`), and counted at each end it updates.

Messages, as a request and a reply (the peers' protocol): for a range on link (s, t) the
target t sends the source x_t, S_t, its factor sigma_ts and the factor's log-scale
(n + n (n + 1) / 2 + n^2 + 1: 31 numbers with the constant-velocity state); the source
computes and, on a mutual link, replies with t's updated x_t and S_t (n + n (n + 1) / 2:
14). Counted where they are sent: the request for every usable range that an end fusing
it could use (a one-way link's source without a fix of its own, a mutual link's either
end), the reply where the request arrived and the exchange goes on (a lost message was
sent all the same). The exchange rule reads both deliveries, as if each end learnt whether
its partner's message arrived (an acknowledgement, not counted).
"""

from __future__ import annotations

import numpy as np

from coopfg.estimators.base import Estimates, Estimator
from coopfg.estimators.engine import BDA_KERNEL, compiled_bda, use_kernel
from coopfg.estimators.fusion import kf_update
from coopfg.estimators.gate import rejected_entry, without_rejected
from coopfg.estimators.inputs import TeamInputs
from coopfg.estimators.messages import symmetric
from coopfg.estimators.ranging import joint_range_update
from coopfg.simulation.team import TeamScenario


def _normalise(sig: np.ndarray, lam: np.ndarray) -> None:
    """Factors ``sig`` (..., n, n) kept as exp(lam) sig with sig's largest entry 1, in place:
    a one-way target's factor is multiplied by (I - K H) at every fix and never reset, so
    it would underflow (to 0 by epoch ~1300 on the paper's pair, a helper's review found);
    its scale travels as one number, lam. Zero factors stay zero."""
    c = np.abs(sig).max(axis=(-2, -1))
    ok = c > 0
    sig[ok] /= c[ok][..., None, None]
    lam[ok] += np.log(c[ok])


class BDA(Estimator):
    name = "bda"
    summary = ("Luft et al.'s decentralized EKF with approximate cross-covariance factors "
               "(exact for two agents)")  # fmt: skip
    consistency_caveat = (
        "an EKF whose third-agent cross-covariances are approximated: exact for two agents "
        "up to the EKF's linearization, increasingly optimistic in larger, denser teams"
    )

    def request_size(self, n: int) -> int:
        """Numbers the target sends the source for a range: x, S, its factor and the
        factor's log-scale (:func:`_normalise`)."""
        return n + symmetric(n) + n * n + 1

    def reply_size(self, n: int) -> int:
        """Numbers the source returns on a mutual link: the target's updated x and S."""
        return n + symmetric(n)

    def kernel(self) -> str | None:
        """The compiled form (:mod:`coopfg.estimators.kernels_team`, tested equal), for this
        class only: a subclass runs the numpy path it may change."""
        return BDA_KERNEL if type(self) is BDA and use_kernel(self.filter_config.engine) else None

    def estimate(self, team: TeamScenario) -> Estimates:
        """Every agent's estimates (module docstring)."""
        inputs = TeamInputs.of(team, self.filter_config)
        if self.kernel() is not None:
            xs, Ps, nis_sum, nis_count, rejected = compiled_bda(team, inputs.model,
                                                                self.filter_config)  # fmt: skip
            rejected = int(rejected.sum())
        else:
            xs, Ps, nis_sum, nis_count, rejected = self.estimate_numpy(team, inputs)
        skipped = {**team.skipped_counts(), **rejected_entry(inputs.gate, rejected)}
        return Estimates(self.name, xs, Ps, skipped, nis_sum, nis_count,
                         motion=inputs.model.name, sent=self.sent(team, inputs))  # fmt: skip

    def sent(self, team: TeamScenario, inputs: TeamInputs) -> np.ndarray:
        """The numbers each agent's messages carried over a run (R, N): a request for every
        usable range an end fusing it could use, a reply where the request arrived on a
        mutual link (module docstring); what is sent does not depend on the estimates."""
        n, fc = inputs.model.dim, self.filter_config
        sent = np.zeros((team.runs, team.agents))
        for k in range(1, team.epochs + 1):
            for e, (s, t) in enumerate(team.links):
                s, t = int(s), int(t)
                free_s = inputs.free(s, k, fc.fuse_range_with_fix)
                ok = inputs.range_ok[:, e, k]
                if team.mutual[e]:
                    asked = ok & (free_s | inputs.free(t, k, fc.fuse_range_with_fix))
                    sent[:, s] += self.reply_size(n) * (asked & team.delivered[:, s, t, k])
                else:
                    asked = ok & free_s
                sent[:, t] += self.request_size(n) * asked
        return sent

    def estimate_numpy(self, team: TeamScenario, inputs: TeamInputs):
        """The readable numpy path: (x, P, NIS sums, NIS counts, ranges rejected)."""
        fc = self.filter_config
        model, gate, H_fix = inputs.model, inputs.gate, inputs.H_fix
        fix_ok, range_ok, R_fix, var_r = inputs.fix_ok, inputs.range_ok, inputs.R_fix, inputs.var_r
        n, N, R, K = model.dim, team.agents, team.runs, team.epochs
        eye = np.eye(n)
        x = np.empty((R, N, n))
        S = np.empty((R, N, n, n))
        for a in range(N):
            x[:, a], S[:, a] = model.initial(a)
        sig = np.zeros((R, N, N, n, n))  # sig[:, i, k]: the factor sigma_ik that i holds,
        lam = np.zeros((R, N, N))  # ... as exp(lam) sig, sig of largest entry 1 (see below)
        for s, t in team.links:
            sig[:, int(t), int(s)] = eye  # the target's factor; the source's is zero
        xs = np.empty((R, N, K + 1, n))
        Ps = np.empty((R, N, K + 1, n, n))
        nis_sum = np.zeros((R, N, K + 1))
        nis_count = np.zeros((R, N, K + 1), dtype=np.int64)
        rejected = 0
        xs[:, :, 0], Ps[:, :, 0] = x, S
        for k in range(1, K + 1):
            for a in range(N):
                x[:, a], F, Q = model.transition(x[:, a], k, a)
                S[:, a] = F @ S[:, a] @ np.swapaxes(F, -1, -2) + Q
                sig[:, a] = (F[:, None] if F.ndim == 3 else F) @ sig[:, a]
                _normalise(sig[:, a], lam[:, a])
                f = fix_ok[:, a, k]
                if f.any():
                    x[f, a], S_new, G = kf_update(x[f, a], S[f, a], team.fix[f, a, k],
                                                  R_fix[f, a], H_fix)  # fmt: skip
                    S[f, a] = S_new
                    sig[f, a] = (eye - G @ H_fix)[:, None] @ sig[f, a]
                    sig_a, lam_a = sig[:, a], lam[:, a]  # views
                    fixed_sig, fixed_lam = sig_a[f], lam_a[f]
                    _normalise(fixed_sig, fixed_lam)
                    sig_a[f], lam_a[f] = fixed_sig, fixed_lam
            for e, (s, t) in enumerate(team.links):
                s, t = int(s), int(t)
                free_s = inputs.free(s, k, fc.fuse_range_with_fix)
                free_t = inputs.free(t, k, fc.fuse_range_with_fix)
                to_s, to_t = team.delivered[:, s, t, k], team.delivered[:, t, s, k]
                ok = range_ok[:, e, k]
                if team.mutual[e]:  # the exchange, into both ends
                    g, both = ok & (free_s | free_t) & to_s & to_t, True
                else:  # the source alone, with the target's message
                    g, both = ok & free_s & to_s, False
                if g.any():
                    rejected += self._update(x, S, sig, lam, s, t, g, both, team.ranges[:, e, k],
                                             var_r[:, e], gate, nis_sum, nis_count, k)
            xs[:, :, k], Ps[:, :, k] = x, S
        return xs, Ps, nis_sum, nis_count, rejected

    @staticmethod
    def _update(x, S, sig, lam, i, j, g, both, r, var_r, gate, nis_sum, nis_count, k) -> int:
        """The range of runs ``g`` into i (and j where ``both``) in place; returns the
        number the gate rejected."""
        n = x.shape[-1]
        C = np.exp(lam[g, i, j] + lam[g, j, i])[:, None, None] * \
            (sig[g, i, j] @ np.swapaxes(sig[g, j, i], -1, -2))  # fmt: skip
        X, P, innov, var = joint_range_update(x[g, i], x[g, j], S[g, i], S[g, j], C, r[g], var_r[g])
        passed = innov**2 / var <= gate
        rejected = int((~passed).sum())
        if rejected:
            g = without_rejected(g, passed)
            if not g.any():
                return rejected
            X, P, innov, var = X[passed], P[passed], innov[passed], var[passed]
        ends = ((i, slice(0, n)), (j, slice(n, 2 * n))) if both else ((i, slice(0, n)),)
        for a, _ in ends:
            nis_sum[g, a, k] += innov**2 / var
            nis_count[g, a, k] += 1
        third = [m for m in range(x.shape[1]) if m not in (i, j)]
        for a, blk in ends:
            scale = P[:, blk, blk] @ np.linalg.inv(S[g, a])  # S_a+ (S_a-)^-1
            if third:
                rows = np.ix_(np.flatnonzero(g), [a], third)
                scaled, scale_lam = (scale[:, None] @ sig[g, a][:, third])[:, None], lam[rows]
                _normalise(scaled, scale_lam)
                sig[rows], lam[rows] = scaled, scale_lam
            x[g, a], S[g, a] = X[:, blk], P[:, blk, blk]
        cross = P[:, :n, n:]  # Sigma_ij+
        if both:
            sig[g, i, j], sig[g, j, i] = cross, np.eye(n)
            lam[g, i, j] = lam[g, j, i] = 0.0
        else:  # exp(lam_ij) sig_ij = Sigma_ij+ (exp(lam_ji) sig_ji')^-1
            sig[g, i, j] = cross @ np.linalg.pinv(np.swapaxes(sig[g, j, i], -1, -2))
            lam[g, i, j] = -lam[g, j, i]
        new, new_lam = sig[g, i, j], lam[g, i, j]
        _normalise(new, new_lam)
        sig[g, i, j], lam[g, i, j] = new, new_lam
        return rejected
