"""Mutant of ex05: the propagation is written G_z^T R G_z instead of G_z R G_z^T."""
import numpy as np

from lmlib import inverse_jacobians, inverse_range_bearing

TARGET = "covariance_from_measurement_noise"
HINT = "the Jacobian is on the wrong side"


def init_landmark(pose, z, R, pose_cov=None):
    G_x, G_z = inverse_jacobians(pose, z)
    Sigma = G_z.T @ np.asarray(R) @ G_z
    if pose_cov is not None:
        Sigma = Sigma + G_x @ np.asarray(pose_cov) @ G_x.T
    return inverse_range_bearing(pose, z), Sigma
