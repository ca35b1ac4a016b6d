"""Correct ex05, written differently: its own Jacobians, written out inline, and the
covariance check by a pivoted LDL^T factorisation (scipy) instead of eigenvalues."""
import numpy as np
from scipy.linalg import ldl


def _covariance(M, name):
    M = np.asarray(M, dtype=float)
    scale = np.abs(M).max()
    if np.abs(M - M.T).max() > 1e-9 * scale:
        raise ValueError(f"{name} must be symmetric")
    _, D, _ = ldl(M)                      # Sylvester's law: D has M's inertia
    if np.linalg.eigvalsh(D).min() < -1e-12 * scale:
        raise ValueError(f"{name} has a negative variance in some direction")
    return M


def init_landmark(pose, z, R, pose_cov=None):
    x, y, th = map(float, pose)
    r, b = map(float, z)
    if r <= 0:
        raise ValueError("z[0]: range must be > 0")
    c, s = np.cos(th + b), np.sin(th + b)
    Gz = np.array([[c, -r * s], [s, r * c]])
    Sigma = Gz @ _covariance(R, "R") @ Gz.T
    if pose_cov is not None:
        Gx = np.array([[1, 0, -r * s], [0, 1, r * c]])
        Sigma += Gx @ _covariance(pose_cov, "pose_cov") @ Gx.T
    return np.array([x + r * c, y + r * s]), (Sigma + Sigma.T) / 2
