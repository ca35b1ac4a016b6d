"""Mutant of ex10: the residual is h - z (predicted minus measured)."""
# ruff: noqa: F821
TARGET = "residual_worked_example"
HINT = "not h - z"

_residuals_solution = residuals


def residuals(poses, scans, landmarks, ids):
    e, r = _residuals_solution(poses, scans, landmarks, ids)
    return -e, r
