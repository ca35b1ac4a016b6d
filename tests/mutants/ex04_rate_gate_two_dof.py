"""Mutant of ex04: the Monte Carlo gates with chi2_gate(confidence), the default 2 dof, whatever
the size of S (right for the 2 x 2 cases, wrong for the 3 x 3 one)."""
# ruff: noqa: F821  (mahalanobis2 and chi2_gate are the notebook's own)
import numpy as np

TARGET = "acceptance_rate_within_binomial_interval"
HINT = "with dof = S.shape[0] = 3, not the default 2"


def gate_acceptance_rate(S, confidence, n_samples, seed):
    if n_samples < 1:
        raise ValueError("n_samples must be >= 1")
    gate = chi2_gate(confidence)
    S = np.asarray(S, dtype=float)
    rng = np.random.default_rng(seed)
    y = rng.standard_normal((n_samples, len(S))) @ np.linalg.cholesky(S).T
    return float(np.mean(mahalanobis2(y, S) <= gate))
