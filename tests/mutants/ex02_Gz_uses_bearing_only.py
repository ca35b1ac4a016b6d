"""Mutant of ex02: the inverse Jacobians use the bearing alone as the angle, forgetting the heading."""
import numpy as np

TARGET = "inverse_jacobians_match_finite_differences"
HINT = "with psi = theta + bearing"


def inverse_jacobians(pose, z):
    r, phi = np.asarray(z, dtype=float)
    if not r > 0.0:
        raise ValueError("z[0] must be > 0")
    c, s = np.cos(phi), np.sin(phi)
    G_x = np.array([[1.0, 0.0, -r * s], [0.0, 1.0, r * c]])
    G_z = np.array([[c, -r * s], [s, r * c]])
    return G_x, G_z
