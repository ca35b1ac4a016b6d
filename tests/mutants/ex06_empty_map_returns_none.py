"""Mutant of ex06: the search loop returns from inside, so an empty map falls off the end of the
function and returns None."""
import numpy as np

from lmlib import landmark_jacobian, range_bearing, wrap_angle

TARGET = "empty_map"
HINT = "on an empty map there is no landmark to return: return -1, float('inf')"


def associate(pose, z, means, covs, R, gate):
    means, covs = np.asarray(means, dtype=float), np.asarray(covs, dtype=float)
    if len(means) != len(covs):
        raise ValueError("means and covs must have the same length")
    d2 = []
    for mu, Sigma in zip(means, covs):
        y = np.asarray(z, dtype=float) - range_bearing(pose, mu)
        y[1] = wrap_angle(y[1])
        H = landmark_jacobian(pose, mu)
        d2.append(float(y @ np.linalg.solve(H @ Sigma @ H.T + R, y)))
    if d2:
        i = int(np.argmin(d2))
        return (i if d2[i] <= gate else -1), d2[i]
