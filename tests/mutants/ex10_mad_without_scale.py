"""Mutant of ex10: the median absolute deviation without the factor 1.4826."""
import numpy as np

TARGET = "robust_sigma_worked_example"
HINT = "multiply it by 1.4826"


def robust_sigma(e):
    e = np.asarray(e, dtype=float)
    if e.ndim != 2 or len(e) == 0:
        raise ValueError("e must be a non-empty (n, k) array")
    return np.median(np.abs(e - np.median(e, axis=0)), axis=0)
