"""The batched UT-SCI against the independent per-run filterpy/scipy reference loop."""

import numpy as np
import pytest

from coopfg.config import FilterConfig, ScenarioConfig
from coopfg.estimators.reference import ut_sci_reference
from coopfg.estimators.registry import make_pair_estimator
from coopfg.simulation.pair import generate


@pytest.mark.parametrize("name,split", [("ut-sci", True), ("ut-ci", False)])
@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_batched_filter_equals_the_filterpy_loop(name, split, engine):
    # scipy's bounded Brent search on det P and our bisection on its derivative agree to
    # ~1e-8 in omega, which moves P by ~1e-6 (det P is flat at its minimum)
    sc = generate(ScenarioConfig(epochs=120), 2, range(3))
    est = make_pair_estimator(name, FilterConfig(engine=engine)).estimate(sc)
    for r in range(sc.runs):
        xs, Ps = ut_sci_reference(sc, r, split=split)
        np.testing.assert_allclose(est.x[r], xs, rtol=0, atol=1e-5)
        np.testing.assert_allclose(est.P[r], Ps, rtol=1e-5, atol=1e-5)
