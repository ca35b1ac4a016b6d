"""Mutant of ex03: the innovation is predicted minus measured, h(pose, mu) - z."""
import numpy as np

from lmlib import landmark_jacobian, range_bearing, wrap_angle

TARGET = "innovation_and_its_covariance"
HINT = "y = z - h(pose, mu): measured minus predicted"


def ekf_update(mu, Sigma, pose, z, R):
    mu, Sigma, z, R = (np.asarray(a, dtype=float) for a in (mu, Sigma, z, R))
    y = range_bearing(pose, mu) - z
    y[1] = wrap_angle(y[1])
    H = landmark_jacobian(pose, mu)
    S = H @ Sigma @ H.T + R
    K = Sigma @ H.T @ np.linalg.inv(S)
    A = np.eye(2) - K @ H
    P = A @ Sigma @ A.T + K @ R @ K.T
    return mu + K @ y, 0.5 * (P + P.T), y, S
