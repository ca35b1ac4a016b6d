"""Mutant of ex08: the difference test uses Sigma_a alone instead of Sigma_a + Sigma_b."""
import numpy as np

TARGET = "difference_d2_values"
HINT = "mu_a - mu_b ~ N(0, Sigma_a + Sigma_b)"


def difference_d2(mu_a, Sigma_a, mu_b, Sigma_b):
    e = np.asarray(mu_a, dtype=float) - np.asarray(mu_b, dtype=float)
    return float(e @ np.linalg.solve(np.asarray(Sigma_a, dtype=float), e))
