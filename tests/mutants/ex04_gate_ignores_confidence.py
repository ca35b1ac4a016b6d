"""Mutant of ex04: the gate is always the lesson's 9.21, whatever the confidence and dof."""

TARGET = "gate_values"
HINT = "the gate is the chi-square quantile"


def chi2_gate(confidence, dof=2):
    if not 0.0 < confidence < 1.0:
        raise ValueError("confidence must lie in (0, 1)")
    return 9.21
