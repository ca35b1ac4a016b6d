"""Mutant of ex10: bins hold lo < r <= hi (a range on an edge goes to the lower bin)."""
# ruff: noqa: F821
import numpy as np

TARGET = "calibration_range_bins"
HINT = "bin_edges[b] <= r < bin_edges[b + 1]"


def calibrate(e, r, bin_edges, min_per_bin=20):
    e = np.asarray(e, dtype=float).reshape(-1, 2)
    r = np.asarray(r, dtype=float).reshape(-1)
    edges = np.asarray(bin_edges, dtype=float).reshape(-1)
    if len(edges) < 2 or np.any(np.diff(edges) <= 0):
        raise ValueError("bin_edges must be strictly increasing")
    centres, sigmas, counts = [], [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (r > lo) & (r <= hi)
        if sel.sum() >= min_per_bin:
            centres.append(np.median(r[sel]))
            sigmas.append(robust_sigma(e[sel]))
            counts.append(int(sel.sum()))
    return NoiseCalibration(np.median(e, axis=0), robust_sigma(e), np.array(centres),
                            np.array(sigmas).reshape(-1, 2), np.array(counts, dtype=int))
