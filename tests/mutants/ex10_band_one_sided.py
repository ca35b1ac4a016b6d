"""Mutant of ex10: a one-sided band, (0, chi2_{n dof}(confidence) / n)."""
from scipy import stats

TARGET = "mean_band_values"
HINT = "the band is two-sided"


def mean_band(n, dof=2, confidence=0.95):
    if n < 1 or dof < 1 or not 0.0 < confidence < 1.0:
        raise ValueError("bad argument")
    return 0.0, float(stats.chi2.ppf(confidence, n * dof) / n)
