"""Mutant of ex08: merge_duplicates adds the counts into the caller's array, ``ns[i] += ns[j]``
on ``ns = np.asarray(counts)``: the result is right, but the lesson's map that was passed in now
has counts [..., 4, 1] instead of [..., 3, 1] (20/20 before the grader compared arguments)."""
# ruff: noqa: F821  (difference_d2, fuse_gaussians and chi2_gate are the notebook's own)
import numpy as np

TARGET = "merge_lesson_map"
HINT = "your function changed its argument `counts` in place"


def merge_duplicates(means, covs, counts, confidence=0.99):
    gate = chi2_gate(confidence, 2)
    mus = [np.asarray(m, dtype=float) for m in np.reshape(means, (-1, 2))]
    Sigmas = [np.asarray(S, dtype=float) for S in np.reshape(covs, (-1, 2, 2))]
    ns = np.asarray(counts)
    labels = np.arange(len(mus))
    while len(mus) > 1:
        d2, i, j = min((difference_d2(mus[i], Sigmas[i], mus[j], Sigmas[j]), i, j)
                       for i in range(len(mus)) for j in range(i + 1, len(mus)))
        if d2 > gate:
            break
        mus[i], Sigmas[i] = fuse_gaussians(mus[i], Sigmas[i], mus[j], Sigmas[j])
        ns[i] += ns[j]
        ns = np.delete(ns, j)
        del mus[j], Sigmas[j]
        labels[labels == j] = i
        labels[labels > j] -= 1
    return np.reshape(mus, (-1, 2)), np.reshape(Sigmas, (-1, 2, 2)), np.array(ns), labels
