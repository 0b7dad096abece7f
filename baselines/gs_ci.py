"""``gs-ci``: Chang, Chen & Mehta's cooperative localization with covariance intersection:
every agent estimates the whole team and fuses its neighbours' team estimates by CI.

T.-K. Chang, K. Chen, A. Mehta, "Resilient and consistent multirobot cooperative
localization with covariance intersection", IEEE T-RO 38(1), 2022 (arXiv 2108.08789).

Agent i holds an estimate of every agent's state, X^i = [x^i_0; ...; x^i_{N-1}] (N n
numbers) with its covariance P^i (N n x N n, every cross-covariance of its own estimate).
Per epoch, in this order:

1. propagation of every block: X^i <- f(X^i), P^i <- F P^i F' + Q (F, Q block-diagonal);
2. its own fix z = p_i + w: the EKF update of X^i (H selects i's position), which moves
   its estimates of the others through P^i;
3. each range it fuses, r = ||p_i - p_j|| + v: the EKF update of X^i, linearised at its
   own estimates of p_i and p_j (H = [.., u' at i, .., -u' at j, ..]); no message;
4. communication: the team estimates (X^l, P^l) its neighbours broadcast after their own
   step 3 (an agent broadcasts in an epoch with a range on one of its links that an end
   fuses), fused by CI with fixed weights,

       P^i <- (w_i (P^i)^-1 + sum_l w_l (P^l)^-1)^-1,
       X^i <- P^i (w_i (P^i)^-1 X^i + sum_l w_l (P^l)^-1 X^l),

   w_i = 0.8 and the 0.2 left shared equally by the neighbours heard (the authors' code
   fuses with a fixed 0.8 for itself; :attr:`GSCI.own_weight`).

Its estimate of agent i is i's own block. CI makes the communication consistent whatever
the correlation between the team estimates; the updates within one are exact EKF updates
(up to linearization).

Choices for the team model (:mod:`coopfg.simulation.team`) where the paper is silent:

- **Ranges and messages.** A range needs no message here, but the team model says a lost
  broadcast loses the ranges an agent shares with that partner in that epoch (the same
  measurements every decentralized estimator gets): agent i fuses the ranges of the
  links it fuses (:meth:`~coopfg.simulation.team.TeamScenario.partners`) where the
  partner's broadcast arrived and i has no fix of its own (unless ``fuse_range_with_fix``).
- **Neighbours and when they talk.** The other end of every link (both ends of a one-way
  one), each broadcast heard where it arrived. An agent broadcasts in an epoch where one of
  its links has a usable range that an end fuses (no fix of its own there, unless
  ``fuse_range_with_fix``): the epoch has something new to share (the paper's communication
  schedule is its own choice). So an epoch without measurements changes nothing, a
  recording's event epochs give what a regular grid with blank epochs gives, and without
  loss the decentralized measurement set gives what all the data give (tested as for every
  estimator).
- **The others' motion.** With the constant-velocity model it needs no input: every block
  propagates exactly. With the unicycle model the others' odometry drives their blocks, as
  if every agent broadcast its odometry (3 numbers an epoch, counted): the authors' code
  instead moves the others without input and inflates their noise by a bound the paper
  leaves open; exact propagation keeps the comparison about the fusion. Every moving agent
  is counted 3 numbers an epoch for it (a static agent has no odometry).
- The updates within a team estimate use P - K S K' (a rank-one or rank-two downdate of
  the N n x N n covariance) rather than the Joseph form, to stay O((N n)^2) an update.

Messages: its team estimate in each epoch it broadcasts, N n + N n (N n + 1) / 2 numbers
(152 for four agents with the constant-velocity state, 2,144 for sixteen), and its
odometry every epoch with the unicycle model.
"""

from __future__ import annotations

import numpy as np

from coopfg.estimators.base import Estimates, Estimator
from coopfg.estimators.engine import GSCI_KERNEL, compiled_gsci, use_kernel
from coopfg.estimators.fusion import inv_small, symmetrize
from coopfg.estimators.gate import rejected_entry
from coopfg.estimators.inputs import TeamInputs
from coopfg.estimators.messages import symmetric
from coopfg.estimators.ranging import link_range_jacobian
from coopfg.simulation.team import TeamScenario


def _propagate(X, P, model, k, n, N):
    """Every agent's team estimate one step on, in place: each block a through a's motion
    (the model's transition of that block), P <- F P F' + Q blockwise."""
    R = X.shape[0]
    F = np.empty((R, N, n, n))
    Q = np.empty((R, N, n, n))
    for i in range(N):  # agent i's estimate ...
        for a in range(N):  # ... of agent a
            s = slice(a * n, (a + 1) * n)
            X[:, i, s], F[:, a], Q[:, a] = model.transition(X[:, i, s], k, a)
        blocks = np.einsum("raij,rajbk,rblk->raibl", F, P[:, i].reshape(R, N, n, N, n), F,
                           optimize=True)  # fmt: skip
        P[:, i] = blocks.reshape(R, N * n, N * n)
        for a in range(N):
            s = slice(a * n, (a + 1) * n)
            P[:, i, s, s] += Q[:, a]


