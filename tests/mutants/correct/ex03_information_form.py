"""Correct ex03, written differently: the update in information form, with explicit inverses."""
import numpy as np


def ekf_update(mu, Sigma, pose, z, R):
    mu, Sigma, pose, z, R = (np.array(a, dtype=float) for a in (mu, Sigma, pose, z, R))
    d = mu - pose[:2]
    q = float(d @ d)
    if q == 0:
        raise ValueError("mu is at the sensor")
    r = np.sqrt(q)
    H = np.array([[d[0] / r, d[1] / r], [-d[1] / q, d[0] / q]])
    y = z - np.array([r, np.arctan2(d[1], d[0]) - pose[2]])
    y[1] = np.arctan2(np.sin(y[1]), np.cos(y[1]))
    S = H @ Sigma @ H.T + R
    info = np.linalg.inv(Sigma) + H.T @ np.linalg.inv(R) @ H
    P = np.linalg.inv(info)
    P = (P + P.T) / 2
    return mu + P @ H.T @ np.linalg.inv(R) @ y, P, y, S
