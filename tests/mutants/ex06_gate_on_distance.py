"""Mutant of ex06: compares the distance d (not d^2) with the gate, so the gate is far too wide."""
import numpy as np

from lmlib import ekf_update

TARGET = "gate_boundary"
HINT = "accept when d2 <= gate"


def associate(pose, z, means, covs, R, gate):
    means, covs = np.asarray(means, dtype=float), np.asarray(covs, dtype=float)
    if len(means) == 0:
        return -1, float("inf")
    d2 = []
    for mu, Sigma in zip(means, covs):
        _, _, y, S = ekf_update(mu, Sigma, pose, z, R)
        d2.append(float(y @ np.linalg.solve(S, y)))
    best = int(np.argmin(d2))
    return (best if np.sqrt(d2[best]) <= gate else -1), d2[best]