def ci_fuse(x: np.ndarray, Y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Covariance intersection of L estimates with fixed weights, batched: x (B, L, D), their
    information matrices Y = P^-1 (B, L, D, D), weights w (B, L) summing to 1 (a zero weight
    leaves an estimate out):

        P = (sum_l w_l Y_l)^-1,   x = P sum_l w_l Y_l x_l

    (Julier & Uhlmann, ACC 1997): consistent whatever the inputs' cross-covariances."""
    info = np.einsum("bl,blij->bij", w, Y)
    P = symmetrize(np.linalg.inv(info))
    return np.einsum("bij,bj->bi", P, np.einsum("bl,blij,blj->bi", w, Y, x)), P


class GSCI(Estimator):
    name = "gs-ci"
    summary = "Chang et al.: each agent's EKF of the whole team, neighbours' team estimates by CI"
    consistency_caveat = (
        "an EKF on each agent's whole-team estimate: it linearizes every range at its own, "
        "often poor, estimate of the partner"
    )
    #: the weight of an agent's own team estimate in the CI of its neighbours'
    own_weight = 0.8

    def kernel(self) -> str | None:
        """The compiled form (:mod:`coopfg.estimators.kernels_team`, tested equal), for this
        class only: a subclass runs the numpy path it may change."""
        own = type(self) is GSCI and use_kernel(self.filter_config.engine)
        return GSCI_KERNEL if own else None

    def estimate(self, team: TeamScenario) -> Estimates:
        """Every agent's estimate of itself (module docstring)."""
        inputs = TeamInputs.of(team, self.filter_config)
        active = self.talks(team, inputs)
        if self.kernel() is not None:
            xs, Ps, nis_sum, nis_count, rejected = compiled_gsci(
                team, inputs.model, self.filter_config, self.neighbours(team), active,
                self.own_weight)  # fmt: skip
            rejected = int(rejected.sum())
        else:
            xs, Ps, nis_sum, nis_count, rejected = self.estimate_numpy(team, inputs, active)
        skipped = {**team.skipped_counts(), **rejected_entry(inputs.gate, rejected)}
        sent = self.sent(team, inputs, active)
        return Estimates(self.name, xs, Ps, skipped, nis_sum, nis_count,
                         motion=inputs.model.name, sent=sent)  # fmt: skip

    @staticmethod
    def neighbours(team: TeamScenario) -> list[list[int]]:
        """Each agent's neighbours, ascending: the other end of every link it is on."""
        return [sorted({int(b) for e in team.links for a2, b in (e, e[::-1]) if a2 == a})
                for a in range(team.agents)]  # fmt: skip

    def talks(self, team: TeamScenario, inputs: TeamInputs) -> np.ndarray:
        """(R, N, K+1) who broadcasts when: a usable range that an end fuses, on one of
        its links (module docstring)."""
        fix_ok, range_ok = inputs.fix_ok, inputs.range_ok
        free = np.ones_like(fix_ok) if self.filter_config.fuse_range_with_fix else ~fix_ok
        active = np.zeros(fix_ok.shape, dtype=bool)
        for e, (s_, t_) in enumerate(team.links):
            fusable = range_ok[:, e] & (free[:, s_] | (bool(team.mutual[e]) & free[:, t_]))
            active[:, int(s_)] |= fusable
            active[:, int(t_)] |= fusable
        return active

    def sent(self, team: TeamScenario, inputs: TeamInputs, active: np.ndarray) -> np.ndarray:
        """The numbers each agent sent over a run (R, N): its team estimate in each epoch it
        broadcasts, and its odometry every epoch with the unicycle model."""
        n, N = inputs.model.dim, team.agents
        odometry = np.zeros(N)  # numbers an epoch: each moving agent's odometry (unicycle)
        if inputs.model.name == "unicycle":
            odometry[[a for a in range(N) if a not in team.static_agents]] = 3.0
        D = N * n
        return (D + symmetric(D)) * active[:, :, 1:].sum(axis=-1) + odometry * team.epochs

    def estimate_numpy(self, team: TeamScenario, inputs: TeamInputs, active: np.ndarray):
        """The readable numpy path: (x, P, NIS sums, NIS counts, ranges rejected)."""
        fc = self.filter_config
        model, gate, fix_ok, range_ok = inputs.model, inputs.gate, inputs.fix_ok, inputs.range_ok
        n, N, R, K = model.dim, team.agents, team.runs, team.epochs
        D = N * n
        var_fix = team.model_fix_std**2
        var_r = inputs.var_r
        X0 = np.concatenate([model.initial(a)[0] for a in range(N)], axis=1)
        P0 = np.zeros((R, D, D))
        for a in range(N):
            s = slice(a * n, (a + 1) * n)
            P0[:, s, s] = model.initial(a)[1]
        X = np.repeat(X0[:, None], N, axis=1)  # (R, N, D): agent i's estimate of the team
        P = np.repeat(P0[:, None], N, axis=1)
        neighbours = self.neighbours(team)
        partners = [team.partners(a) for a in range(N)]
        xs, Ps = np.empty((R, N, K + 1, n)), np.empty((R, N, K + 1, n, n))
        nis_sum = np.zeros((R, N, K + 1))
        nis_count = np.zeros((R, N, K + 1), dtype=np.int64)
        rejected = 0

        def store(k):
            for a in range(N):
                s = slice(a * n, (a + 1) * n)
                xs[:, a, k], Ps[:, a, k] = X[:, a, s], P[:, a, s, s]

        store(0)
        for k in range(1, K + 1):
            _propagate(X, P, model, k, n, N)
            for a in range(N):
                f = fix_ok[:, a, k]
                if f.any():
                    self._fix(X, P, a, f, team.fix[f, a, k], var_fix[f, a], n)
                for e, j in partners[a]:
                    g = range_ok[:, e, k] & team.delivered[:, a, j, k]
                    if not fc.fuse_range_with_fix:
                        g &= ~fix_ok[:, a, k]
                    if g.any():
                        rejected += self._range(X, P, a, j, g, team.ranges[:, e, k], var_r[:, e],
                                                gate, n, nis_sum, nis_count, k)  # fmt: skip
            talks = active[:, :, k]  # (R, N): who broadcasts in this epoch
            self._communicate(X, P, neighbours, team.delivered[..., k] & talks[:, None, :])
            store(k)
        return xs, Ps, nis_sum, nis_count, rejected

    @staticmethod
    def _fix(X, P, a, f, z, var, n):
        """Agent a's own fix into its team estimate, runs ``f``: K = P H' S^-1,
        X += K (z - p_a), P -= K S K' (H selects a's position)."""
        s = slice(a * n, a * n + 2)
        Pa = P[f, a]
        PHt = Pa[:, :, s]  # (B, D, 2)
        S = Pa[:, s, s] + var[:, None, None] * np.eye(2)
        K = PHt @ inv_small(S)
        X[f, a] += np.einsum("bij,bj->bi", K, z - X[f, a, s])
        P[f, a] = symmetrize(Pa - K @ np.swapaxes(PHt, -1, -2))

    @staticmethod
    def _range(X, P, a, j, g, r, var_r, gate, n, nis_sum, nis_count, k) -> int:
        """The range between a and j into a's team estimate, runs ``g``; the count the gate
        rejected."""
        d, H = link_range_jacobian(X[g, a], n, j, a)  # ||p_a - p_j||: u' at a, -u' at j
        PHt = P[g, a] @ np.swapaxes(H, -1, -2)  # (B, D, 1)
        S = (H @ PHt)[:, 0, 0] + var_r[g]
        nu = r[g] - d
        nis = nu**2 / S
        passed = nis <= gate
        idx = np.flatnonzero(g)[passed]
        PHt, S, nu = PHt[passed], S[passed], nu[passed]
        X[idx, a] += PHt[:, :, 0] * (nu / S)[:, None]
        P[idx, a] = symmetrize(P[idx, a] - PHt @ np.swapaxes(PHt, -1, -2) / S[:, None, None])
        nis_sum[idx, a, k] += nis[passed]
        nis_count[idx, a, k] += 1
        return int((~passed).sum())

    def _communicate(self, X, P, neighbours, delivered):
        """Each agent's CI of its team estimate with those its neighbours broadcast and it
        heard (``delivered`` (R, N, N): [r, receiver, sender], the broadcasts sent and
        arrived), all from the same step."""
        X_sent, P_sent = X.copy(), P.copy()
        Y_sent = np.linalg.inv(P_sent)  # (R, N, D, D)
        w0 = self.own_weight
        for a, heard_from in enumerate(neighbours):
            if not heard_from:
                continue
            heard = delivered[:, a, heard_from]  # (R, L)
            count = heard.sum(axis=1)
            g = count > 0
            if not g.any():
                continue
            w = np.where(heard[g], (1.0 - w0) / count[g, None], 0.0)  # (B, L)
            w = np.concatenate([np.full((w.shape[0], 1), w0), w], axis=1)
            order = [a, *heard_from]
            X[g, a], P[g, a] = ci_fuse(X_sent[g][:, order], Y_sent[g][:, order], w)
