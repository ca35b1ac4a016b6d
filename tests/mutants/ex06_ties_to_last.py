"""Mutant of ex06: in the loop a later landmark replaces the best on equal d^2 (ties go to the last)."""
import numpy as np

from lmlib import ekf_update

TARGET = "ties_go_to_the_lowest_index"
HINT = "np.argmin returns the first minimum"


def associate(pose, z, means, covs, R, gate):
    means, covs = np.asarray(means, dtype=float), np.asarray(covs, dtype=float)
    if len(means) == 0:
        return -1, float("inf")
    best, best_d2 = -1, float("inf")
    for i, (mu, Sigma) in enumerate(zip(means, covs)):
        _, _, y, S = ekf_update(mu, Sigma, pose, z, R)
        d2 = float(y @ np.linalg.solve(S, y))
        if d2 <= best_d2:
            best, best_d2 = i, d2
    return (best if best_d2 <= gate else -1), best_d2
