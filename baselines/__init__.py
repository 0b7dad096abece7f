"""Baseline estimators, each behind :class:`coopfg.estimators.base.Estimator`."""
