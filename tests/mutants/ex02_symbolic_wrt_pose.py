"""Mutant of ex02: the sympy Jacobian is taken with respect to the robot's (x, y), not the landmark's."""
import sympy as sp

TARGET = "symbolic_jacobian_values"
HINT = "differentiate [r, bearing] with respect to (m_x, m_y)"


def derive_landmark_jacobian():
    x, y, theta, m_x, m_y = sp.symbols("x y theta m_x m_y", real=True)
    h = sp.Matrix([sp.sqrt((m_x - x) ** 2 + (m_y - y) ** 2), sp.atan2(m_y - y, m_x - x) - theta])
    return h.jacobian([x, y])
