r"""The range-bearing sensor: its forward model h and its inverse g.

A robot at pose :math:`\mathbf{x} = (x, y, \theta)` sees a point landmark
:math:`\mathbf{m} = (m_x, m_y)` at range and bearing

.. math::
    \mathbf{h}(\mathbf{x}, \mathbf{m}) =
    \begin{bmatrix} \sqrt{(m_x - x)^2 + (m_y - y)^2} \\
    \operatorname{wrap}(\operatorname{atan2}(m_y - y,\, m_x - x) - \theta) \end{bmatrix},

and the inverse model puts a measured landmark back in the plane:

.. math::
    \mathbf{g}(\mathbf{x}, \mathbf{z}) =
    \begin{bmatrix} x + r\cos(\theta + \varphi) \\ y + r\sin(\theta + \varphi) \end{bmatrix}.
"""

from __future__ import annotations

import math

import numpy as np

from ._validation import as_float_array, as_measurement, as_pose
from .angles import wrap_angle


def _offsets(pose: np.ndarray, landmarks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return landmarks[..., 0] - pose[0], landmarks[..., 1] - pose[1]


def range_bearing(pose, landmark) -> np.ndarray:
    r"""Predicted measurement :math:`\mathbf{z} = \mathbf{h}(\mathbf{x}, \mathbf{m})`.

    Parameters
    ----------
    pose : array_like, shape (3,)
        Robot pose ``(x, y, theta)`` in metres, metres, radians.
    landmark : array_like, shape (2,) or (N, 2)
        Landmark position(s) ``(m_x, m_y)`` in metres.

    Returns
    -------
    ndarray, shape (2,) or (N, 2)
        ``(r, bearing)``: range in metres, bearing in radians in [-pi, pi),
        measured from the robot's heading, counter-clockwise positive.

    Raises
    ------
    ValueError
        On a wrong shape, a non-finite number, or a landmark exactly at the
        sensor (r = 0), where the bearing is undefined.
    """
    x = as_pose(pose)
    m = as_float_array(landmark, "landmark")
    shape = (None, 2) if m.ndim == 2 else (2,)
    m = as_float_array(landmark, "landmark", shape)
    dx, dy = _offsets(x, m)
    r = np.hypot(dx, dy)
    if np.any(r == 0.0):
        raise ValueError(
            "landmark must not coincide with the sensor position (r = 0): "
            "its bearing is undefined there"
        )
    bearing = wrap_angle(np.arctan2(dy, dx) - x[2])
    return np.stack([r, bearing], axis=-1)


def inverse_range_bearing(pose, z) -> np.ndarray:
    r"""Landmark position :math:`\mathbf{m} = \mathbf{g}(\mathbf{x}, \mathbf{z})` from one measurement.

    Parameters
    ----------
    pose : array_like, shape (3,)
        Robot pose ``(x, y, theta)``.
    z : array_like, shape (2,)
        Measurement ``(r, bearing)``, r > 0 in metres, bearing in radians.

    Returns
    -------
    ndarray, shape (2,)
        ``(m_x, m_y)`` in the world frame, metres.
    """
    x = as_pose(pose)
    r, phi = as_measurement(z)
    return np.array(_inverse(float(x[0]), float(x[1]), float(x[2]), float(r), float(phi)))


def _inverse(x, y, theta, r, phi):
    """g(x, z) on checked input, Python floats or arrays: the one home of the inverse model.

    :func:`inverse_range_bearing`, the mappers and the initialisation call it; the
    compiled kernel's copy is checked against it.  ``math.cos`` on a float and
    ``np.cos`` on an array give the same bits here (both the C library's), which
    ``tests/test_compiled.py`` checks.
    """
    heading = theta + phi
    if isinstance(heading, float):
        return x + r * math.cos(heading), y + r * math.sin(heading)
    return x + r * np.cos(heading), y + r * np.sin(heading)
