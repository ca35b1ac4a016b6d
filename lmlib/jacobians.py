r"""Jacobians of the range-bearing model and of its inverse.

These are the hand-simplified forms; chapter 4 derives each of them with
sympy, and ``tests/test_jacobians.py`` checks them against sympy and against
central finite differences.

With :math:`d_x = m_x - x`, :math:`d_y = m_y - y`, :math:`q = d_x^2 + d_y^2`,
:math:`r = \sqrt{q}`:

.. math::
    \mathbf{H} = \frac{\partial \mathbf{h}}{\partial \mathbf{m}} =
    \begin{bmatrix} d_x / r & d_y / r \\ -d_y / q & d_x / q \end{bmatrix}

and with :math:`\psi = \theta + \varphi` for the inverse model:

.. math::
    \mathbf{G}_x = \frac{\partial \mathbf{g}}{\partial \mathbf{x}} =
    \begin{bmatrix} 1 & 0 & -r\sin\psi \\ 0 & 1 & r\cos\psi \end{bmatrix},
    \qquad
    \mathbf{G}_z = \frac{\partial \mathbf{g}}{\partial \mathbf{z}} =
    \begin{bmatrix} \cos\psi & -r\sin\psi \\ \sin\psi & r\cos\psi \end{bmatrix}.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ._validation import as_measurement, as_point, as_pose


def landmark_jacobian(pose, landmark) -> np.ndarray:
    r"""Jacobian :math:`\mathbf{H} = \partial \mathbf{h} / \partial \mathbf{m}` at ``landmark``.

    Parameters
    ----------
    pose : array_like, shape (3,)
        Robot pose ``(x, y, theta)``.
    landmark : array_like, shape (2,)
        Linearisation point ``(m_x, m_y)``, usually the landmark's mean.

    Returns
    -------
    ndarray, shape (2, 2)
        Row 0: d range / d(m_x, m_y) (unitless); row 1: d bearing / d(m_x, m_y) (rad/m).

    Raises
    ------
    ValueError
        When the landmark is at the sensor (r = 0): both rows divide by r.
    """
    x = as_pose(pose)
    m = as_point(landmark)
    dx, dy = m[0] - x[0], m[1] - x[1]
    q = dx * dx + dy * dy
    if q == 0.0:
        raise ValueError("landmark must not coincide with the sensor position (r = 0): "
                         "H divides by r and r^2")
    return np.array(_H(dx, dy)).reshape(2, 2)


def _H(dx, dy):
    r"""The entries ``(h00, h01, h10, h11)`` of H from the offsets ``mu - (x, y)``; unchecked.

    The one home of H: :func:`landmark_jacobian`, the EKF update
    (:mod:`lmlib.ekf`), the innovations (:mod:`lmlib.association`) and the
    mappers call it, with Python floats or with arrays (one entry per landmark);
    the compiled kernel's copy is checked against it.  ``q = 0`` divides by zero:
    callers exclude a mean on the sensor first.
    """
    q = dx * dx + dy * dy
    r = math.sqrt(q) if isinstance(q, float) else np.sqrt(q)
    return dx / r, dy / r, -dy / q, dx / q


class InverseJacobians(NamedTuple):
    """The Jacobians of the inverse model; unpacks as ``G_x, G_z``."""

    G_x: np.ndarray
    """d g / d(x, y, theta), shape (2, 3)."""
    G_z: np.ndarray
    """d g / d(r, phi), shape (2, 2)."""


def inverse_jacobians(pose, z) -> InverseJacobians:
    r"""Jacobians of the inverse model :math:`\mathbf{m} = \mathbf{g}(\mathbf{x}, \mathbf{z})`.

    Parameters
    ----------
    pose : array_like, shape (3,)
        Robot pose ``(x, y, theta)``.
    z : array_like, shape (2,)
        Measurement ``(r, bearing)``.

    Returns
    -------
    G_x : ndarray, shape (2, 3)
        :math:`\partial \mathbf{g} / \partial (x, y, \theta)`.
    G_z : ndarray, shape (2, 2)
        :math:`\partial \mathbf{g} / \partial (r, \varphi)`.
    """
    x = as_pose(pose)
    r, phi = as_measurement(z)
    return _inverse_jacobians(float(x[2]), float(r), float(phi))


def _inverse_jacobians(theta: float, r: float, phi: float) -> InverseJacobians:
    """G_x and G_z on checked floats: the one home of both (the robust mapper and
    :func:`lmlib.initialization.init_landmark` call it)."""
    c, s = math.cos(theta + phi), math.sin(theta + phi)
    G_x = np.array([[1.0, 0.0, -r * s], [0.0, 1.0, r * c]])
    G_z = np.array([[c, -r * s], [s, r * c]])
    return InverseJacobians(G_x, G_z)
