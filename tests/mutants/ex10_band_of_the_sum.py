"""Mutant of ex10: the band is chi2_{n dof}'s, for the sum, compared with a mean (no / n)."""
from scipy import stats

TARGET = "mean_band_values"
HINT = "divides both ends by n"


def mean_band(n, dof=2, confidence=0.95):
    if n < 1 or dof < 1 or not 0.0 < confidence < 1.0:
        raise ValueError("bad argument")
    a = 1.0 - confidence
    low, high = stats.chi2.ppf([a / 2, 1 - a / 2], n * dof)
    return float(low), float(high)
