"""Every built-in estimator through the check a user's own gets (:mod:`coopfg.testing`):
shapes, no truth, causality, and consistency where it claims it, on the pair and on a
team of four. What the checks catch is tested with planted faults in test_plugins.py."""

import pytest

from coopfg.estimators.registry import CENTRALIZED, REGISTRY, team_estimators
from coopfg.testing import check_estimator

#: the graph estimators solve a factor graph per run: fewer, shorter runs on a team
GRAPH = ("isam2", "isam2-smoother", "isam2-matched")


@pytest.mark.parametrize("name", list(REGISTRY))
def test_every_pair_estimator_passes_the_check(name):
    check_estimator(name, runs=30, epochs=150).raise_if_failed()


@pytest.mark.parametrize("name", team_estimators())
def test_every_team_estimator_passes_the_check(name):
    runs, epochs = (16, 100) if name in GRAPH else (30, 150)
    report = check_estimator(name, team=True, runs=runs, epochs=epochs).raise_if_failed()
    if name in CENTRALIZED:  # the EKFs state why they do not claim consistency
        assert report.checks[-1].judged == (not name.startswith("central-ekf"))
