"""Mutant of ex02: the heading column of G_x has its sign flipped."""
import numpy as np

TARGET = "inverse_jacobians_match_finite_differences"
HINT = "G_x = [[1, 0, -r sin psi], [0, 1, r cos psi]]"


def inverse_jacobians(pose, z):
    x = np.asarray(pose, dtype=float)
    r, phi = np.asarray(z, dtype=float)
    if not r > 0.0:
        raise ValueError("z[0] must be > 0")
    c, s = np.cos(x[2] + phi), np.sin(x[2] + phi)
    G_x = np.array([[1.0, 0.0, r * s], [0.0, 1.0, -r * c]])
    G_z = np.array([[c, -r * s], [s, r * c]])
    return G_x, G_z
