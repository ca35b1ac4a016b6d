"""Mutant of ex02: the bearing row of H divides by r instead of r^2."""
import numpy as np

TARGET = "H_matches_finite_differences"
HINT = "row 1 is d bearing / d(m_x, m_y) = (-dy, dx) / r^2"


def landmark_jacobian(pose, landmark):
    x = np.asarray(pose, dtype=float)
    m = np.asarray(landmark, dtype=float)
    dx, dy = m - x[:2]
    r = np.hypot(dx, dy)
    if r == 0.0:
        raise ValueError("landmark must not coincide with the sensor position")
    return np.array([[dx / r, dy / r], [-dy / r, dx / r]])
