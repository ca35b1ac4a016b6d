"""Mutant of ex01: the bearing is returned in degrees (np.degrees of the wrapped angle)."""
import numpy as np

TARGET = "range_bearing_single"
HINT = "these are degrees: angles are in radians throughout"


def range_bearing(pose, landmark):
    x, y, theta = np.asarray(pose, dtype=float)
    m = np.asarray(landmark, dtype=float)
    dx, dy = m[..., 0] - x, m[..., 1] - y
    r = np.hypot(dx, dy)
    if np.any(r == 0.0):
        raise ValueError("landmark at the sensor")
    bearing = np.mod(np.arctan2(dy, dx) - theta + np.pi, 2 * np.pi) - np.pi
    return np.stack([r, np.degrees(bearing)], axis=-1)
