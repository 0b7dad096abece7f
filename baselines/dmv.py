"""``dmv``: Zhu & Kia's cooperative localization under limited connectivity: every agent
keeps only its own state; a range is fused by covariance intersection on the measurement's
information, except where the two agents' cross-covariance is known, where it is the exact
joint EKF update.

J. Zhu, S. S. Kia, "Cooperative localization under limited connectivity", IEEE T-RO 35(6),
2019 (arXiv 1904.13074).

Agent i, prior (x_i, P_i), fuses the range r = ||p_i - p_j|| + v (variance R) with j's
prior (p_j, P_j), linearised at the predictions (H_i = [u', 0], u from p_j to p_i). The
unknown correlation is bounded by CI of the prior and the measurement's information
with j's uncertainty in it, N_j = H_j P_j H_j' + R:

    P_i+ = (w P_i^-1 + (1 - w) H_i' N_j^-1 H_i)^-1
    K    = (P_i / w) H_i' S^-1,   S = H_i P_i H_i' / w + N_j / (1 - w)
    x_i+ = x_i + K (r - ||p_i - p_j||)

with w minimising log det P_i+. For one scalar range this has a closed form
(:func:`dmv_weight`): with g = H_i P_i H_i' / N_j and n the state's size,
w = (n - 1) g / (n (g - 1)) where g > n, else w = 1, no update: the range is fused only
where the receiver is n times less certain along the line of sight than the partner and
the range noise together (derived: det P_i+^-1 = w^(n-1) (g + w (1 - g)) det P_i^-1 / ...;
tested against a brute-force search).

The exact case: where the two agents' cross-covariance is known, the range is one EKF
update of [x_i; x_j] with it (:func:`coopfg.estimators.ranging.joint_range_update`), into
both. It is known (i) where one of the two has fused no range yet and nobody has fused its
estimate (its error is its own data's alone: independent of everyone's, zero), and (ii)
between two agents whose last range, at both, was such an exact update with each other:
since then each carried the cross-covariance by its own propagations and fixes,
Sigma_ij = M_i Sigma_ij+ M_j' (M the product of F and (I - K H) since the update; j sends
its M, 16 numbers). Any CI update of
either, or an exact one with a third agent, ends it. On a lossless mutual team of two,
every range is exact: ``dmv`` is the joint EKF whose updates move only the agents that take
part, and without fixes the central EKF (tested).

Choices where the sources are silent or differ (a helper's reading of the abstract and of
a peer's code; the paper's text was not available here):

- R is scaled by 1 / (1 - w) with the partner's uncertainty (the formula above, as the
  issue and the peer's code have it); reading the abstract's "upper bound on the joint
  covariance" literally would leave R unscaled (``dci``'s update at a fixed weight).
- Every end that receives the partner's broadcast and fuses ranges in that epoch makes
  its CI update with the partner's prior, as the range rules do; the exact update needs
  the exchange (both broadcasts), and one end at least that fuses ranges then.
- The exact case (i) above (an agent's first range) is ours: the peer's code knows only
  (ii).
- Gate: the NIS of a CI update against the two predictions taken independent, of an exact
  one against the joint prediction.

Messages: a CI update needs the partner's position and its covariance (5 numbers, one
broadcast an epoch for every partner that needs it, as the range rules count theirs); an
exact one x and P both ways (4 + 10 each), and at a re-encounter each end's M (16).
``ranges_rejected`` counts a CI rejection at each end that made it, an exact one once.
"""

from __future__ import annotations

import numpy as np

from coopfg.estimators.base import Estimates, Estimator
from coopfg.estimators.engine import DMV_KERNEL, compiled_dmv, use_kernel
from coopfg.estimators.fusion import joseph, kf_update
from coopfg.estimators.gate import rejected_entry
from coopfg.estimators.inputs import TeamInputs
from coopfg.estimators.messages import symmetric
from coopfg.estimators.ranging import joint_range_update, range_and_direction
from coopfg.simulation.team import TeamScenario

#: no partner with a known cross-covariance
NONE = -1


def dmv_weight(g: np.ndarray, n: int) -> np.ndarray:
    """The w in (0, 1] minimising log det P_i+ for one scalar range (module docstring):
    (n - 1) g / (n (g - 1)) where g > n, else 1."""
    with np.errstate(divide="ignore", invalid="ignore"):
        w = (n - 1) * g / (n * (g - 1.0))
    return np.where(g > n, w, 1.0)


