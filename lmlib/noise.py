r"""Measurement-noise models: a covariance :math:`\mathbf{R}` that depends on the measurement.

The lesson's sensor has one constant :math:`\mathbf{R}`.  A real range-bearing
sensor does not: a camera's range comes from the apparent size of a target, so
its error grows with the range.  A *noise model* gives, for a measurement
:math:`\mathbf{z} = (r, \varphi)`, the covariance

.. math::
    \mathbf{R}(\mathbf{z}) = \begin{pmatrix} \sigma_r(r)^2 & 0 \\
                                              0 & \sigma_\varphi(r)^2 \end{pmatrix},

with the standard deviations functions of the *measured* range :math:`r` (the
true range is what is being estimated; at the sensor's precision the two give
the same :math:`\mathbf{R}` to first order).  Two models:

* :class:`RangeDependentNoise` -- linear in range,
  :math:`\sigma_r(r) = \sigma_{r,0} + k_r r`,
  :math:`\sigma_\varphi(r) = \sigma_{\varphi,0} + k_\varphi r`;
* :class:`TabulatedNoise` -- piecewise linear through calibrated knots (what
  :func:`lmlib.calibrate_noise` returns from range bins), constant beyond the
  first and last knot.

Everywhere an ``R`` is accepted with a noise model (:func:`lmlib.ekf_update`,
:func:`lmlib.init_landmark`, :func:`lmlib.map_landmarks` with every method,
:func:`lmlib.map_landmarks_robust`, :func:`lmlib.associate`,
:func:`lmlib.innovations`), a constant
2x2 matrix is still accepted and behaves exactly as before; the one function
that turns either into the 2x2 matrix of a measurement is :func:`noise_covariance`.
"""

from __future__ import annotations

import abc
import numbers
from dataclasses import dataclass

import numpy as np

from ._validation import ArgumentTypeError, as_covariance, as_float_array


class NoiseModel(abc.ABC):
    """Base class of the noise models: ``sigmas(r)`` gives the standard deviations at range r.

    A subclass implements :meth:`sigmas`; :meth:`covariance` builds the diagonal
    :math:`\\mathbf{R}(\\mathbf{z})` from it.
    """

    @abc.abstractmethod
    def sigmas(self, r):
        """Standard deviations ``(sigma_r, sigma_phi)`` (metres, radians) at range(s) ``r``."""

    def __array__(self, dtype=None, copy=None):
        # A function that wants a constant matrix converts R with numpy; say what to do
        # instead of letting numpy make an object array of it.
        raise TypeError(f"{type(self).__name__} is a noise model, not a 2x2 matrix: "
                        "lmlib.map_landmarks, lmlib.map_landmarks_robust, lmlib.associate, "
                        "lmlib.innovations, lmlib.ekf_update and lmlib.init_landmark "
                        "accept it; elsewhere pass a constant R, e.g. "
                        "lmlib.noise_covariance(model, z) at a typical z")

    def covariance(self, z) -> np.ndarray:
        r"""The covariance :math:`\mathbf{R}(\mathbf{z})` of one or many measurements.

        Parameters
        ----------
        z : array_like, shape (2,) or (N, 2)
            Measurement(s) ``(r, bearing)``, r > 0 in metres.

        Returns
        -------
        ndarray, shape (2, 2) or (N, 2, 2)
            ``diag(sigma_r(r)^2, sigma_phi(r)^2)``: m^2 and rad^2.
        """
        zz = as_float_array(z, "z")
        if zz.shape[-1:] != (2,) or zz.ndim not in (1, 2):
            raise ValueError(f"z must have shape (2,) or (N, 2), got shape {zz.shape}")
        if np.any(zz[..., 0] <= 0.0):
            raise ValueError("z[..., 0] are ranges and must be > 0 metres")
        s_r, s_b = self.sigmas(zz[..., 0])
        out = np.zeros(zz.shape[:-1] + (2, 2))
        out[..., 0, 0] = np.square(s_r)
        out[..., 1, 1] = np.square(s_b)
        return out


