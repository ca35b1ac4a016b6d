"""Correct ex04, written differently: eigendecomposition checks, multivariate_normal sampling."""
import numpy as np
from scipy.stats import chi2


def mahalanobis2(y, S):
    y, S = np.asarray(y, dtype=float), np.asarray(S, dtype=float)
    if np.any(np.linalg.eigvalsh(S) <= 0):
        raise ValueError("S is not positive-definite")
    if y.ndim == 1:
        return float(y @ np.linalg.solve(S, y))
    if S.ndim == 2:
        return np.einsum("ij,ij->i", y, np.linalg.solve(S, y.T).T)
    return np.array([v @ np.linalg.solve(s, v) for v, s in zip(y, S)])


def chi2_gate(confidence, dof=2):
    if not (0 < confidence < 1):
        raise ValueError("confidence outside (0, 1)")
    return chi2.ppf(confidence, df=dof)


def gate_acceptance_rate(S, confidence, n_samples, seed):
    if n_samples < 1:
        raise ValueError("n_samples < 1")
    S = np.asarray(S, dtype=float)
    rng = np.random.default_rng(seed)
    ys = rng.multivariate_normal(np.zeros(len(S)), S, size=n_samples)
    accepted = np.count_nonzero(mahalanobis2(ys, S) <= chi2_gate(confidence, len(S)))
    return accepted / n_samples
