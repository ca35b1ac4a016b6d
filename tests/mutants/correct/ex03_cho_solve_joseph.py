"""Correct ex03, written differently: the gain by a Cholesky solve (scipy's cho_solve), the
Joseph form written out, and the bearing wrapped with atan2(sin, cos)."""
import numpy as np
from scipy.linalg import cho_factor, cho_solve


def ekf_update(mu, Sigma, pose, z, R):
    mu, Sigma, pose, z, R = (np.array(a, dtype=float) for a in (mu, Sigma, pose, z, R))
    dx, dy = mu[0] - pose[0], mu[1] - pose[1]
    q = dx * dx + dy * dy
    if q == 0.0:
        raise ValueError("mu must not be at the sensor")
    r = np.sqrt(q)
    bearing = np.arctan2(dy, dx) - pose[2]
    y = z - np.array([r, bearing])
    y[1] = np.arctan2(np.sin(y[1]), np.cos(y[1]))
    H = np.array([[dx / r, dy / r], [-dy / q, dx / q]])
    S = H @ Sigma @ H.T + R
    K = cho_solve(cho_factor(S), H @ Sigma).T
    I_KH = np.eye(2) - K @ H
    P = I_KH @ Sigma @ I_KH.T + K @ R @ K.T
    return mu + K @ y, (P + P.T) / 2, y, S
