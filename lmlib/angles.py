"""Angle arithmetic.

Bearings live on a circle, so every difference of two bearings has to be
brought back to one turn before it is used as an innovation; otherwise a
measurement at +179 deg and a prediction at -179 deg look 358 deg apart
instead of 2 deg.
"""

from __future__ import annotations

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
    # np.mod returns a value in [0, 2 pi) for a positive modulus, whatever the sign of
    # its argument, so the result lies in [-pi, pi).  Round-off can land exactly on
    # 2 pi for tiny negative inputs; fold that case back explicitly.
    wrapped = np.mod(arr + np.pi, 2.0 * np.pi) - np.pi
    wrapped = np.where(wrapped >= np.pi, wrapped - 2.0 * np.pi, wrapped)
    return wrapped[()] if wrapped.ndim == 0 else wrapped
