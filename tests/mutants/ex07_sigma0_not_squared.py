"""Mutant of ex07: a new landmark's covariance is sigma0 I, not sigma0^2 I."""
import numpy as np

from lmlib import LandmarkMap, associate, ekf_update, inverse_range_bearing

TARGET = "lesson_world_map_agrees_with_lmlib"
HINT = "a new landmark starts with covariance sigma0^2 I"


def map_landmarks(poses, measurements, R, gate=9.21, sigma0=1.5):
    means, covs, counts, associations = [], [], [], []
    for pose, scan in zip(np.asarray(poses, dtype=float), measurements):
        chosen = []
        for z in np.asarray(scan, dtype=float).reshape(-1, 2):
            i, _ = associate(pose, z, np.reshape(means, (-1, 2)), np.reshape(covs, (-1, 2, 2)),
                             R, gate)
            if i >= 0:
                means[i], covs[i], _, _ = ekf_update(means[i], covs[i], pose, z, R)
                counts[i] += 1
            else:
                i = len(means)
                means.append(inverse_range_bearing(pose, z))
                covs.append(sigma0 * np.eye(2))
                counts.append(1)
            chosen.append(i)
        associations.append(np.array(chosen, dtype=int))
    return LandmarkMap(np.reshape(means, (-1, 2)), np.reshape(covs, (-1, 2, 2)),
                       np.array(counts), associations)
