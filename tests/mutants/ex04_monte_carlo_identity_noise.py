"""Mutant of ex04: the simulated innovations are standard normal, not N(0, S)."""
# ruff: noqa: F821  (mahalanobis2 and chi2_gate are the notebook's own, defined in its other cells)
import numpy as np

TARGET = "acceptance_rate_within_binomial_interval"
HINT = "draw y ~ N(0, S) (not N(0, I))"


def gate_acceptance_rate(S, confidence, n_samples, seed):
    S = np.asarray(S, dtype=float)
    if n_samples < 1:
        raise ValueError("n_samples must be >= 1")
    rng = np.random.default_rng(seed)
    y = rng.standard_normal((n_samples, len(S)))
    return float(np.mean(mahalanobis2(y, S) <= chi2_gate(confidence, len(S))))
