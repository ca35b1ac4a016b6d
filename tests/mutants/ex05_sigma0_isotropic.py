"""Mutant of ex05: the lesson's constant covariance sigma0^2 I instead of the propagated one."""
import numpy as np

from lmlib import inverse_range_bearing

TARGET = "covariance_from_measurement_noise"
HINT = "Sigma is the lesson's constant sigma0^2 I"


def init_landmark(pose, z, R, pose_cov=None):
    return inverse_range_bearing(pose, z), 1.5**2 * np.eye(2)
