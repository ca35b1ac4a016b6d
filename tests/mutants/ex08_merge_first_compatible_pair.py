"""Mutant of ex08: merges the first compatible pair found, not the closest one, and keeps the
surviving landmark's count instead of summing the two."""
# ruff: noqa: F821  (difference_d2, fuse_gaussians and chi2_gate are the notebook's own)
import numpy as np

TARGET = "merge_lesson_map"
HINT = "a merged landmark's count is the sum of its members' counts"


def merge_duplicates(means, covs, counts, confidence=0.99):
    gate = chi2_gate(confidence, 2)
    mus = [np.asarray(m, dtype=float) for m in np.reshape(means, (-1, 2))]
    Sigmas = [np.asarray(S, dtype=float) for S in np.reshape(covs, (-1, 2, 2))]
    ns = [int(n) for n in np.reshape(counts, -1)]
    labels = np.arange(len(mus))
    merged = True
    while merged:
        merged = False
        for i in range(len(mus)):
            for j in range(i + 1, len(mus)):
                if difference_d2(mus[i], Sigmas[i], mus[j], Sigmas[j]) <= gate:
                    mus[i], Sigmas[i] = fuse_gaussians(mus[i], Sigmas[i], mus[j], Sigmas[j])
                    del mus[j], Sigmas[j], ns[j]
                    labels[labels == j] = i
                    labels[labels > j] -= 1
                    merged = True
                    break
            if merged:
                break
    return np.reshape(mus, (-1, 2)), np.reshape(Sigmas, (-1, 2, 2)), np.array(ns), labels
