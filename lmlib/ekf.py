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
relative asymmetry of about 1e-3 with an ill-conditioned sensor).  With a prior far
wider than the measurement the difference :math:`\mathbf{I}-\mathbf{K}\mathbf{H}`
cancels catastrophically (every digit is lost from about ``Sigma = 1e30 I`` with the
lesson's sensor), so this function forms it as the equal product
:math:`\mathbf{H}^{-1}\mathbf{R}\mathbf{S}^{-1}\mathbf{H}` there (:func:`_a`), and
stays accurate to round-off for priors up to at least 1e300 times R.  A final
symmetrisation removes the round-off asymmetry.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ._validation import as_covariance, as_measurement, as_point, as_pose
from .angles import _wrap
from .jacobians import _H
from .noise import is_noise_model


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


def _innovation(mu, Sigma, pose, z, R):
    """The first half of :func:`_update` on already-checked arrays: ``y, H, Sigma H^T, S``.

    The lesson's loop mapper (``map_landmarks(method="loop")``) needs only y and S of
    every landmark it visits, exactly as the update computes them.
    """
    dx, dy = mu[0] - pose[0], mu[1] - pose[1]
    q = dx * dx + dy * dy
    if q == 0.0:
        raise ValueError("mu must not coincide with the sensor position (r = 0): "
                         "the measurement model cannot be linearised there")
    r = np.sqrt(q)
    y = np.array([z[0] - r, _wrap(z[1] - np.arctan2(dy, dx) + pose[2])])
    H = np.array(_H(dx, dy)).reshape(2, 2)
    PHt = Sigma @ H.T
    S = H @ PHt + R
    return y, H, PHt, 0.5 * (S + S.T)


def _update(mu, Sigma, pose, z, R):
    """The update on already-checked arrays: the kernel shared by the mappers."""
    y, H, PHt, S = _innovation(mu, Sigma, pose, z, R)
    # K = Sigma H^T S^-1, computed as a solve: S K^T = H Sigma (S and Sigma symmetric).
    K = np.linalg.solve(S, PHt.T).T
    A = _a(H, S, K, R)
    Sigma_new = A @ Sigma @ A.T + K @ R @ K.T
    Sigma_new = 0.5 * (Sigma_new + Sigma_new.T)
    return EKFUpdate(mu + K @ y, Sigma_new, y, S)


def _is_wide(S, R) -> bool:
    """True where S exceeds R by more than :data:`WIDE_PRIOR` on its diagonal."""
    return not (S[0, 0] <= WIDE_PRIOR * R[0, 0] and S[1, 1] <= WIDE_PRIOR * R[1, 1])


def _a(H, S, K, R):
    r"""The Joseph form's :math:`\mathbf{A} = \mathbf{I} - \mathbf{K}\mathbf{H}`, accurately at any prior.

    For a prior far wider than R the difference cancels catastrophically (1e-10
    relative at 1e20 I, every digit at 1e30 I).  Since
    :math:`\mathbf{S} - \mathbf{H}\boldsymbol{\Sigma}\mathbf{H}^\top = \mathbf{R}`,

    .. math::
        \mathbf{I} - \mathbf{K}\mathbf{H}
        = \mathbf{H}^{-1}(\mathbf{S} - \mathbf{H}\boldsymbol{\Sigma}\mathbf{H}^\top)
          \mathbf{S}^{-1}\mathbf{H}
        = \mathbf{H}^{-1}\mathbf{R}\,\mathbf{S}^{-1}\mathbf{H},

    a product with no difference (H is invertible: det H = 1/r).  The mappers'
    :func:`_update_floats` switches to the same product at the same threshold.
    """
    if _is_wide(S, R):
        return np.linalg.solve(H, R @ np.linalg.solve(S, H))
    return np.eye(2) - K @ H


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
    R : array_like, shape (2, 2), or lmlib.noise.NoiseModel
        Measurement noise covariance (units m^2 and rad^2 on the diagonal), or a
        noise model, evaluated at ``z`` (:func:`lmlib.noise.noise_covariance`).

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
    zz = as_measurement(z)
    return _update(
        as_point(mu, "mu"),
        as_covariance(Sigma, "Sigma", 2),
        as_pose(pose),
        zz,
        R.covariance(zz) if is_noise_model(R) else as_covariance(R, "R", 2),
    )


#: Where S exceeds R by more than this factor on its diagonal, the update on floats
#: forms I - K H as a product instead of a difference (the same matrix; see
#: :func:`_update_floats`).  Below it the difference loses under 1e-20 relative.
WIDE_PRIOR = 1e6


def _update_floats(mu, Sigma, pose, z, R):
    r"""The update of :func:`ekf_update` (Joseph form) on Python floats, for the mappers.

    The same equations written out for 2x2 matrices (a numpy call on a 2x2 array
    costs about a microsecond, and the update is the one step of a mapper that no
    index skips); S is formed exactly as in :func:`lmlib.association._innovation_terms`,
    so a mapper's gate decision and its update see the same S.  K is
    :math:`\boldsymbol{\Sigma}\mathbf{H}^\top\mathbf{S}^{-1}` with the closed-form
    inverse of the symmetric S, where :func:`_update` solves; the tests check the
    two agree to round-off.  The compiled kernel's copy
    (:func:`lmlib._compiled.ekf_step`) is checked against this one bit for bit.

    Returns
    -------
    mu_new : ndarray, shape (2,)
    Sigma_new : ndarray, shape (2, 2)
    """
    mx, my = float(mu[0]), float(mu[1])
    dx, dy = mx - float(pose[0]), my - float(pose[1])
    r = math.sqrt(dx * dx + dy * dy)
    y0 = float(z[0]) - r
    y1 = _wrap(float(z[1]) - math.atan2(dy, dx) + float(pose[2]))
    h00, h01, h10, h11 = _H(dx, dy)
    s00, s01, s11 = float(Sigma[0, 0]), float(Sigma[0, 1]), float(Sigma[1, 1])
    r00, r01, r11 = float(R[0, 0]), 0.5 * float(R[0, 1] + R[1, 0]), float(R[1, 1])
    # P = Sigma H^T (columns: Sigma h_r, Sigma h_b)
    p00, p01 = s00 * h00 + s01 * h01, s00 * h10 + s01 * h11
    p10, p11 = s01 * h00 + s11 * h01, s01 * h10 + s11 * h11
    # S = H Sigma H^T + R (symmetric), and its inverse
    S00 = h00 * p00 + h01 * p10 + r00
    S11 = h10 * p01 + h11 * p11 + r11
    S01 = 0.5 * ((h00 * p01 + h01 * p11) + (h10 * p00 + h11 * p10)) + r01
    det = S00 * S11 - S01 * S01
    i00, i01, i11 = S11 / det, -S01 / det, S00 / det
    # K = P S^-1
    k00, k01 = p00 * i00 + p01 * i01, p00 * i01 + p01 * i11
    k10, k11 = p10 * i00 + p11 * i01, p10 * i01 + p11 * i11
    if S00 <= WIDE_PRIOR * r00 and S11 <= WIDE_PRIOR * r11:
        # A = I - K H
        a00, a01 = 1.0 - (k00 * h00 + k01 * h10), -(k00 * h01 + k01 * h11)
        a10, a11 = -(k10 * h00 + k11 * h10), 1.0 - (k10 * h01 + k11 * h11)
    else:
        # A prior far wider than R: I - K H cancels catastrophically (1.6e-10 relative
        # at 1e20 I, every digit at 1e30 I).  The same A as H^-1 R S^-1 H (equal,
        # since S - H Sigma H^T = R) has no difference.  H^-1 = [[dx/r, -dy], [dy/r, dx]].
        g00, g01 = i00 * h00 + i01 * h10, i00 * h01 + i01 * h11
        g10, g11 = i01 * h00 + i11 * h10, i01 * h01 + i11 * h11
        e00, e01 = r00 * g00 + r01 * g10, r00 * g01 + r01 * g11
        e10, e11 = r01 * g00 + r11 * g10, r01 * g01 + r11 * g11
        a00, a01 = dx / r * e00 - dy * e10, dx / r * e01 - dy * e11
        a10, a11 = dy / r * e00 + dx * e10, dy / r * e01 + dx * e11
    # Joseph form: A Sigma A^T + K R K^T
    b00, b01 = a00 * s00 + a01 * s01, a00 * s01 + a01 * s11
    b10, b11 = a10 * s00 + a11 * s01, a10 * s01 + a11 * s11
    c00, c01 = k00 * r00 + k01 * r01, k00 * r01 + k01 * r11
    c10, c11 = k10 * r00 + k11 * r01, k10 * r01 + k11 * r11
    n00 = b00 * a00 + b01 * a01 + c00 * k00 + c01 * k01
    n11 = b10 * a10 + b11 * a11 + c10 * k10 + c11 * k11
    n01 = 0.5 * ((b00 * a10 + b01 * a11 + c00 * k10 + c01 * k11)
                 + (b10 * a00 + b11 * a01 + c10 * k00 + c11 * k01))
    mu_new = np.array([mx + k00 * y0 + k01 * y1, my + k10 * y0 + k11 * y1])
    return mu_new, np.array([[n00, n01], [n01, n11]])
