"""Correct ex06, written differently: the lesson's loop over landmarks, via lmlib.ekf_update."""
import numpy as np

from lmlib import ekf_update


def associate(pose, z, means, covs, R, gate):
    if len(means) != len(covs):
        raise ValueError("covs: one covariance per mean")
    best, best_d2 = -1, np.inf
    for i in range(len(means)):
        _, _, y, S = ekf_update(means[i], covs[i], pose, z, R)
        d2 = float(y @ np.linalg.inv(S) @ y)
        if d2 < best_d2:
            best, best_d2 = i, d2
    return (best if best_d2 <= gate else -1), best_d2
