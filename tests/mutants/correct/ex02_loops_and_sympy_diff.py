"""Correct ex02, written differently: Jacobians element by element, sympy.diff row by row."""
import math

import numpy as np
import sympy


def landmark_jacobian(pose, landmark):
    dx = float(landmark[0]) - float(pose[0])
    dy = float(landmark[1]) - float(pose[1])
    r2 = dx**2 + dy**2
    if r2 <= 0.0:
        raise ValueError("landmark: at the sensor, r = 0")
    r = math.sqrt(r2)
    H = np.zeros((2, 2))
    H[0, 0], H[0, 1] = dx / r, dy / r
    H[1, 0], H[1, 1] = -dy / r2, dx / r2
    return H


def inverse_jacobians(pose, z):
    r, phi = float(z[0]), float(z[1])
    if r <= 0:
        raise ValueError("z: the range must be positive")
    psi = float(pose[2]) + phi
    G_z = np.array([[math.cos(psi), -r * math.sin(psi)], [math.sin(psi), r * math.cos(psi)]])
    G_x = np.hstack([np.eye(2), G_z[:, 1:2]])
    return G_x, G_z


def derive_landmark_jacobian():
    x, y, theta = sympy.symbols("x y theta")
    m_x, m_y = sympy.symbols("m_x m_y")
    r = sympy.sqrt((m_x - x) ** 2 + (m_y - y) ** 2)
    b = sympy.atan2(m_y - y, m_x - x) - theta
    return sympy.Matrix([[sympy.diff(r, m_x), sympy.diff(r, m_y)],
                         [sympy.diff(b, m_x), sympy.diff(b, m_y)]])
