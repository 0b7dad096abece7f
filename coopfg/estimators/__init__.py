"""Estimators: the one interface and registry (base), the paper's UT-SCI and its
radial variant, and the pieces they share (unscented transform, KF/CI/SCI fusion, ranging,
A1's filter, the decentralized A2 loop, the compiled kernels, the filterpy reference loop).
The baselines to compare against are in coopfg.baselines.
"""
