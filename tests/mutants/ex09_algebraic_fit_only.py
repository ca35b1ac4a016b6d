"""Mutant of ex09: Kasa's algebraic circle, never refined by the geometric fit (short arcs shrink)."""
import numpy as np

TARGET = "minimises_the_geometric_distances"
HINT = "not the algebraic residual x^2 + y^2 + Dx + Ey + F"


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
    c = np.array([-D / 2, -E / 2])
    rho = np.sqrt(c @ c - F)
    c = c + mean
    diff = P - c
    dist = np.linalg.norm(diff, axis=1)
    U = diff / dist[:, None]
    J = np.column_stack([-U, -np.ones(n)])
    JtJ_inv = np.linalg.inv(J.T @ J)
    e = dist - rho
    if sigma_r is None:
        cov = (e @ e) / (n - 3) * JtJ_inv
    else:
        B = P - np.asarray(origin, dtype=float)
        B = B / np.linalg.norm(B, axis=1)[:, None]
        cov = JtJ_inv @ (J.T * (sigma_r**2 * np.sum(B * U, axis=1) ** 2)) @ J @ JtJ_inv
    return c, float(rho), 0.5 * (cov + cov.T)
