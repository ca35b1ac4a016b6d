"""Mutant of ex09: the residual variance is sigma_r^2 for every point (the beam direction ignored)."""
import numpy as np

TARGET = "covariance_from_range_noise"
HINT = "its residual changes by (b_i . u_i) times the error"


def fit_circle(points, sigma_r=None, origin=(0.0, 0.0)):
    P = np.asarray(points, dtype=float)
    n = len(P)
    if n < 3 or (sigma_r is None and n < 4):
        raise ValueError("too few points")
    mean = P.mean(axis=0)
    Q = P - mean
    A = np.column_stack([Q, np.ones(n)])
    (D, E, F), _, rank, _ = np.linalg.lstsq(A, -(Q**2).sum(axis=1), rcond=None)
    if rank < 3:
        raise ValueError("collinear")
    c = np.array([-D / 2, -E / 2]) + mean
    rho = np.sqrt(np.array([-D / 2, -E / 2]) @ np.array([-D / 2, -E / 2]) - F)
    for _ in range(100):
        diff = P - c
        dist = np.linalg.norm(diff, axis=1)
        J = np.column_stack([-diff / dist[:, None], -np.ones(n)])
        step = np.linalg.lstsq(J, -(dist - rho), rcond=None)[0]
        c, rho = c + step[:2], rho + step[2]
        if np.max(np.abs(step)) < 1e-14:
            break
    diff = P - c
    dist = np.linalg.norm(diff, axis=1)
    J = np.column_stack([-diff / dist[:, None], -np.ones(n)])
    JtJ_inv = np.linalg.inv(J.T @ J)
    e = dist - rho
    s2 = (e @ e) / (n - 3) if sigma_r is None else sigma_r**2
    return c, float(abs(rho)), s2 * JtJ_inv
