"""Mutant of ex05: the right covariance with its smallest principal variance negated.  For an
elongated Sigma that is a tiny change in Frobenius norm (a loose comparison would let it
through), but it is not a covariance: its smallest eigenvalue is negative."""
import numpy as np

from lmlib import inverse_jacobians, inverse_range_bearing

TARGET = "covariance_is_a_covariance"
HINT = "has no direction of negative variance"


def init_landmark(pose, z, R, pose_cov=None):
    G_x, G_z = inverse_jacobians(pose, z)
    Sigma = G_z @ np.asarray(R, dtype=float) @ G_z.T
    if pose_cov is not None:
        Sigma = Sigma + G_x @ np.asarray(pose_cov, dtype=float) @ G_x.T
    w, V = np.linalg.eigh(0.5 * (Sigma + Sigma.T))
    if w[1] > 1000.0 * w[0]:                  # only when elongated: a loose test cannot see it
        w[0] = -w[0]
    return inverse_range_bearing(pose, z), (V * w) @ V.T
