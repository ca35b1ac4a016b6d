"""Mutant of ex10: the bias is the mean residual, which the outliers pull."""
# ruff: noqa: F821
import numpy as np

TARGET = "calibration_bias_and_pooled_sigma"
HINT = "the bias is the median residual"

_calibrate_solution = calibrate


def calibrate(e, r, bin_edges, min_per_bin=20):
    cal = _calibrate_solution(e, r, bin_edges, min_per_bin)
    return cal._replace(bias=np.mean(np.asarray(e, dtype=float), axis=0))
