"""Mutant of ex05: propagates the lesson's sigma0^2 I (sigma0 = 1.5 m) through G_z where the
sensor noise R was meant."""
import numpy as np

from lmlib import LESSON_SIGMA0, inverse_jacobians, inverse_range_bearing

TARGET = "covariance_from_measurement_noise"
HINT = "you propagated sigma0^2 I through G_z"


def init_landmark(pose, z, R, pose_cov=None):
    G_x, G_z = inverse_jacobians(pose, z)
    Sigma = G_z @ (LESSON_SIGMA0**2 * np.eye(2)) @ G_z.T
    if pose_cov is not None:
        Sigma = Sigma + G_x @ np.asarray(pose_cov) @ G_x.T
    return inverse_range_bearing(pose, z), Sigma
