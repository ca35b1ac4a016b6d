"""Mutant of ex07: its own association with a strict gate, d2 < gate: a re-sighting whose d^2
equals the gate starts a new landmark."""
import numpy as np

from lmlib import LandmarkMap, ekf_update, inverse_range_bearing, wrap_angle

TARGET = "gate_is_inclusive"
HINT = "the gate is inclusive: update when d2 <= gate"


def _nearest(pose, z, means, covs, R):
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
    return best, best_d2


def map_landmarks(poses, measurements, R, gate=9.21, sigma0=1.5):
    R = np.asarray(R, dtype=float)
    means, covs, counts, associations = [], [], [], []
    for pose, scan in zip(np.asarray(poses, dtype=float), measurements):
        chosen = []
        for z in np.asarray(scan, dtype=float).reshape(-1, 2):
            i, d2 = _nearest(pose, z, means, covs, R)
            if i >= 0 and d2 < gate:
                means[i], covs[i], _, _ = ekf_update(means[i], covs[i], pose, z, R)
                counts[i] += 1
            else:
                i = len(means)
                means.append(inverse_range_bearing(pose, z))
                covs.append(sigma0**2 * np.eye(2))
                counts.append(1)
            chosen.append(i)
        associations.append(np.array(chosen, dtype=int))
    return LandmarkMap(np.reshape(means, (-1, 2)), np.reshape(covs, (-1, 2, 2)),
                       np.array(counts), associations)
