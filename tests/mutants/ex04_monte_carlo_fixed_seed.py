"""Mutant of ex04: the Monte Carlo uses a fixed seed and a fixed 10000 samples, ignoring its arguments."""
# ruff: noqa: F821  (mahalanobis2 and chi2_gate are the notebook's own, defined in its other cells)
import numpy as np

TARGET = "acceptance_rate_follows_the_seed"
HINT = "seed the generator with the seed argument"


def gate_acceptance_rate(S, confidence, n_samples, seed):
    S = np.asarray(S, dtype=float)
    rng = np.random.default_rng(0)
    y = rng.multivariate_normal(np.zeros(len(S)), S, size=10000)
    return float(np.mean(mahalanobis2(y, S) <= chi2_gate(confidence, len(S))))
