"""Mutant of ex10: the robust sigma is the sample standard deviation (outliers inflate it)."""
import numpy as np

TARGET = "robust_sigma_ignores_outliers_and_bias"
HINT = "you computed the standard deviation (np.std)"


def robust_sigma(e):
    e = np.asarray(e, dtype=float)
    if e.ndim != 2 or len(e) == 0:
        raise ValueError("e must be a non-empty (n, k) array")
    return np.std(e, axis=0)
