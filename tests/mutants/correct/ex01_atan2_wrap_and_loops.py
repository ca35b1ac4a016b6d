"""A correct ex01 written another way: wrap by atan2(sin, cos), moved from +pi to -pi at the
boundary (atan2 alone gives (-pi, pi]), a Python loop over landmarks, and a rotation matrix
for the inverse."""
import math

import numpy as np


def wrap_angle(a):
    arr = np.asarray(a, dtype=float)
    out = np.arctan2(np.sin(arr), np.cos(arr))
    out = np.where(out >= np.pi, out - 2.0 * np.pi, out)     # [-pi, pi): +pi is -pi
    return float(out) if out.ndim == 0 else out


def _one(pose, m):
    dx, dy = m[0] - pose[0], m[1] - pose[1]
    r = math.sqrt(dx * dx + dy * dy)
    if r == 0.0:
        raise ValueError("landmark coincides with the sensor")
    return [r, float(wrap_angle(math.atan2(dy, dx) - pose[2]))]


def range_bearing(pose, landmark):
    pose = [float(v) for v in pose]
    m = np.asarray(landmark, dtype=float)
    if m.ndim == 1:
        return np.array(_one(pose, m))
    return np.array([_one(pose, row) for row in m]).reshape(len(m), 2)


def inverse_range_bearing(pose, z):
    x, y, theta = (float(v) for v in pose)
    r, phi = (float(v) for v in z)
    if r <= 0.0:
        raise ValueError("z[0] (the range) must be positive")
    c, s = math.cos(theta), math.sin(theta)
    rotation = np.array([[c, -s], [s, c]])
    return np.array([x, y]) + rotation @ np.array([r * math.cos(phi), r * math.sin(phi)])
