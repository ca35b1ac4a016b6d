"""Mutant of ex05: R and pose_cov are propagated without a check: an R with a negative variance
comes back as a Sigma (which may even look plausible) instead of a ValueError."""
import numpy as np

from lmlib import inverse_jacobians, inverse_range_bearing

TARGET = "rejects_a_covariance_with_a_negative_variance"
HINT = "check that R (and pose_cov) is symmetric with no eigenvalue below 0"


def init_landmark(pose, z, R, pose_cov=None):
    G_x, G_z = inverse_jacobians(pose, z)
    Sigma = G_z @ np.asarray(R, dtype=float) @ G_z.T
    if pose_cov is not None:
        Sigma = Sigma + G_x @ np.asarray(pose_cov, dtype=float) @ G_x.T
    return inverse_range_bearing(pose, z), 0.5 * (Sigma + Sigma.T)
