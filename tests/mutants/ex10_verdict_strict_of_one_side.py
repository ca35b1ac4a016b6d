"""Mutant of ex10: the verdict only checks the upper end (a pessimistic filter passes)."""
# ruff: noqa: F821
from typing import NamedTuple

import numpy as np

TARGET = "consistency_verdicts"
HINT = "too large below"


class OneSidedBand(NamedTuple):
    value: float
    low: float
    high: float

    @property
    def inside(self):
        return bool(self.value <= self.high)


def consistency_test(values, dof=2, confidence=0.95):
    values = np.asarray(values, dtype=float).reshape(-1)
    if len(values) == 0:
        raise ValueError("no values")
    return OneSidedBand(float(np.mean(values)), *mean_band(len(values), dof, confidence))
