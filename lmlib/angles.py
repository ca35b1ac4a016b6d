"""Angle arithmetic.

Bearings live on a circle, so every difference of two bearings has to be
brought back to one turn before it is used as an innovation; otherwise a
measurement at +179 deg and a prediction at -179 deg look 358 deg apart
instead of 2 deg.
"""

from __future__ import annotations

import math

import numpy as np

from ._validation import as_float_array


def wrap_angle(a):
    r"""Wrap angles into the half-open interval [-pi, pi).

    .. math:: \operatorname{wrap}(a) = ((a + \pi) \bmod 2\pi) - \pi

    Parameters
    ----------
    a : float or array_like
        Angle(s) in radians, any shape.

    Returns
    -------
    float or ndarray
        The wrapped angle(s), same shape as ``a``; a numpy float for scalar input.
        ``+pi`` maps to ``-pi`` (the interval is closed below, open above).
    """
    arr = as_float_array(a, "a")
    wrapped = _wrap(arr)
    return wrapped[()] if wrapped.ndim == 0 else wrapped


_TWO_PI = 2.0 * math.pi


def _wrap(a):
    """The wrap on checked input: a Python float (fast path) or a float array.

    The one home of the formula: :func:`wrap_angle`, the innovations, the EKF
    update and the mappers call it (the compiled kernel's copy,
    :func:`lmlib._compiled.wrap`, is checked against it in ``tests/test_compiled.py``).
    A modulus with a positive divisor returns a value in [0, 2 pi), whatever the
    sign of its argument (``%`` on floats and ``np.mod`` both use C's ``fmod`` and
    the same sign correction), so the result lies in [-pi, pi); round-off can land
    exactly on 2 pi for tiny negative inputs, and that case is folded back.
    """
    if isinstance(a, float):
        w = (a + math.pi) % _TWO_PI - math.pi
        return w - _TWO_PI if w >= math.pi else w
    w = np.mod(a + math.pi, _TWO_PI) - math.pi
    return np.where(w >= math.pi, w - _TWO_PI, w)
