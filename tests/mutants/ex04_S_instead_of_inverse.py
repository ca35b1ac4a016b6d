"""Mutant of ex04: d^2 multiplies by S instead of S^-1."""
import numpy as np

TARGET = "d2_worked_example"
HINT = "(S itself, not S^-1, is the argument)"


def mahalanobis2(y, S):
    y, S = np.asarray(y, dtype=float), np.asarray(S, dtype=float)
    if y.ndim == 1:
        return float(y @ S @ y)
    if S.ndim == 2:
        return np.einsum("ni,ij,nj->n", y, S, y)
    return np.einsum("ni,nij,nj->n", y, S, y)
