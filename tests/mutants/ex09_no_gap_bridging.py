"""Mutant of ex09: every missing return ends a segment (max_gap ignored)."""
import numpy as np

TARGET = "bridges_short_dropouts_only"
HINT = "count how many in a row you skipped"


def segment_scan(bearings, ranges, jump=0.2, min_points=3, max_gap=2):
    phi = np.asarray(bearings, dtype=float)
    r = np.asarray(ranges, dtype=float)
    if r.shape != phi.shape:
        raise ValueError("bearings and ranges differ in length")
    if not jump > 0:
        raise ValueError("jump must be > 0")
    pts = np.column_stack([r * np.cos(phi), r * np.sin(phi)])
    segments, current = [], []
    for i in range(len(r)):
        if np.isnan(r[i]) or (current and np.linalg.norm(pts[i] - pts[current[-1]]) > jump):
            if len(current) >= min_points:
                segments.append(np.array(current))
            current = []
        if not np.isnan(r[i]):
            current.append(i)
    if len(current) >= min_points:
        segments.append(np.array(current))
    return segments
