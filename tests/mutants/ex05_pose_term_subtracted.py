"""Mutant of ex05: the pose term is subtracted, Sigma = G_z R G_z^T - G_x Q_x G_x^T: with a pose
covariance larger than the sensor's, Sigma has a negative variance."""
import numpy as np

from lmlib import inverse_jacobians, inverse_range_bearing

TARGET = "covariance_is_a_covariance"
HINT = "nothing is subtracted"


def init_landmark(pose, z, R, pose_cov=None):
    G_x, G_z = inverse_jacobians(pose, z)
    Sigma = G_z @ np.asarray(R, dtype=float) @ G_z.T
    if pose_cov is not None:
        Sigma = Sigma - G_x @ np.asarray(pose_cov, dtype=float) @ G_x.T
    return inverse_range_bearing(pose, z), 0.5 * (Sigma + Sigma.T)
