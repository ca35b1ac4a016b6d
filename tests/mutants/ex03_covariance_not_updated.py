"""Mutant of ex03: the mean is updated but the covariance is returned unchanged."""
import numpy as np

from lmlib import landmark_jacobian, range_bearing, wrap_angle

TARGET = "exact_posterior_of_linearised_model"
HINT = "Sigma_new = (I - K H) Sigma (I - K H)^T + K R K^T"


def ekf_update(mu, Sigma, pose, z, R):
    mu, Sigma, z, R = (np.asarray(a, dtype=float) for a in (mu, Sigma, z, R))
    y = z - range_bearing(pose, mu)
    y[1] = wrap_angle(y[1])
    H = landmark_jacobian(pose, mu)
    S = H @ Sigma @ H.T + R
    K = Sigma @ H.T @ np.linalg.inv(S)
    return mu + K @ y, Sigma.copy(), y, S
