r"""Starting a new landmark from one measurement.

The mean is the inverse model :math:`\mathbf{g}(\mathbf{x}, \mathbf{z})`.  Its
covariance is the first-order propagation of the measurement noise, and of the
pose uncertainty when the pose is not exact:

.. math::
    \boldsymbol{\Sigma}_{\text{init}} \approx
    \mathbf{G}_z \mathbf{R} \mathbf{G}_z^\top + \mathbf{G}_x \mathbf{Q}_x \mathbf{G}_x^\top .

The lesson's own mapper uses the simpler constant :math:`\sigma_0^2 \mathbf{I}`
(:func:`init_landmark_isotropic`); chapter 7 compares the two.
"""

from __future__ import annotations

import numpy as np

from ._validation import as_covariance, as_measurement, as_pose, as_positive
from .jacobians import inverse_jacobians
from .noise import is_noise_model
from .sensor import inverse_range_bearing


def init_landmark(pose, z, R, pose_cov=None):
    r"""Gaussian belief of a new landmark, covariance propagated through the Jacobians.

    Parameters
    ----------
    pose : array_like, shape (3,)
        Robot pose ``(x, y, theta)``.
    z : array_like, shape (2,)
        The first measurement ``(r, bearing)`` of the landmark.
    R : array_like, shape (2, 2), or lmlib.noise.NoiseModel
        Measurement noise covariance, or a noise model evaluated at ``z``.
    pose_cov : array_like, shape (3, 3), optional
        Pose covariance :math:`\mathbf{Q}_x`; ``None`` means the pose is exact.

    Returns
    -------
    mu : ndarray, shape (2,)
        ``g(pose, z)``.
    Sigma : ndarray, shape (2, 2)
        ``G_z R G_z^T + G_x Q_x G_x^T``.
    """
    x = as_pose(pose)
    zz = as_measurement(z)
    R_ = R.covariance(zz) if is_noise_model(R) else as_covariance(R, "R", 2)
    G_x, G_z = inverse_jacobians(x, zz)
    Sigma = G_z @ R_ @ G_z.T
    if pose_cov is not None:
        Q = as_covariance(pose_cov, "pose_cov", 3)
        Sigma = Sigma + G_x @ Q @ G_x.T
    return inverse_range_bearing(x, zz), 0.5 * (Sigma + Sigma.T)


def init_landmark_isotropic(pose, z, sigma0=1.5):
    r"""The lesson's constant initialisation: mean ``g(pose, z)``, covariance :math:`\sigma_0^2 \mathbf{I}`.

    Parameters
    ----------
    pose : array_like, shape (3,)
    z : array_like, shape (2,)
    sigma0 : float > 0
        Standard deviation of each coordinate, metres.
    """
    s0 = as_positive(sigma0, "sigma0")
    return inverse_range_bearing(pose, z), s0 * s0 * np.eye(2)
