"""coopfg: cooperative localization with only inter-vehicle ranging.

The paper's UT-SCI estimator, centralized and naive baselines on one shared scenario
generator, and the metrics that say what decentralization costs in accuracy and in
consistency.
"""

from .config import ConfigError, FilterConfig, ScenarioConfig
from .estimator import Estimates, Estimator, available_estimators, make_estimator
from .scenario import Scenario, generate

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "Estimates",
    "Estimator",
    "FilterConfig",
    "Scenario",
    "ScenarioConfig",
    "__version__",
    "available_estimators",
    "generate",
    "make_estimator",
]
