"""Mutant of ex01: range_bearing indexes m[0], m[1], so a stack (N, 2) gives nonsense."""
import numpy as np

TARGET = "range_bearing_vectorised"
HINT = "index the coordinates as m[..., 0] and m[..., 1]"


def range_bearing(pose, landmark):
    x, y, theta = np.asarray(pose, dtype=float)
    m = np.asarray(landmark, dtype=float)
    dx, dy = m[0] - x, m[1] - y
    r = np.hypot(dx, dy)
    if np.any(r == 0.0):
        raise ValueError("landmark at the sensor")
    return np.array([r, wrap_angle(np.arctan2(dy, dx) - theta)])  # noqa: F821 (the notebook's own)
