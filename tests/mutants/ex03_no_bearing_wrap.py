"""Mutant of ex03: the bearing of the innovation is not wrapped."""
import numpy as np

from lmlib import landmark_jacobian, range_bearing

TARGET = "bearing_innovation_wraps_across_pi"
HINT = "wrap the bearing of the innovation into [-pi, pi)"


def ekf_update(mu, Sigma, pose, z, R):
    mu, Sigma, z, R = (np.asarray(a, dtype=float) for a in (mu, Sigma, z, R))
    y = z - range_bearing(pose, mu)
    H = landmark_jacobian(pose, mu)
    S = H @ Sigma @ H.T + R
    K = Sigma @ H.T @ np.linalg.inv(S)
    A = np.eye(2) - K @ H
    P = A @ Sigma @ A.T + K @ R @ K.T
    return mu + K @ y, 0.5 * (P + P.T), y, S
