"""Mutant of ex05: the pose covariance is accepted but never used."""
from lmlib import inverse_jacobians, inverse_range_bearing

TARGET = "covariance_with_pose_uncertainty"
HINT = "the pose term is missing"


def init_landmark(pose, z, R, pose_cov=None):
    _, G_z = inverse_jacobians(pose, z)
    return inverse_range_bearing(pose, z), G_z @ R @ G_z.T
