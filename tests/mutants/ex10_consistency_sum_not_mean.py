"""Mutant of ex10: the statistic is the sum of the values, tested against the band of the mean."""
# ruff: noqa: F821
import numpy as np

TARGET = "consistency_value_is_the_mean"
HINT = "the statistic is the mean of the values, not their sum"


def consistency_test(values, dof=2, confidence=0.95):
    values = np.asarray(values, dtype=float).reshape(-1)
    if len(values) == 0:
        raise ValueError("no values")
    return Band(float(np.sum(values)), *mean_band(len(values), dof, confidence))
