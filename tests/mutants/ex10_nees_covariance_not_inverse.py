"""Mutant of ex10: the NEES multiplies by Sigma instead of Sigma^-1."""
import numpy as np

TARGET = "nees_random_correlated"
HINT = "(Sigma^-1, not Sigma)"


def nees(means, covs, truth):
    err = np.asarray(means, dtype=float) - np.asarray(truth, dtype=float)
    return np.einsum("ni,nij,nj->n", err, np.asarray(covs, dtype=float), err)
