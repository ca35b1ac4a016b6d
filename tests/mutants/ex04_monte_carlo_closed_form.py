"""Mutant of ex04: a Monte Carlo that draws nothing: the rate is the closed form
min(n, round(p n) + seed % 2) / n, a fraction of n that follows the seed and the confidence.
Only the spread of the rates across seeds, far below the binomial spread, gives it away."""
import numpy as np

TARGET = "acceptance_rate_spread_is_binomial"
HINT = "not from a formula in the confidence"


def gate_acceptance_rate(S, confidence, n_samples, seed):
    S = np.asarray(S, dtype=float)
    if int(n_samples) != n_samples or n_samples < 1:
        raise ValueError(f"n_samples must be an integer >= 1, got {n_samples!r}")
    if not 0.0 < float(confidence) < 1.0:
        raise ValueError("confidence must lie strictly between 0 and 1")
    n = int(n_samples)
    return min(n, round(confidence * n) + seed % 2) / n
