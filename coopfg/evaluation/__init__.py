"""Evaluation: accuracy and consistency metrics (with the consistency test) and the
posterior Cramer-Rao bounds.
"""
