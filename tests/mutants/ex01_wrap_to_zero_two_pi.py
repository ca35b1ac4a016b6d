"""Mutant of ex01: angles wrapped into [0, 2 pi) instead of [-pi, pi)."""
import numpy as np

TARGET = "wrap_angle_values"
HINT = "subtract the whole number of turns"


def wrap_angle(a):
    wrapped = np.mod(np.asarray(a, dtype=float), 2.0 * np.pi)
    return wrapped[()] if wrapped.ndim == 0 else wrapped
