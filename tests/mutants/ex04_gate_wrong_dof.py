"""Mutant of ex04: the gate ignores dof and always uses 2 degrees of freedom."""
import numpy as np

TARGET = "gate_values"
HINT = "use dof, do not assume 2"


def chi2_gate(confidence, dof=2):
    if not 0.0 < confidence < 1.0:
        raise ValueError("confidence must lie in (0, 1)")
    return float(-2.0 * np.log(1.0 - confidence))
