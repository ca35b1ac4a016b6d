"""Mutant of ex08: fusion averages the two means and covariances instead of adding information."""
import numpy as np

TARGET = "fuse_matches_information_form"
HINT = "information form: Sigma = (Sa^-1 + Sb^-1)^-1"


def fuse_gaussians(mu_a, Sigma_a, mu_b, Sigma_b):
    mu = 0.5 * (np.asarray(mu_a, dtype=float) + np.asarray(mu_b, dtype=float))
    return mu, 0.25 * (np.asarray(Sigma_a, dtype=float) + np.asarray(Sigma_b, dtype=float))