def _coefficient(value, name, *, positive):
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise ArgumentTypeError(f"{name} must be a number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not np.isfinite(v) or (v <= 0.0 if positive else v < 0.0):
        raise ValueError(f"{name} must be a finite number {'> 0' if positive else '>= 0'}, "
                         f"got {value!r}")
    return v


@dataclass(frozen=True)
class RangeDependentNoise(NoiseModel):
    r"""Standard deviations growing linearly with the measured range.

    .. math::
        \sigma_r(r) = \sigma_{r,0} + k_r\, r, \qquad
        \sigma_\varphi(r) = \sigma_{\varphi,0} + k_\varphi\, r .

    Attributes
    ----------
    sigma_r0 : float > 0
        Range standard deviation at r = 0, metres.
    k_r : float >= 0
        Its growth, metres per metre.
    sigma_phi0 : float > 0
        Bearing standard deviation at r = 0, radians.
    k_phi : float >= 0
        Its growth, radians per metre.
    """

    sigma_r0: float
    k_r: float
    sigma_phi0: float
    k_phi: float

    def __post_init__(self):
        for name, positive in (("sigma_r0", True), ("k_r", False), ("sigma_phi0", True),
                               ("k_phi", False)):
            object.__setattr__(self, name, _coefficient(getattr(self, name), name,
                                                        positive=positive))

    def sigmas(self, r):
        r = np.asarray(r, dtype=float)
        return self.sigma_r0 + self.k_r * r, self.sigma_phi0 + self.k_phi * r


@dataclass(frozen=True, eq=False)  # holds arrays: compare by identity
class TabulatedNoise(NoiseModel):
    r"""Standard deviations interpolated linearly between calibrated range knots.

    .. math::
        \sigma_r(r) = \operatorname{interp}(r;\ r_k, \sigma_{r,k}), \qquad
        \sigma_\varphi(r) = \operatorname{interp}(r;\ r_k, \sigma_{\varphi,k}),

    constant below the first knot and beyond the last (``numpy.interp``).

    Attributes
    ----------
    ranges : ndarray, shape (K,)
        Knot ranges, metres, strictly increasing (K >= 1).
    sigma_r : ndarray, shape (K,)
        Range standard deviation at each knot, metres, > 0.
    sigma_phi : ndarray, shape (K,)
        Bearing standard deviation at each knot, radians, > 0.
    """

    ranges: np.ndarray
    sigma_r: np.ndarray
    sigma_phi: np.ndarray

    def __post_init__(self):
        r = as_float_array(self.ranges, "ranges", (None,))
        if len(r) == 0 or np.any(np.diff(r) <= 0):
            raise ValueError(f"ranges must be a non-empty, strictly increasing 1-d array, "
                             f"got {r.tolist()!r}")
        for name in ("sigma_r", "sigma_phi"):
            s = as_float_array(getattr(self, name), name, (len(r),))
            if np.any(s <= 0):
                raise ValueError(f"{name} must be > 0 at every knot, got {s.tolist()!r}")
            object.__setattr__(self, name, s)
        object.__setattr__(self, "ranges", r)

    def sigmas(self, r):
        r = np.asarray(r, dtype=float)
        return (np.interp(r, self.ranges, self.sigma_r),
                np.interp(r, self.ranges, self.sigma_phi))


def is_noise_model(R) -> bool:
    """Whether ``R`` is a :class:`NoiseModel` (rather than a constant matrix)."""
    return isinstance(R, NoiseModel)


def as_noise(R, name: str = "R"):
    """``R`` checked: a :class:`NoiseModel` unchanged, or a constant SPD 2x2 matrix as an array.

    Raises
    ------
    ValueError
        When ``R`` is neither a noise model nor a symmetric positive-definite 2x2 matrix.
    """
    if isinstance(R, NoiseModel):
        return R
    try:
        return as_covariance(R, name, 2)
    except ValueError as exc:
        raise type(exc)(f"{exc} ({name} must be a 2x2 covariance matrix or an "
                        f"lmlib.noise.NoiseModel)") from None


def noise_covariance(R, z) -> np.ndarray:
    r"""The 2x2 measurement covariance for measurement ``z``, from a matrix or a noise model.

    The one home of "which R does this measurement have".

    Parameters
    ----------
    R : array_like, shape (2, 2), or NoiseModel
        A constant covariance (returned as a checked array, whatever ``z``), or a
        model giving :math:`\mathbf{R}(\mathbf{z})`.
    z : array_like, shape (2,) or (N, 2)
        The measurement(s) ``(r, bearing)``.

    Returns
    -------
    ndarray, shape (2, 2), or (N, 2, 2) for a model and N measurements
    """
    R_ = as_noise(R)
    if isinstance(R_, NoiseModel):
        return R_.covariance(z)
    return R_
