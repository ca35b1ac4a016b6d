"""Mutant of ex07: every measurement of a scan is associated against the map as it was before
the scan (updates and new landmarks applied afterwards), not the lesson's immediate greedy order."""
import numpy as np

from lmlib import LandmarkMap, associate, ekf_update, inverse_range_bearing

TARGET = "random_worlds"
HINT = "each one is associated against the map as updated by the measurements before it"


def map_landmarks(poses, measurements, R, gate=9.21, sigma0=1.5):
    means, covs, counts, associations = [], [], [], []
    for pose, scan in zip(np.asarray(poses, dtype=float), measurements):
        scan = np.asarray(scan, dtype=float).reshape(-1, 2)
        frozen_m, frozen_c = np.reshape(means, (-1, 2)), np.reshape(covs, (-1, 2, 2))
        picks = [associate(pose, z, frozen_m, frozen_c, R, gate)[0] for z in scan]
        chosen = []
        for z, i in zip(scan, picks):
            if i >= 0:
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
