"""Mutant of ex01: the inverse model uses the bearing alone, cos(phi), not cos(theta + phi)."""
import numpy as np

TARGET = "inverse_range_bearing_values"
HINT = "m = (x + r cos(theta + phi), y + r sin(theta + phi))"


def inverse_range_bearing(pose, z):
    x, y, _theta = np.asarray(pose, dtype=float)
    r, phi = np.asarray(z, dtype=float)
    if not r > 0.0:
        raise ValueError("z[0] must be > 0")
    return np.array([x + r * np.cos(phi), y + r * np.sin(phi)])
