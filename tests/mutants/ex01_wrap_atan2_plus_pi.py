"""Mutant of ex01: wrap_angle by atan2(sin a, cos a), which gives (-pi, pi]: wrap_angle(pi) is
+pi, not -pi as the interval [-pi, pi) says."""
import numpy as np

TARGET = "wrap_angle_half_open_at_pi"
HINT = "atan2(sin a, cos a) gives (-pi, pi]"


def wrap_angle(a):
    out = np.arctan2(np.sin(np.asarray(a, dtype=float)), np.cos(np.asarray(a, dtype=float)))
    return out[()] if out.ndim == 0 else out
