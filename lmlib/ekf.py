r"""The per-landmark EKF update.

For a landmark belief :math:`\mathcal{N}(\boldsymbol{\mu}, \boldsymbol{\Sigma})`
and a measurement :math:`\mathbf{z} = \mathbf{h}(\mathbf{x}, \mathbf{m}) + \mathbf{v}`,
:math:`\mathbf{v} \sim \mathcal{N}(\mathbf{0}, \mathbf{R})`, linearised at the mean:

.. math::
    \hat{\mathbf{z}} &= \mathbf{h}(\mathbf{x}, \boldsymbol{\mu}), \qquad
    \mathbf{y} = \mathbf{z} - \hat{\mathbf{z}} \ \text{(bearing wrapped)}, \qquad
    \mathbf{H} = \partial\mathbf{h}/\partial\mathbf{m}\,|_{\boldsymbol{\mu}}, \\
    \mathbf{S} &= \mathbf{H}\boldsymbol{\Sigma}\mathbf{H}^\top + \mathbf{R}, \qquad
    \mathbf{K} = \boldsymbol{\Sigma}\mathbf{H}^\top\mathbf{S}^{-1}, \\
    \boldsymbol{\mu}' &= \boldsymbol{\mu} + \mathbf{K}\mathbf{y}, \qquad
    \boldsymbol{\Sigma}' = (\mathbf{I} - \mathbf{K}\mathbf{H})\boldsymbol{\Sigma}
        (\mathbf{I} - \mathbf{K}\mathbf{H})^\top + \mathbf{K}\mathbf{R}\mathbf{K}^\top .

The covariance uses the Joseph form.  For the optimal gain it equals the plain
:math:`(\mathbf{I}-\mathbf{K}\mathbf{H})\boldsymbol{\Sigma}` in exact arithmetic.
What it guarantees: it is symmetric by construction; it is positive
semi-definite in exact arithmetic for *any* gain (a congruence of
:math:`\boldsymbol{\Sigma}` plus :math:`\mathbf{K}\mathbf{R}\mathbf{K}^\top`); and
it is first-order insensitive to errors in the gain (an error
:math:`\delta\mathbf{K}` changes it by :math:`O(\|\delta\mathbf{K}\|^2)`, the
plain form, a difference, by :math:`O(\|\delta\mathbf{K}\|)`).  What it does not
guarantee is definiteness under round-off: its terms are rounded too.  Chapter 5
measures the limits: in float32 the Joseph form is not exactly symmetric (a
relative asymmetry of about 1e-3 with an ill-conditioned sensor), and with a
prior scaled far beyond the measurement (``Sigma = 1e50 * P`` and more) this
function returns a finite, positive but meaningless covariance, numerically
singular in some cases, whose determinant overflows (inf or NaN) from about
1e200.  A final symmetrisation removes the round-off asymmetry.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._validation import as_covariance, as_measurement, as_point, as_pose
from .angles import wrap_angle


class EKFUpdate(NamedTuple):
    """The result of one EKF update; unpacks as ``mu_new, Sigma_new, y, S``."""

    mu: np.ndarray
    """Posterior mean, shape (2,), metres."""
    Sigma: np.ndarray
    """Posterior covariance, shape (2, 2), m^2."""
    y: np.ndarray
    """Innovation ``z - h(pose, mu)``, shape (2,), bearing wrapped into [-pi, pi)."""
    S: np.ndarray
    """Innovation covariance ``H Sigma H^T + R``, shape (2, 2)."""


def _update(mu, Sigma, pose, z, R):
    """The update on already-checked arrays: the kernel shared by the mappers."""
    dx, dy = mu[0] - pose[0], mu[1] - pose[1]
    q = dx * dx + dy * dy
    if q == 0.0:
        raise ValueError("mu must not coincide with the sensor position (r = 0): "
                         "the measurement model cannot be linearised there")
    r = np.sqrt(q)
    y = np.array([z[0] - r, wrap_angle(z[1] - np.arctan2(dy, dx) + pose[2])])
    H = np.array([[dx / r, dy / r], [-dy / q, dx / q]])
    PHt = Sigma @ H.T
    S = H @ PHt + R
    S = 0.5 * (S + S.T)
    # K = Sigma H^T S^-1, computed as a solve: S K^T = H Sigma (S and Sigma symmetric).
    K = np.linalg.solve(S, PHt.T).T
    I_KH = np.eye(2) - K @ H
    Sigma_new = I_KH @ Sigma @ I_KH.T + K @ R @ K.T
    Sigma_new = 0.5 * (Sigma_new + Sigma_new.T)
    return EKFUpdate(mu + K @ y, Sigma_new, y, S)


def ekf_update(mu, Sigma, pose, z, R):
    r"""One EKF update of a landmark belief with a range-bearing measurement.

    Parameters
    ----------
    mu : array_like, shape (2,)
        Prior landmark mean ``(m_x, m_y)``, metres.
    Sigma : array_like, shape (2, 2)
        Prior landmark covariance, m^2, symmetric positive-definite.
    pose : array_like, shape (3,)
        Known robot pose ``(x, y, theta)``.
    z : array_like, shape (2,)
        Measurement ``(r, bearing)``.
    R : array_like, shape (2, 2)
        Measurement noise covariance (units m^2 and rad^2 on the diagonal).

    Returns
    -------
    EKFUpdate
        A named tuple ``(mu, Sigma, y, S)``:

    mu_new : ndarray, shape (2,)
        Posterior mean.
    Sigma_new : ndarray, shape (2, 2)
        Posterior covariance (Joseph form, exactly symmetric; positive-definite
        unless round-off dominates, see the module docstring).
    y : ndarray, shape (2,)
        Innovation ``z - h(pose, mu)`` with its bearing wrapped into [-pi, pi).
    S : ndarray, shape (2, 2)
        Innovation covariance ``H Sigma H^T + R``.
    """
    return _update(
        as_point(mu, "mu"),
        as_covariance(Sigma, "Sigma", 2),
        as_pose(pose),
        as_measurement(z),
        as_covariance(R, "R", 2),
    )
