"""Correct ex09 in another style: segments by splitting an index array at breakpoints, and the
geometric fit by scipy's trust-region least squares with the covariance from its Jacobian."""
import numpy as np
from scipy import optimize


def segment_scan(bearings, ranges, jump=0.2, min_points=3, max_gap=2):
    phi = np.asarray(bearings, dtype=float)
    r = np.asarray(ranges, dtype=float)
    if phi.shape != r.shape or phi.ndim != 1:
        raise ValueError("bearings and ranges must be 1-D of one length")
    if not jump > 0:
        raise ValueError("jump must be positive")
    idx = np.flatnonzero(~np.isnan(r))
    if len(idx) == 0:
        return []
    p = np.column_stack([r[idx] * np.cos(phi[idx]), r[idx] * np.sin(phi[idx])])
    breaks = (np.diff(idx) - 1 > max_gap) | (np.linalg.norm(np.diff(p, axis=0), axis=1) > jump)
    pieces = np.split(idx, np.flatnonzero(breaks) + 1)
    return [piece for piece in pieces if len(piece) >= min_points]


def fit_circle(points, sigma_r=None, origin=(0.0, 0.0)):
    P = np.asarray(points, dtype=float)
    n = len(P)
    if P.ndim != 2 or P.shape[1] != 2 or n < 3 or (sigma_r is None and n < 4):
        raise ValueError("need an (n, 2) array with enough points")
    # Start: the circle through three spread points (first, middle, last).
    a, b, c = P[0], P[n // 2], P[-1]
    M = 2 * np.array([b - a, c - a])
    if abs(np.linalg.det(M)) < 1e-12 * max(1.0, np.abs(P).max()) ** 2:
        raise ValueError("collinear points")
    centre0 = np.linalg.solve(M, [b @ b - a @ a, c @ c - a @ a])
    x0 = np.r_[centre0, np.linalg.norm(a - centre0)]
    sol = optimize.least_squares(lambda x: np.linalg.norm(P - x[:2], axis=1) - x[2], x0,
                                 xtol=1e-15, ftol=1e-15, gtol=1e-15)
    centre, rho = sol.x[:2], sol.x[2]
    u = (P - centre) / np.linalg.norm(P - centre, axis=1)[:, None]
    J = -np.column_stack([u, np.ones(n)])
    A = np.linalg.inv(J.T @ J)
    if not np.all(np.isfinite(A)) or np.linalg.cond(J.T @ J) > 1e12:
        raise ValueError("collinear points")
    if sigma_r is None:
        res = np.linalg.norm(P - centre, axis=1) - rho
        cov = A * (res @ res) / (n - 3)
    else:
        beam = (P - np.asarray(origin, float))
        beam /= np.linalg.norm(beam, axis=1)[:, None]
        w = (sigma_r * np.einsum("ij,ij->i", beam, u)) ** 2
        cov = A @ (J.T @ (w[:, None] * J)) @ A
    return centre, float(abs(rho)), (cov + cov.T) / 2