def dmv_update(x, P, p1, P1, r, var_r):
    """The CI update of the module docstring, batched: x (B, n), P (B, n, n), the partner's
    p1 (B, 2), P1 (B, 2, 2), r, var_r (B,). Returns (x, P, NIS, w); w = 1 leaves x, P."""
    n = x.shape[-1]
    d, u = range_and_direction(p1, x[:, :2])
    H = np.zeros((x.shape[0], 1, n))
    H[:, 0, :2] = u
    a = np.einsum("bi,bij,bj->b", u, P[:, :2, :2], u)
    N = np.einsum("bi,bij,bj->b", u, P1, u) + var_r
    nu = r - d
    w = dmv_weight(a / N, n)
    upd = w < 1.0
    x, P = x.copy(), P.copy()
    if upd.any():
        wu = w[upd][:, None, None]
        Pa = P[upd] / wu
        noise = (N[upd] / (1.0 - w[upd]))[:, None, None]
        PHt = Pa @ np.swapaxes(H[upd], -1, -2)
        S = (H[upd] @ PHt)[:, 0, 0] + noise[:, 0, 0]
        K = PHt / S[:, None, None]
        x[upd] = x[upd] + K[:, :, 0] * nu[upd, None]
        P[upd] = joseph(Pa, K, H[upd], noise)
    return x, P, nu**2 / (a + N), w


