"""Correct ex05, written differently: its own Jacobians, written out inline."""
import numpy as np


def init_landmark(pose, z, R, pose_cov=None):
    x, y, th = map(float, pose)
    r, b = map(float, z)
    if r <= 0:
        raise ValueError("z[0]: range must be > 0")
    c, s = np.cos(th + b), np.sin(th + b)
    Gz = np.array([[c, -r * s], [s, r * c]])
    Sigma = Gz @ np.asarray(R, dtype=float) @ Gz.T
    if pose_cov is not None:
        Gx = np.array([[1, 0, -r * s], [0, 1, r * c]])
        Sigma += Gx @ np.asarray(pose_cov, dtype=float) @ Gx.T
    return np.array([x + r * c, y + r * s]), (Sigma + Sigma.T) / 2
