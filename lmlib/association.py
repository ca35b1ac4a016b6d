r"""Nearest-neighbour data association with a chi-square gate.

For a measurement :math:`\mathbf{z}` and every landmark :math:`i` of the map,
form the innovation :math:`\mathbf{y}_i` and its covariance
:math:`\mathbf{S}_i = \mathbf{H}_i\boldsymbol{\Sigma}_i\mathbf{H}_i^\top + \mathbf{R}`,
then :math:`d_i^2 = \mathbf{y}_i^\top\mathbf{S}_i^{-1}\mathbf{y}_i`.  The
measurement goes to :math:`i^* = \arg\min_i d_i^2` if :math:`d_{i^*}^2` is
within the gate, and starts a new landmark otherwise.
"""

from __future__ import annotations

import numpy as np

from ._validation import (
    as_covariance,
    as_covariances,
    as_measurement,
    as_points,
    as_pose,
    as_positive,
)
from .angles import wrap_angle


def innovations(pose, z, means, covs, R):
    r"""Innovations, their covariances and d^2 of one measurement against many landmarks.

    The vectorised kernel of :func:`associate` and of the mappers; it assumes
    checked inputs (float arrays of the right shapes).

    Parameters
    ----------
    pose : ndarray, shape (3,)
    z : ndarray, shape (2,)
    means : ndarray, shape (N, 2)
    covs : ndarray, shape (N, 2, 2)
    R : ndarray, shape (2, 2)

    Returns
    -------
    y : ndarray, shape (N, 2)
        ``z - h(pose, mu_i)``, bearing wrapped.
    S : ndarray, shape (N, 2, 2)
        ``H_i Sigma_i H_i^T + R``.
    d2 : ndarray, shape (N,)
        ``y_i^T S_i^{-1} y_i``; ``inf`` for a landmark whose mean sits exactly
        on the sensor, which a range-bearing sensor cannot observe.
    """
    dx = means[:, 0] - pose[0]
    dy = means[:, 1] - pose[1]
    q = dx * dx + dy * dy
    at_sensor = q == 0.0
    q = np.where(at_sensor, 1.0, q)
    r = np.sqrt(q)
    y = np.stack([z[0] - r, wrap_angle(z[1] - np.arctan2(dy, dx) + pose[2])], axis=-1)
    H = np.empty((len(means), 2, 2))
    H[:, 0, 0] = dx / r
    H[:, 0, 1] = dy / r
    H[:, 1, 0] = -dy / q
    H[:, 1, 1] = dx / q
    S = H @ covs @ np.swapaxes(H, 1, 2) + R
    # Closed-form inverse of a symmetric 2x2: exact to round-off and far cheaper than
    # a batched solve for the thousands of candidates a dense map produces.
    a, b, c = S[:, 0, 0], 0.5 * (S[:, 0, 1] + S[:, 1, 0]), S[:, 1, 1]
    det = a * c - b * b
    d2 = (c * y[:, 0] ** 2 - 2.0 * b * y[:, 0] * y[:, 1] + a * y[:, 1] ** 2) / det
    d2 = np.where(at_sensor, np.inf, d2)
    return y, S, d2


def associate(pose, z, means, covs, R, gate):
    r"""Nearest landmark in Mahalanobis distance, if it passes the gate.

    Parameters
    ----------
    pose : array_like, shape (3,)
        Robot pose ``(x, y, theta)``.
    z : array_like, shape (2,)
        Measurement ``(r, bearing)``.
    means : array_like, shape (N, 2)
        Landmark means; N may be 0 (an empty map).
    covs : array_like, shape (N, 2, 2)
        Landmark covariances, each symmetric positive-definite.
    R : array_like, shape (2, 2)
        Measurement noise covariance.
    gate : float > 0
        Threshold on d^2, e.g. ``chi2_gate(0.99)``.

    Returns
    -------
    index : int
        The chosen landmark, or -1 when the map is empty or no landmark passes
        the gate (the caller then starts a new landmark).  Ties go to the lowest index.
    d2 : float
        The smallest d^2 over the map (``inf`` for an empty map), whether or
        not it passed the gate.
    """
    x = as_pose(pose)
    zz = as_measurement(z)
    mu = as_points(means, "means")
    Sig = as_covariances(covs, "covs", 2)
    if len(Sig) != len(mu):
        raise ValueError(f"covs must hold one 2x2 matrix per mean: {len(mu)} means, "
                         f"{len(Sig)} covariances")
    R_ = as_covariance(R, "R", 2)
    g = as_positive(gate, "gate")
    if len(mu) == 0:
        return -1, float("inf")
    _, _, d2 = innovations(x, zz, mu, Sig, R_)
    best = int(np.argmin(d2))
    best_d2 = float(d2[best])
    return (best if best_d2 <= g else -1), best_d2
