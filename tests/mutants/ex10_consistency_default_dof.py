"""Mutant of ex10: consistency_test ignores its dof and tests against chi-square(2)."""
# ruff: noqa: F821
import numpy as np

TARGET = "consistency_verdicts"
HINT = "use the dof argument"


def consistency_test(values, dof=2, confidence=0.95):
    values = np.asarray(values, dtype=float).reshape(-1)
    if len(values) == 0:
        raise ValueError("no values")
    return Band(float(np.mean(values)), *mean_band(len(values), 2, confidence))
