"""Mutant of ex09: breakpoints where |r_i - r_(i-1)| > jump, not where the points are that far apart
(a wall seen obliquely, or neighbours at one range but far apart, are not split)."""
import numpy as np

TARGET = "splits_where_the_points_jump_apart"
HINT = "the jump is the distance between the end points"


def segment_scan(bearings, ranges, jump=0.2, min_points=3, max_gap=2):
    r = np.asarray(ranges, dtype=float)
    if r.shape != np.shape(bearings):
        raise ValueError("bearings and ranges differ in length")
    if not jump > 0:
        raise ValueError("jump must be > 0")
    segments, current = [], []
    for i in np.flatnonzero(~np.isnan(r)):
        if current and (i - current[-1] - 1 > max_gap or abs(r[i] - r[current[-1]]) > jump):
            if len(current) >= min_points:
                segments.append(np.array(current))
            current = []
        current.append(int(i))
    if len(current) >= min_points:
        segments.append(np.array(current))
    return segments
