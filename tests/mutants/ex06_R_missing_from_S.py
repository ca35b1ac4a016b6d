"""Mutant of ex06: S_i = H_i Sigma_i H_i^T, without the measurement noise R."""
import numpy as np

from lmlib import landmark_jacobian, range_bearing, wrap_angle

TARGET = "smallest_d2_over_the_map"
HINT = "with S_i = H_i Sigma_i H_i^T + R"


def associate(pose, z, means, covs, R, gate):
    means, covs = np.asarray(means, dtype=float), np.asarray(covs, dtype=float)
    if len(means) == 0:
        return -1, float("inf")
    d2 = []
    for mu, Sigma in zip(means, covs):
        y = np.asarray(z, dtype=float) - range_bearing(pose, mu)
        y[1] = wrap_angle(y[1])
        H = landmark_jacobian(pose, mu)
        d2.append(float(y @ np.linalg.solve(H @ Sigma @ H.T, y)))
    best = int(np.argmin(d2))
    return (best if d2[best] <= gate else -1), d2[best]
