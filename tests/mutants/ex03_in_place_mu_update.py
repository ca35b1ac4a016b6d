"""Mutant of ex03: the mean is updated in place, ``mu += K @ y``: ``np.asarray`` does not copy a
float array, so the caller's prior mean changes (13/13 before the grader compared arguments)."""
import numpy as np

from lmlib import landmark_jacobian, range_bearing, wrap_angle

TARGET = "one_update_all_four_outputs"
HINT = "your function changed its argument `mu` in place; copy it first (mu = np.array(mu, dtype=float))"


def ekf_update(mu, Sigma, pose, z, R):
    mu = np.asarray(mu, dtype=float)
    Sigma, z, R = (np.asarray(a, dtype=float) for a in (Sigma, z, R))
    if np.hypot(mu[0] - pose[0], mu[1] - pose[1]) == 0.0:
        raise ValueError("mu at the sensor")
    y = z - range_bearing(pose, mu)
    y[1] = wrap_angle(y[1])
    H = landmark_jacobian(pose, mu)
    S = H @ Sigma @ H.T + R
    K = np.linalg.solve(S, H @ Sigma).T
    A = np.eye(2) - K @ H
    Sigma_new = A @ Sigma @ A.T + K @ R @ K.T
    mu += K @ y
    return mu, 0.5 * (Sigma_new + Sigma_new.T), y, S
