"""The decentralized A2 filter loop shared by every estimator that runs on A2 alone.

Each epoch (DESIGN section 2, the paper's Fig. "Architecture of the proposed method"):

1. predict through the motion model (:mod:`coopfg.simulation.motion`, ``FilterConfig.motion``):
   x = f(x); P = F P F' + Q; Pi = F Pi F' + Q (fresh process noise is independent
   information), Pd = P - Pi;
2. an A2 fix: Joseph-form Kalman update of P *and* Pi with the same gain;
3. otherwise (or also, with ``fuse_range_with_fix``) a usable range: the estimator's
   range update, given A1's broadcast;
4. publish x, P (and the split).

Estimators differ only in the range update, a :class:`RangeUpdate`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coopfg.estimators.agent1 import a1_track
from coopfg.estimators.base import Estimates, Estimator
from coopfg.estimators.fusion import joseph, kf_update
from coopfg.estimators.ranging import range_and_direction
from coopfg.simulation.motion import MotionModel, motion_model, position_map
from coopfg.simulation.scenario import Scenario


@dataclass
class A2State:
    """A2's estimate and the split of its covariance, P = Pd + Pi, batched."""

    x: np.ndarray
    P: np.ndarray
    Pi: np.ndarray

    @property
    def Pd(self) -> np.ndarray:
        return self.P - self.Pi

    def take(self, m: np.ndarray) -> A2State:
        return A2State(self.x[m], self.P[m], self.Pi[m])

    def put(self, m: np.ndarray, other: A2State) -> None:
        self.x[m], self.P[m], self.Pi[m] = other.x, other.P, other.Pi


@dataclass
class Broadcast:
    """What A1 sends and the range both measure, for the runs being updated."""

    p1: np.ndarray  # (B, 2) A1's position estimate
    P1: np.ndarray  # (B, 2, 2) its covariance
    r: np.ndarray  # (B,) the range
    var_r: np.ndarray  # (B,) the range variance the filter is told
    #: (B, 2, 2) the part of P1 independent of the receiver's estimate; None: all of P1
    #: (the pair: A1 fuses only its own fixes, never anything from A2)
    P1_independent: np.ndarray | None = None

    @property
    def P1i(self) -> np.ndarray:
        return self.P1 if self.P1_independent is None else self.P1_independent


def predict(st: A2State, x_pred: np.ndarray, F: np.ndarray, Q: np.ndarray) -> A2State:
    """x = f(x) (given); P = F P F' + Q; Pi = F Pi F' + Q (fresh process noise is
    independent)."""
    Ft = np.swapaxes(F, -1, -2)
    return A2State(x_pred, F @ st.P @ Ft + Q, F @ st.Pi @ Ft + Q)


def fix_update(st: A2State, z: np.ndarray, R: np.ndarray) -> A2State:
    """Joseph-form position-fix update of P and, with the same gain, of Pi.

    The fix is independent of everything A2 has fused, so its gain is the Kalman gain of
    the total P; the dependent part only shrinks, Pd <- (I - K H) Pd (I - K H)'.
    (The paper prints P_iE inside the update of P_E; a typo, DESIGN section 2.)
    """
    H = position_map(st.x.shape[-1])
    x, P, G = kf_update(st.x, st.P, z, R, H)
    return A2State(x, P, joseph(st.Pi, G, H, R))


class DecentralizedFilter(Estimator):
    """A2's filter with a pluggable range update; ``range_update`` None is A2 alone."""

    uses_ranges: bool = True

    def range_update(self, state: A2State, msg: Broadcast) -> A2State:
        """Fuse one range into A2's state (the runs of ``msg``)."""
        raise NotImplementedError

    def estimate(self, scenario: Scenario) -> Estimates:
        fc = self.filter_config
        model = self.motion(scenario)
        R, K, n = scenario.runs, scenario.epochs, model.dim
        x1, P1 = a1_track(scenario, model) if self.uses_ranges else (None, None)
        R_fix = (scenario.model_fix2_std**2)[:, None, None] * np.eye(2)
        var_r = scenario.model_range_std**2
        fix_ok = scenario.usable_fix2()
        range_ok = scenario.usable_ranges()
        x0, P0 = model.initial(2)
        st = A2State(x0.copy(), P0.copy(), P0.copy())
        xs = np.empty((R, K + 1, n))
        Ps = np.empty((R, K + 1, n, n))
        nis = np.full((R, K + 1), np.nan)
        xs[:, 0], Ps[:, 0] = st.x, st.P
        for k in range(1, K + 1):
            st = predict(st, *model.transition(st.x, k, 2))
            f = fix_ok[:, k]
            if f.any():
                st.put(f, fix_update(st.take(f), scenario.fix2[f, k], R_fix[f]))
            if self.uses_ranges:
                g = range_ok[:, k] if fc.fuse_range_with_fix else range_ok[:, k] & ~f
                if g.any():
                    msg = Broadcast(x1[g, k, :2], P1[g, k, :2, :2], scenario.ranges[g, k], var_r[g])
                    prior = st.take(g)
                    nis[g, k] = range_nis(prior, msg)
                    st.put(g, self.range_update(prior, msg))
            xs[:, k], Ps[:, k] = st.x, st.P
        skipped = scenario.skipped_counts()
        if not self.uses_ranges:
            skipped.pop("ranges")
            skipped.pop("fix1")
        return Estimates(
            self.name, xs, Ps, skipped, nis if self.uses_ranges else None, motion=model.name
        )

    def motion(self, scenario: Scenario) -> MotionModel:
        """The motion model the configuration chooses, bound to ``scenario``."""
        return motion_model(scenario, self.filter_config.motion)


def range_nis(prior: A2State, msg: Broadcast) -> np.ndarray:
    """NIS of the range against the predicted positions, linearised (1 degree of freedom):

    nu = r - ||p2 - p1||,  S = h P2 h' + h P1 h' + var_r,  h = (p2 - p1)' / ||p2 - p1||.
    It tests the predicted covariance whatever the estimator does with the range.
    """
    d, h = range_and_direction(msg.p1, prior.x[:, :2])
    S = (
        np.einsum("bi,bij,bj->b", h, prior.P[:, :2, :2], h)
        + np.einsum("bi,bij,bj->b", h, msg.P1, h)
        + msg.var_r
    )
    return (msg.r - d) ** 2 / S
