"""Mutant of ex08 (Problem 4): the prior term is dropped from the Hessian of the normal equations."""
import numpy as np

TARGET = "map_estimate_equals_kalman_update"
HINT = "solve (Sigma^-1 + H^T R^-1 H) m = Sigma^-1 mu + H^T R^-1 z"


def linear_map_estimate(mu, Sigma, H, z, R):
    mu, Sigma = np.asarray(mu, dtype=float), np.asarray(Sigma, dtype=float)
    H, z, R = np.asarray(H, dtype=float), np.asarray(z, dtype=float), np.asarray(R, dtype=float)
    Sigma_inv = np.linalg.inv(Sigma)
    Ht_Rinv = H.T @ np.linalg.inv(R)
    hessian = Ht_Rinv @ H + 1e-9 * np.eye(len(mu))
    return np.linalg.solve(hessian, Sigma_inv @ mu + Ht_Rinv @ z), np.linalg.inv(hessian)
