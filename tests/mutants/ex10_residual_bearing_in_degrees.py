"""Mutant of ex10: the bearing residual is converted to degrees."""
# ruff: noqa: F821
import numpy as np

TARGET = "residuals_of_random_scans"
HINT = "the bearing residual must be in radians"

_residuals_solution = residuals


def residuals(poses, scans, landmarks, ids):
    e, r = _residuals_solution(poses, scans, landmarks, ids)
    return np.column_stack([e[:, 0], np.degrees(e[:, 1])]), r
