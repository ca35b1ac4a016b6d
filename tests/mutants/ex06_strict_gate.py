"""Mutant of ex06: a strict gate, d2 < gate: a measurement whose d^2 equals the gate is refused."""
import numpy as np

from lmlib import wrap_angle

TARGET = "gate_is_inclusive"
HINT = "the gate is inclusive: accept when d2 <= gate"


def associate(pose, z, means, covs, R, gate):
    pose, z, R = (np.asarray(v, dtype=float) for v in (pose, z, R))
    means = np.asarray(means, dtype=float).reshape(-1, 2)
    covs = np.asarray(covs, dtype=float).reshape(-1, 2, 2)
    if len(covs) != len(means):
        raise ValueError("covs must hold one 2x2 matrix per mean")
    best, best_d2 = -1, float("inf")
    for i, (mu, Sigma) in enumerate(zip(means, covs)):
        dx, dy = mu[0] - pose[0], mu[1] - pose[1]
        q = dx * dx + dy * dy
        r = np.sqrt(q)
        H = np.array([[dx / r, dy / r], [-dy / q, dx / q]])
        y = np.array([z[0] - r, wrap_angle(z[1] - np.arctan2(dy, dx) + pose[2])])
        d2 = float(y @ np.linalg.solve(H @ Sigma @ H.T + R, y))
        if d2 < best_d2:
            best, best_d2 = i, d2
    return (best if best_d2 < gate else -1), best_d2
