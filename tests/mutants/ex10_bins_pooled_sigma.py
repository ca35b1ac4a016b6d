"""Mutant of ex10: every bin gets the pooled sigma (the bins are counted but not estimated)."""
# ruff: noqa: F821
import numpy as np

TARGET = "calibration_range_bins"
HINT = "robust_sigma of that bin's residuals only"

_calibrate_solution = calibrate


def calibrate(e, r, bin_edges, min_per_bin=20):
    cal = _calibrate_solution(e, r, bin_edges, min_per_bin)
    return cal._replace(bin_sigma=np.tile(cal.sigma, (len(cal.bin_counts), 1)))
