"""Mutant of ex06: picks the landmark nearest in metres to the inverse projection, then gates it."""
import numpy as np

from lmlib import ekf_update, inverse_range_bearing

TARGET = "nearest_in_mahalanobis_not_euclidean"
HINT = "choose by d^2, which weighs the distance by each landmark's own S"


def associate(pose, z, means, covs, R, gate):
    means, covs = np.asarray(means, dtype=float), np.asarray(covs, dtype=float)
    if len(means) == 0:
        return -1, float("inf")
    p = inverse_range_bearing(pose, z)
    best = int(np.argmin(np.linalg.norm(means - p, axis=1)))
    _, _, y, S = ekf_update(means[best], covs[best], pose, z, R)
    d2 = float(y @ np.linalg.solve(S, y))
    return (best if d2 <= gate else -1), d2
