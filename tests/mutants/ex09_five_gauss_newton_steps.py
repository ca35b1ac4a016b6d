"""Mutant of ex09: a fixed number of Gauss-Newton steps (5, "a handful"), no stopping rule: on
short arcs the centre is still 0.14 m off after 5 steps (the tests' arcs need 7 to 40)."""
import numpy as np

TARGET = "minimises_the_geometric_distances"
HINT = "iterate until the step is below 1e-12 m"


def fit_circle(points, sigma_r=None, origin=(0.0, 0.0)):
    """Geometric least-squares circle through points, with the covariance of (c_x, c_y, rho).

    Returns
    -------
    centre : ndarray, shape (2,)
    radius : float
    cov : ndarray, shape (3, 3)
    """
    P = np.asarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] != 2:
        raise ValueError(f"points must have shape (n, 2), got {P.shape}")
    n = len(P)
    if n < 3 or (sigma_r is None and n < 4):
        raise ValueError(f"need at least {3 if sigma_r is not None else 4} points, got {n}")
    # Algebraic (Kasa) start, on centred points.
    mean = P.mean(axis=0)
    Q = P - mean
    A = np.column_stack([Q, np.ones(n)])
    (D, E, F), _, rank, _ = np.linalg.lstsq(A, -(Q**2).sum(axis=1), rcond=None)
    c = np.array([-D / 2, -E / 2])
    rho2 = c @ c - F
    if rank < 3 or not rho2 > 0:
        raise ValueError("the points are collinear: no circle is determined")
    c, rho = c + mean, np.sqrt(rho2)
    # Gauss-Newton on the geometric residuals, until the step is below 1e-12 m (at most 100).
    for _ in range(5):
        diff = P - c
        dist = np.linalg.norm(diff, axis=1)
        J = np.column_stack([-diff / dist[:, None], -np.ones(n)])
        step = np.linalg.lstsq(J, -(dist - rho), rcond=None)[0]
        c, rho = c + step[:2], rho + step[2]
    diff = P - c
    dist = np.linalg.norm(diff, axis=1)
    U = diff / dist[:, None]
    J = np.column_stack([-U, -np.ones(n)])
    JtJ = J.T @ J
    if np.linalg.cond(JtJ) > 1e12:
        raise ValueError("the points are (nearly) collinear: no circle is determined")
    JtJ_inv = np.linalg.inv(JtJ)
    e = dist - rho
    if sigma_r is None:
        cov = (e @ e) / (n - 3) * JtJ_inv
    else:
        B = P - np.asarray(origin, dtype=float)
        B = B / np.linalg.norm(B, axis=1)[:, None]
        v = sigma_r**2 * np.sum(B * U, axis=1) ** 2
        cov = JtJ_inv @ (J.T * v) @ J @ JtJ_inv
    return c, float(abs(rho)), 0.5 * (cov + cov.T)
    # END SOLUTION
