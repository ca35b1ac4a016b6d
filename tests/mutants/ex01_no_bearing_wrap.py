"""Mutant of ex01: the bearing is atan2(...) - theta, never wrapped into [-pi, pi)."""
import numpy as np

TARGET = "range_bearing_wraps_bearing"
HINT = "then wrapped into [-pi, pi) with wrap_angle"


def range_bearing(pose, landmark):
    x, y, theta = np.asarray(pose, dtype=float)
    m = np.asarray(landmark, dtype=float)
    dx, dy = m[..., 0] - x, m[..., 1] - y
    r = np.hypot(dx, dy)
    if np.any(r == 0.0):
        raise ValueError("landmark at the sensor")
    return np.stack([r, np.arctan2(dy, dx) - theta], axis=-1)
