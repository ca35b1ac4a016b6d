r"""Mahalanobis distance and the chi-square gate.

If the innovation of a correct association is :math:`\mathbf{y} \sim
\mathcal{N}(\mathbf{0}, \mathbf{S})`, then :math:`d^2 = \mathbf{y}^\top
\mathbf{S}^{-1} \mathbf{y}` follows a chi-square law with as many degrees of
freedom as :math:`\mathbf{y}` has components.  A gate at the chi-square
quantile of a chosen confidence therefore accepts that fraction of correct
associations (chapter 6 checks this by Monte Carlo, and shows where it fails).
"""

from __future__ import annotations

import numpy as np
from scipy import special

from ._validation import as_float_array, as_positive_int, as_probability, check_spd


def mahalanobis2(y, S):
    r"""Squared Mahalanobis distance :math:`d^2 = \mathbf{y}^\top \mathbf{S}^{-1} \mathbf{y}`.

    Computed through a Cholesky factor :math:`\mathbf{S} = \mathbf{L}\mathbf{L}^\top`
    as :math:`\|\mathbf{L}^{-1}\mathbf{y}\|^2`, never by forming :math:`\mathbf{S}^{-1}`.

    Parameters
    ----------
    y : array_like, shape (m,) or (N, m)
        Innovation(s).
    S : array_like, shape (m, m) or (N, m, m)
        Symmetric positive-definite innovation covariance(s); a single S is
        shared by a stack of innovations.

    Returns
    -------
    float or ndarray, shape (N,)
        d^2 >= 0 (dimensionless).
    """
    y_arr = as_float_array(y, "y")
    if y_arr.ndim not in (1, 2):
        raise ValueError(f"y must have shape (m,) or (N, m), got shape {y_arr.shape}")
    m = y_arr.shape[-1]
    S_arr = as_float_array(S, "S")
    if S_arr.shape[-2:] != (m, m) or S_arr.ndim not in (2, 3):
        raise ValueError(f"S must have shape ({m}, {m}) or (N, {m}, {m}) to match y of shape "
                         f"{y_arr.shape}, got shape {S_arr.shape}")
    if S_arr.ndim == 3 and (y_arr.ndim != 2 or S_arr.shape[0] != y_arr.shape[0]):
        raise ValueError(f"a stack of S of shape {S_arr.shape} needs y of shape "
                         f"({S_arr.shape[0]}, {m}), got shape {y_arr.shape}")
    check_spd(S_arr, "S")
    L = np.linalg.cholesky(S_arr)
    if y_arr.ndim == 1:
        u = np.linalg.solve(L, y_arr)
        return float(u @ u)
    L = np.broadcast_to(L, (y_arr.shape[0], m, m))
    u = np.linalg.solve(L, y_arr[..., None])[..., 0]
    return np.einsum("ni,ni->n", u, u)


def _d2_2x2(y0, y1, S00, S01, S11):
    r"""d^2 of a 2-vector for a symmetric 2x2 S in closed form; floats or arrays, unchecked.

    .. math:: d^2 = \frac{S_{11} y_0^2 - 2 S_{01} y_0 y_1 + S_{00} y_1^2}{S_{00} S_{11} - S_{01}^2}

    The one home of the 2x2 case, used by the innovations and every mapper (the
    compiled kernel's copy is checked against it); :func:`mahalanobis2` is the
    general route through a Cholesky factor, and the tests check the two agree.
    """
    det = S00 * S11 - S01 * S01
    return (S11 * y0 * y0 - 2.0 * S01 * y0 * y1 + S00 * y1 * y1) / det


def chi2_gate(confidence, dof=2) -> float:
    r"""Gate threshold :math:`\chi^2_{\text{dof}}(\text{confidence})`, the chi-square quantile.

    Parameters
    ----------
    confidence : float in (0, 1)
        Probability that a correct association passes the gate, e.g. 0.99.
    dof : int >= 1
        Degrees of freedom: the measurement dimension, 2 for range-bearing.

    Returns
    -------
    float
        The threshold on d^2; ``chi2_gate(0.99, 2)`` is 9.2103...
        (for two degrees of freedom it equals ``-2 ln(1 - confidence)``).
    """
    p = as_probability(confidence, "confidence")
    k = as_positive_int(dof, "dof")
    # The chi-square CDF is the regularised lower incomplete gamma function,
    # F(x; k) = P(k/2, x/2), so its quantile is 2 P^{-1}(k/2, p). This is scipy.stats'
    # own chi2.ppf, called directly: importing scipy.stats costs every kernel ~0.6 s.
    return float(2.0 * special.gammaincinv(k / 2.0, p))
