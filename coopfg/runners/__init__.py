"""Experiment runners: Monte Carlo over chunks, resumable sweeps, the paper's pool,
the benchmark, and the checks of a request before any work.
"""
