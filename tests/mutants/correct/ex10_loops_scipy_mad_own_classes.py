"""Correct ex10, written differently: loops over detections with range_bearing, scipy's
median_abs_deviation(scale="normal") (1.482602..., not 1.4826), an explicit inverse for the NEES,
chi2.isf for the band, and own result classes (a dataclass and a plain class with inside a field)."""
from dataclasses import dataclass

import numpy as np
from scipy import stats

from lmlib import range_bearing, wrap_angle


def residuals(poses, scans, landmarks, ids):
    poses, landmarks = np.array(poses, dtype=float), np.array(landmarks, dtype=float)
    if not len(poses) == len(scans) == len(ids):
        raise ValueError("poses, scans and ids: one entry per scan")
    e, r = [], []
    for k in range(len(scans)):
        z = np.array(scans[k], dtype=float).reshape(-1, 2)
        lab = list(np.array(ids[k]).reshape(-1))
        if len(lab) != len(z):
            raise ValueError(f"ids[{k}] needs {len(z)} labels")
        for zz, i in zip(z, lab):
            if i >= len(landmarks):
                raise ValueError(f"label {i} beyond the landmarks")
            if i < 0:
                continue
            h = np.asarray(range_bearing(poses[k], landmarks[i]), dtype=float).reshape(-1)
            e.append([zz[0] - h[0], float(wrap_angle(zz[1] - h[1]))])
            r.append(zz[0])
    return np.array(e, dtype=float).reshape(-1, 2), np.array(r, dtype=float)


def robust_sigma(e):
    e = np.array(e, dtype=float)
    if e.size == 0:
        raise ValueError("no residuals")
    return stats.median_abs_deviation(e, axis=0, scale="normal")


@dataclass
class Calibration:
    bias: np.ndarray
    sigma: np.ndarray
    bin_ranges: np.ndarray
    bin_sigma: np.ndarray
    bin_counts: np.ndarray


def calibrate(e, r, bin_edges, min_per_bin=20):
    e, r, edges = np.array(e, dtype=float), np.array(r, dtype=float), np.array(bin_edges, float)
    if edges.size < 2 or not np.all(edges[1:] > edges[:-1]):
        raise ValueError("bin_edges must increase strictly")
    if len(e) != len(r):
        raise ValueError("e and r differ in length")
    which = np.searchsorted(edges, r, side="right") - 1     # bin b: edges[b] <= r < edges[b+1]
    rows = []
    for b in range(len(edges) - 1):
        sel = which == b
        if np.count_nonzero(sel) >= min_per_bin:
            rows.append((np.median(r[sel]), robust_sigma(e[sel]), np.count_nonzero(sel)))
    return Calibration(np.median(e, axis=0), robust_sigma(e),
                       np.array([x[0] for x in rows]), np.array([x[1] for x in rows]).reshape(-1, 2),
                       np.array([x[2] for x in rows], dtype=int))


def nees(means, covs, truth):
    out = []
    for mu, S, m in zip(np.array(means, float), np.array(covs, float), np.array(truth, float)):
        d = mu - m
        out.append(float(d @ np.linalg.inv(S) @ d))
    return np.array(out)


def mean_band(n, dof=2, confidence=0.95):
    if not (n >= 1 and dof >= 1 and 0 < confidence < 1):
        raise ValueError("n >= 1, dof >= 1, 0 < confidence < 1")
    tail = (1 - confidence) / 2
    return float(stats.chi2.ppf(tail, n * dof) / n), float(stats.chi2.isf(tail, n * dof) / n)


class Verdict:
    def __init__(self, value, low, high):
        self.value, self.low, self.high = value, low, high
        self.inside = bool(low <= value <= high)


def consistency_test(values, dof=2, confidence=0.95):
    values = np.array(values, dtype=float).ravel()
    if values.size == 0:
        raise ValueError("no values")
    return Verdict(float(values.sum() / values.size), *mean_band(values.size, dof, confidence))
