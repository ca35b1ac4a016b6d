r"""Fusing and comparing two Gaussian estimates of the same landmark.

Two independent estimates :math:`\mathcal{N}(\boldsymbol{\mu}_a, \boldsymbol{\Sigma}_a)`
and :math:`\mathcal{N}(\boldsymbol{\mu}_b, \boldsymbol{\Sigma}_b)` of one point
combine by adding information (inverse covariances):

.. math::
    \boldsymbol{\Sigma} = (\boldsymbol{\Sigma}_a^{-1} + \boldsymbol{\Sigma}_b^{-1})^{-1},
    \qquad
    \boldsymbol{\mu} = \boldsymbol{\Sigma}(\boldsymbol{\Sigma}_a^{-1}\boldsymbol{\mu}_a
        + \boldsymbol{\Sigma}_b^{-1}\boldsymbol{\mu}_b),

computed here in the equivalent gain form
:math:`\mathbf{K} = \boldsymbol{\Sigma}_a(\boldsymbol{\Sigma}_a + \boldsymbol{\Sigma}_b)^{-1}`,
:math:`\boldsymbol{\mu} = \boldsymbol{\mu}_a + \mathbf{K}(\boldsymbol{\mu}_b - \boldsymbol{\mu}_a)`,
:math:`\boldsymbol{\Sigma} = (\mathbf{I} - \mathbf{K})\boldsymbol{\Sigma}_a`, which
never inverts a covariance.  Whether two estimates *are* of the same point is a
chi-square test on their difference: under that hypothesis
:math:`\boldsymbol{\mu}_a - \boldsymbol{\mu}_b \sim \mathcal{N}(\mathbf{0},
\boldsymbol{\Sigma}_a + \boldsymbol{\Sigma}_b)`.

Both formulas assume the two estimates are independent, and the test assumes
that each covariance describes its estimate's error.  Under known poses two
landmarks of one map that absorbed different measurements are independent; in
SLAM pose errors correlate them and the test needs the cross-covariance.  The
second assumption fails for a landmark the lesson's mapper has just started:
its covariance :math:`\sigma_0^2\mathbf{I}` (:math:`\sigma_0 = 1.5` m) is a
deliberately wide placeholder, and against it a well-mapped landmark up to
:math:`\sqrt{13.82 \times 2.25} \approx 5.6` m away passes a gate of 13.82
(two fresh ones: 7.9 m).  So a passing test is evidence of one
landmark only between estimates whose covariances are honest: ones that have
absorbed a measurement, or were initialised with the propagated
:math:`\mathbf{G}_z\mathbf{R}\mathbf{G}_z^\top` (:mod:`lmlib.robust` merges only those).
"""

from __future__ import annotations

import numpy as np

from ._validation import as_covariance, as_point
from .gating import mahalanobis2


def fuse_gaussians(mu_a, Sigma_a, mu_b, Sigma_b):
    r"""Product of two independent Gaussian estimates of one point (renormalised).

    Parameters
    ----------
    mu_a, mu_b : array_like, shape (2,)
        The two means, metres.
    Sigma_a, Sigma_b : array_like, shape (2, 2)
        Their covariances, symmetric positive-definite.

    Returns
    -------
    mu : ndarray, shape (2,)
    Sigma : ndarray, shape (2, 2)
        The fused estimate; ``Sigma`` is never larger than either input.
    """
    a, b = as_point(mu_a, "mu_a"), as_point(mu_b, "mu_b")
    Pa, Pb = as_covariance(Sigma_a, "Sigma_a", 2), as_covariance(Sigma_b, "Sigma_b", 2)
    # K = Pa (Pa + Pb)^-1, as a solve: (Pa + Pb) K^T = Pa (both symmetric).
    K = np.linalg.solve(Pa + Pb, Pa).T
    Sigma = (np.eye(2) - K) @ Pa
    return a + K @ (b - a), 0.5 * (Sigma + Sigma.T)


def difference_d2(mu_a, Sigma_a, mu_b, Sigma_b) -> float:
    r"""Squared Mahalanobis distance between two estimates of (perhaps) one point.

    :math:`d^2 = (\boldsymbol{\mu}_a - \boldsymbol{\mu}_b)^\top
    (\boldsymbol{\Sigma}_a + \boldsymbol{\Sigma}_b)^{-1} (\boldsymbol{\mu}_a - \boldsymbol{\mu}_b)`.

    Compare it with ``chi2_gate(confidence, 2)``: below the gate the two
    estimates are statistically indistinguishable, i.e. plausibly one landmark.
    """
    a, b = as_point(mu_a, "mu_a"), as_point(mu_b, "mu_b")
    Pa, Pb = as_covariance(Sigma_a, "Sigma_a", 2), as_covariance(Sigma_b, "Sigma_b", 2)
    return mahalanobis2(a - b, Pa + Pb)
