"""Mutant of ex10: the band of the mean uses chi-square(dof), the law of one value, not of n."""
import numpy as np
from scipy import stats

TARGET = "mean_band_values"
HINT = "the mean of n values has n * dof degrees of freedom"


def mean_band(n, dof=2, confidence=0.95):
    if n < 1 or dof < 1 or not 0.0 < confidence < 1.0:
        raise ValueError("bad argument")
    a = 1.0 - confidence
    low, high = stats.chi2.ppf([a / 2, 1 - a / 2], dof)
    return float(np.float64(low)), float(high)
