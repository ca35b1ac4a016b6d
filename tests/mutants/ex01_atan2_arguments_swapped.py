"""Mutant of ex01: atan2(dx, dy) instead of atan2(dy, dx) (angle from the y axis)."""
import numpy as np

TARGET = "range_bearing_single"
HINT = "bearing = atan2(m_y - y, m_x - x) - theta"


def range_bearing(pose, landmark):
    x, y, theta = np.asarray(pose, dtype=float)
    m = np.asarray(landmark, dtype=float)
    dx, dy = m[..., 0] - x, m[..., 1] - y
    r = np.hypot(dx, dy)
    if np.any(r == 0.0):
        raise ValueError("landmark at the sensor")
    return np.stack([r, wrap_angle(np.arctan2(dx, dy) - theta)], axis=-1)  # noqa: F821 (the notebook's own)