class DMV(Estimator):
    name = "dmv"
    summary = ("Zhu & Kia: CI on the range's information, the exact joint EKF where the "
               "cross-covariance is known")  # fmt: skip
    consistency_caveat = None  # a CI bound, and exact joint updates: consistent

    def kernel(self) -> str | None:
        """The compiled form (:mod:`coopfg.estimators.kernels_team`, tested equal), for this
        class only: a subclass runs the numpy path it may change."""
        return DMV_KERNEL if type(self) is DMV and use_kernel(self.filter_config.engine) else None

    def estimate(self, team: TeamScenario) -> Estimates:
        """Every agent's estimates (module docstring)."""
        if self.kernel() is None:
            return self.estimate_numpy(team)
        inputs = TeamInputs.of(team, self.filter_config)
        n = inputs.model.dim
        xs, Ps, nis_sum, nis_count, rejected, sent = compiled_dmv(
            team, inputs.model, self.filter_config, 2 + symmetric(2), n + symmetric(n))
        skipped = {**team.skipped_counts(), **rejected_entry(inputs.gate, int(rejected.sum()))}
        return Estimates(self.name, xs, Ps, skipped, nis_sum, nis_count,
                         motion=inputs.model.name, sent=sent)  # fmt: skip

    def estimate_numpy(self, team: TeamScenario) -> Estimates:
        """The readable numpy path (module docstring)."""
        fc = self.filter_config
        inputs = TeamInputs.of(team, fc)
        model, gate, H_fix = inputs.model, inputs.gate, inputs.H_fix
        fix_ok, range_ok, R_fix, var_r = inputs.fix_ok, inputs.range_ok, inputs.R_fix, inputs.var_r
        n, N, R, K = model.dim, team.agents, team.runs, team.epochs
        eye = np.eye(n)
        x, P = np.empty((R, N, n)), np.empty((R, N, n, n))
        for a in range(N):
            x[:, a], P[:, a] = model.initial(a)
        pristine = np.ones((R, N), bool)  # fused no range, fused by nobody
        partner = np.full((R, N), NONE)
        C0 = np.zeros((R, N, n, n))  # cross-covariance with the partner at the update
        M = np.tile(eye, (R, N, 1, 1))  # own map since that update
        xs, Ps = np.empty((R, N, K + 1, n)), np.empty((R, N, K + 1, n, n))
        nis_sum = np.zeros((R, N, K + 1))
        nis_count = np.zeros((R, N, K + 1), dtype=np.int64)
        sent = np.zeros((R, N))
        rejected = 0
        xs[:, :, 0], Ps[:, :, 0] = x, P
        small, full = 2 + symmetric(2), n + symmetric(n)
        for k in range(1, K + 1):
            for a in range(N):
                x[:, a], F, Q = model.transition(x[:, a], k, a)
                P[:, a] = F @ P[:, a] @ np.swapaxes(F, -1, -2) + Q
                M[:, a] = F @ M[:, a]
                f = fix_ok[:, a, k]
                if f.any():
                    x[f, a], P_new, G = kf_update(x[f, a], P[f, a], team.fix[f, a, k],
                                                  R_fix[f, a], H_fix)  # fmt: skip
                    P[f, a] = P_new
                    M[f, a] = (eye - G @ H_fix) @ M[f, a]
            broadcast = np.zeros((R, N), bool)  # whose prior a CI update needs this epoch
            for e, (s, t) in enumerate(team.links):
                s, t = int(s), int(t)
                ok, vr, r = range_ok[:, e, k], var_r[:, e], team.ranges[:, e, k]
                free = {a: inputs.free(a, k, fc.fuse_range_with_fix) for a in (s, t)}
                heard = {s: team.delivered[:, s, t, k], t: team.delivered[:, t, s, k]}
                exact = np.zeros(R, bool)
                if team.mutual[e]:
                    again = (partner[:, s] == t) & (partner[:, t] == s)
                    known = again | pristine[:, s] | pristine[:, t]
                    exact = ok & heard[s] & heard[t] & (free[s] | free[t]) & known
                    again &= exact
                    for a in (s, t):
                        sent[:, a] += full * exact + n * n * again
                prior = (x.copy(), P.copy())  # each CI end fuses the other's prior
                ends = ((s, t), (t, s)) if team.mutual[e] else ((s, t),)
                for a, b in ends:
                    broadcast[:, b] |= ok & ~exact
                    g = ok & heard[a] & free[a] & ~exact
                    if g.any():
                        done, refused = self._ci(x, P, prior, a, b, g, r, vr, gate, nis_sum,
                                                 nis_count, k)  # fmt: skip
                        rejected += refused
                        pristine[done, a] = pristine[done, b] = False
                        partner[done, a] = NONE
                if exact.any():
                    done = self._exact(x, P, C0, M, s, t, exact, again[exact], r, vr, gate,
                                       nis_sum, nis_count, k)  # fmt: skip
                    rejected += int(exact.sum()) - done.size
                    pristine[done, s] = pristine[done, t] = False
                    partner[done, s], partner[done, t] = t, s
            sent += small * broadcast
            xs[:, :, k], Ps[:, :, k] = x, P
        skipped = {**team.skipped_counts(), **rejected_entry(gate, rejected)}
        return Estimates(self.name, xs, Ps, skipped, nis_sum, nis_count, motion=model.name,
                         sent=sent)  # fmt: skip

    @staticmethod
    def _ci(x, P, prior, a, b, g, r, vr, gate, nis_sum, nis_count, k):
        """a's CI update with b's prior, runs ``g``, in place: the runs it fused (the weight
        below 1: a weight of 1 fuses nothing, and is no fusion in the NIS, the gate's count
        or the bookkeeping) and the number the gate rejected."""
        px, pP = prior
        xa, Pa, nis, w = dmv_update(px[g, a], pP[g, a], px[g, b, :2], pP[g, b, :2, :2], r[g],
                                    vr[g])  # fmt: skip
        passed = nis <= gate
        fused = passed & (w < 1.0)
        idx = np.flatnonzero(g)[fused]
        x[idx, a], P[idx, a] = xa[fused], Pa[fused]
        nis_sum[idx, a, k] += nis[fused]
        nis_count[idx, a, k] += 1
        return idx, int((~passed).sum())

    @staticmethod
    def _exact(x, P, C0, M, s, t, g, known, r, vr, gate, nis_sum, nis_count, k) -> np.ndarray:
        """The joint EKF update of s and t, runs ``g``, with their known cross-covariance
        (M_s C0_s M_t' where ``known``, after an exact update with each other; else zero,
        one of them pristine), in place; the runs it updated."""
        n = x.shape[-1]
        C = np.where(known[:, None, None],
                     M[g, s] @ C0[g, s] @ np.swapaxes(M[g, t], -1, -2), 0.0)  # fmt: skip
        X, Pj, nu, S = joint_range_update(x[g, s], x[g, t], P[g, s], P[g, t], C, r[g], vr[g])
        passed = nu**2 / S <= gate
        idx = np.flatnonzero(g)[passed]
        X, Pj, nis = X[passed], Pj[passed], (nu**2 / S)[passed]
        x[idx, s], x[idx, t] = X[:, :n], X[:, n:]
        P[idx, s], P[idx, t] = Pj[:, :n, :n], Pj[:, n:, n:]
        C0[idx, s], C0[idx, t] = Pj[:, :n, n:], Pj[:, n:, :n]
        M[idx, s] = M[idx, t] = np.eye(n)
        for a in (s, t):
            nis_sum[idx, a, k] += nis
            nis_count[idx, a, k] += 1
        return idx
