"""Mutant of ex10: the deviations are taken from zero, not from the median (bias not removed)."""
import numpy as np

TARGET = "robust_sigma_ignores_outliers_and_bias"
HINT = "remove the bias (the median) first"


def robust_sigma(e):
    e = np.asarray(e, dtype=float)
    if e.ndim != 2 or len(e) == 0:
        raise ValueError("e must be a non-empty (n, k) array")
    return 1.4826 * np.median(np.abs(e), axis=0)
