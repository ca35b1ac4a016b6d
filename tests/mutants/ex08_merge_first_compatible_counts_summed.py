"""Mutant of ex08: merges the first compatible pair found (in index order), not the closest
one; counts are summed correctly, so only the merge order is wrong."""
# ruff: noqa: F821  (difference_d2, fuse_gaussians and chi2_gate are the notebook's own)
import numpy as np

TARGET = "merge_closest_pair_first"
HINT = "merge the pair with the smallest d^2 first"


def merge_duplicates(means, covs, counts, confidence=0.99):
    gate = chi2_gate(confidence, 2)
    mus = [np.asarray(m, dtype=float) for m in np.reshape(means, (-1, 2))]
    Sigmas = [np.asarray(S, dtype=float) for S in np.reshape(covs, (-1, 2, 2))]
    ns = [int(n) for n in np.reshape(counts, -1)]
    labels = np.arange(len(mus))
    merged = True
    while merged:
        merged = False
        pairs = ((i, j) for i in range(len(mus)) for j in range(i + 1, len(mus)))
        for i, j in pairs:
            if difference_d2(mus[i], Sigmas[i], mus[j], Sigmas[j]) <= gate:
                mus[i], Sigmas[i] = fuse_gaussians(mus[i], Sigmas[i], mus[j], Sigmas[j])
                ns[i] += ns[j]
                del mus[j], Sigmas[j], ns[j]
                labels[labels == j] = i
                labels[labels > j] -= 1
                merged = True
                break
    return (np.reshape(mus, (-1, 2)), np.reshape(Sigmas, (-1, 2, 2)),
            np.array(ns, dtype=np.int64), labels)
