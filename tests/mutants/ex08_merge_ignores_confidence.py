"""Mutant of ex08: the merge gate is the lesson's 9.21 whatever the confidence."""
# ruff: noqa: F821  (difference_d2 and fuse_gaussians are the notebook's own)
import numpy as np

TARGET = "merge_uses_its_confidence"
HINT = "use the confidence argument"


def merge_duplicates(means, covs, counts, confidence=0.99):
    mus = [np.asarray(m, dtype=float) for m in np.reshape(means, (-1, 2))]
    Sigmas = [np.asarray(S, dtype=float) for S in np.reshape(covs, (-1, 2, 2))]
    ns = [int(n) for n in np.reshape(counts, -1)]
    labels = np.arange(len(mus))
    while len(mus) > 1:
        d2, i, j = min((difference_d2(mus[i], Sigmas[i], mus[j], Sigmas[j]), i, j)
                       for i in range(len(mus)) for j in range(i + 1, len(mus)))
        if d2 > 9.21:
            break
        mus[i], Sigmas[i] = fuse_gaussians(mus[i], Sigmas[i], mus[j], Sigmas[j])
        ns[i] += ns[j]
        del mus[j], Sigmas[j], ns[j]
        labels[labels == j] = i
        labels[labels > j] -= 1
    return np.reshape(mus, (-1, 2)), np.reshape(Sigmas, (-1, 2, 2)), np.array(ns), labels
