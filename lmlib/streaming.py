r"""A single-landmark EKF fed one pose and one measurement at a time.

This is the idea of the lesson's Simulink model: two input streams (the known
pose :math:`\mathbf{x}_k` and the range-bearing measurement :math:`\mathbf{z}_k`
of one landmark) drive a block that holds the landmark's belief
:math:`\mathcal{N}(\boldsymbol{\mu}_k, \boldsymbol{\Sigma}_k)` and outputs it
after every step.  Each step is the per-landmark update of :mod:`lmlib.ekf`:

.. math::
    \mathbf{S} = \mathbf{H}\boldsymbol{\Sigma}\mathbf{H}^\top + \mathbf{R}, \quad
    \mathbf{K} = \boldsymbol{\Sigma}\mathbf{H}^\top\mathbf{S}^{-1}, \quad
    \boldsymbol{\mu}' = \boldsymbol{\mu} + \mathbf{K}\mathbf{y}, \quad
    \boldsymbol{\Sigma}' = (\mathbf{I}-\mathbf{K}\mathbf{H})\boldsymbol{\Sigma}
        (\mathbf{I}-\mathbf{K}\mathbf{H})^\top + \mathbf{K}\mathbf{R}\mathbf{K}^\top .

Without a prior, the first measurement *starts* the belief, at
:math:`\mathbf{g}(\mathbf{x}_0, \mathbf{z}_0)` with covariance
:math:`\sigma_0^2\mathbf{I}`, as the lesson's mapper does; it is not then used
a second time as an update (which would count it twice).

Everything that configures the filter is fixed in the constructor; the object
refuses attribute assignment, and the belief changes only through
:meth:`StreamingLandmarkFilter.step`.  Nothing derived from the belief is cached,
so nothing can go stale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validation import as_covariance, as_measurement, as_point, as_pose, as_positive
from .ekf import _update
from .maptypes import LESSON_SIGMA0
from .sensor import inverse_range_bearing


@dataclass(frozen=True, eq=False)  # holds arrays: compare by identity
class FilterStep:
    """What the filter reports after one (pose, measurement) pair.

    Attributes
    ----------
    k : int
        0-based index of the step.
    mu : ndarray, shape (2,)
        Mean after the step, metres (a copy: changing it does not touch the filter).
    Sigma : ndarray, shape (2, 2)
        Covariance after the step, m^2 (a copy).
    d2 : float
        Squared Mahalanobis distance of the measurement against the belief
        *before* the step; ``nan`` for the step that started the belief.
    used : bool
        False when the gate rejected the measurement (the belief is unchanged).
    """

    k: int
    mu: np.ndarray
    Sigma: np.ndarray
    d2: float
    used: bool


class StreamingLandmarkFilter:
    r"""One landmark's belief, updated by a stream of (pose, measurement) pairs.

    Parameters
    ----------
    R : array_like, shape (2, 2)
        Measurement noise covariance (m^2, rad^2 on the diagonal).
    sigma0 : float > 0, default 1.5
        Standard deviation (metres) of the belief started from the first
        measurement when no prior is given: covariance ``sigma0^2 I``.
    mu0 : array_like, shape (2,), optional
        Prior mean, metres.  With a prior, the first measurement is an update.
    Sigma0 : array_like, shape (2, 2), optional
        Prior covariance; needs ``mu0``.  Default ``sigma0^2 I``.
    gate : float > 0, optional
        If given, a measurement whose d^2 exceeds it is not used (e.g.
        ``chi2_gate(0.99)``); by default every measurement is used, as in the
        lesson's Simulink block.

    Examples
    --------
    >>> import numpy as np
    >>> f = StreamingLandmarkFilter(np.diag([0.15**2, np.deg2rad(2.0)**2]))
    >>> f.step([0.0, 0.0, 0.0], [5.0, 0.0]).mu
    array([5., 0.])
    """

    __slots__ = ("_R", "_sigma0", "_gate", "_mu", "_Sigma", "_k", "_n_used")

    def __init__(self, R, *, sigma0=LESSON_SIGMA0, mu0=None, Sigma0=None, gate=None):
        s0 = as_positive(sigma0, "sigma0")
        if Sigma0 is not None and mu0 is None:
            raise ValueError("Sigma0 needs mu0: a prior covariance without a prior mean")
        mu = None if mu0 is None else as_point(mu0, "mu0").copy()
        if mu0 is None:
            Sigma = None
        elif Sigma0 is None:
            Sigma = s0 * s0 * np.eye(2)
        else:
            Sigma = as_covariance(Sigma0, "Sigma0", 2).copy()
        R_ = as_covariance(R, "R", 2).copy()
        R_.setflags(write=False)  # configuration: fixed for the filter's life
        values = {"_R": R_, "_sigma0": s0, "_gate": None if gate is None else as_positive(gate, "gate"),
                  "_mu": mu, "_Sigma": Sigma, "_k": 0, "_n_used": 0}
        for name, value in values.items():
            object.__setattr__(self, name, value)

    def __setattr__(self, name, value):
        raise AttributeError(f"StreamingLandmarkFilter is configured in its constructor; "
                             f"{name!r} cannot be set (feed data with step())")

    def __delattr__(self, name):
        raise AttributeError(f"StreamingLandmarkFilter attributes cannot be deleted ({name!r})")

    # -- read-only views of the configuration and the belief (copies, never the state itself)
    @property
    def R(self) -> np.ndarray:
        """Measurement noise covariance (read-only)."""
        return self._R

    @property
    def gate(self) -> float | None:
        """Threshold on d^2, or None when every measurement is used."""
        return self._gate

    @property
    def sigma0(self) -> float:
        """Standard deviation of a belief started from a measurement, metres."""
        return self._sigma0

    @property
    def started(self) -> bool:
        """True once the filter holds a belief (a prior, or a first measurement)."""
        return self._mu is not None

    @property
    def mean(self) -> np.ndarray:
        """Current mean, shape (2,), metres (a copy)."""
        self._require_started("mean")
        return self._mu.copy()

    @property
    def covariance(self) -> np.ndarray:
        """Current covariance, shape (2, 2), m^2 (a copy)."""
        self._require_started("covariance")
        return self._Sigma.copy()

    @property
    def n_steps(self) -> int:
        """Number of (pose, measurement) pairs fed so far."""
        return self._k

    @property
    def n_used(self) -> int:
        """Number of measurements the belief holds (a prior counts as none, a start as one)."""
        return self._n_used

    def _require_started(self, what):
        if self._mu is None:
            raise ValueError(f"the filter has no {what} yet: give mu0 or feed a first measurement")

    def step(self, pose, z) -> FilterStep:
        """Feed one pose ``(x, y, theta)`` and its measurement ``(r, bearing)``; return the belief.

        Raises
        ------
        ValueError
            On a malformed pose or measurement (the belief is left unchanged), or
            when the mean sits exactly at the sensor, where h cannot be linearised.
        """
        x = as_pose(pose)
        zz = as_measurement(z)
        k = self._k
        if self._mu is None:
            mu, Sigma = inverse_range_bearing(x, zz), self._sigma0**2 * np.eye(2)
            d2, used = float("nan"), True
        else:
            mu, Sigma, y, S = _update(self._mu, self._Sigma, x, zz, self._R)
            d2 = float(y @ np.linalg.solve(S, y))
            used = self._gate is None or d2 <= self._gate
            if not used:
                mu, Sigma = self._mu, self._Sigma
        object.__setattr__(self, "_mu", mu)
        object.__setattr__(self, "_Sigma", Sigma)
        object.__setattr__(self, "_k", k + 1)
        object.__setattr__(self, "_n_used", self._n_used + int(used))
        return FilterStep(k, mu.copy(), Sigma.copy(), d2, used)

    def run(self, poses, measurements):
        """Feed two equally long streams; yield a :class:`FilterStep` after each pair.

        Parameters
        ----------
        poses : iterable of array_like, each shape (3,)
        measurements : iterable of array_like, each shape (2,)

        Yields
        ------
        FilterStep
        """
        xs, zs, end = iter(poses), iter(measurements), object()
        while True:
            x, z = next(xs, end), next(zs, end)
            if x is end and z is end:
                return
            if x is end or z is end:
                shorter = "poses" if x is end else "measurements"
                raise ValueError(f"poses and measurements must be streams of equal length; "
                                 f"{shorter} ended after {self._k} steps")
            yield self.step(x, z)

    def __repr__(self):
        state = "not started" if self._mu is None else f"mu={np.array2string(self._mu, precision=4)}"
        return f"StreamingLandmarkFilter({state}, steps={self._k})"
