"""Mutant of ex03: Sigma_new = Sigma - K S K^T, another short form that is exact in exact
arithmetic and loses its digits when R is tiny against Sigma."""
import numpy as np

from lmlib import landmark_jacobian, range_bearing, wrap_angle

TARGET = "joseph_form_keeps_a_tiny_posterior"
HINT = "use the Joseph form (I - K H) Sigma (I - K H)^T + K R K^T"


def ekf_update(mu, Sigma, pose, z, R):
    mu, Sigma, z, R = (np.array(a, dtype=float) for a in (mu, Sigma, z, R))
    if np.hypot(mu[0] - pose[0], mu[1] - pose[1]) == 0.0:
        raise ValueError("mu at the sensor")
    y = z - range_bearing(pose, mu)
    y[1] = wrap_angle(y[1])
    H = landmark_jacobian(pose, mu)
    S = H @ Sigma @ H.T + R
    K = Sigma @ H.T @ np.linalg.inv(S)
    Sigma_new = Sigma - K @ S @ K.T
    return mu + K @ y, 0.5 * (Sigma_new + Sigma_new.T), y, S
