"""Correct ex07, written differently: its own result class and preallocated arrays."""
import numpy as np

from lmlib import associate, ekf_update, inverse_range_bearing


class Result:
    def __init__(self, means, covs, counts, associations):
        self.means, self.covs, self.counts, self.associations = means, covs, counts, associations


def map_landmarks(poses, measurements, R, gate=9.21, sigma0=1.5):
    total = sum(len(s) for s in measurements)
    means, covs = np.zeros((total, 2)), np.zeros((total, 2, 2))
    counts = np.zeros(total, dtype=int)
    n, associations = 0, []
    for pose, scan in zip(poses, measurements):
        row = []
        for z in scan:
            i, _ = associate(pose, z, means[:n], covs[:n], R, gate)
            if i < 0:
                i = n
                means[i], covs[i] = inverse_range_bearing(pose, z), sigma0**2 * np.eye(2)
                n += 1
            else:
                means[i], covs[i], _, _ = ekf_update(means[i], covs[i], pose, z, R)
            counts[i] += 1
            row.append(i)
        associations.append(np.array(row, dtype=int))
    return Result(means[:n], covs[:n], counts[:n], associations)
