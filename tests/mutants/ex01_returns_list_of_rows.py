"""Mutant of ex01: range_bearing returns the list [r, bearing], which for a stack of N landmarks
is two rows of N values, shape (2, N), instead of N rows (r, bearing), shape (N, 2)."""
import numpy as np

TARGET = "range_bearing_vectorised"
HINT = "one row (r, bearing) per landmark"


def range_bearing(pose, landmark):
    x, y, theta = np.asarray(pose, dtype=float)
    m = np.asarray(landmark, dtype=float)
    dx, dy = m[..., 0] - x, m[..., 1] - y
    r = np.hypot(dx, dy)
    if np.any(r == 0.0):
        raise ValueError("landmark at the sensor")
    return [r, np.mod(np.arctan2(dy, dx) - theta + np.pi, 2 * np.pi) - np.pi]
