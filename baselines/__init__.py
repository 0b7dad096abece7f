"""Baseline estimators for A2, each behind :class:`coopfg.estimators.base.Estimator`."""
