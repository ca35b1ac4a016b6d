"""Figures: covariance ellipses and map plots.

Matplotlib is imported inside each function, so ``import lmlib`` stays fast and
headless test runs never touch a display.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from ._validation import as_covariance, as_point, as_probability


def covariance_ellipse(mean, cov, confidence: float = 0.95, n_points: int = 100) -> np.ndarray:
    r"""Boundary of the region that holds ``confidence`` of a 2-D Gaussian.

    The region is :math:`\{\mathbf{m} : (\mathbf{m}-\boldsymbol{\mu})^\top
    \boldsymbol{\Sigma}^{-1}(\mathbf{m}-\boldsymbol{\mu}) \le \chi^2_2(\text{confidence})\}`.

    Returns
    -------
    ndarray, shape (n_points, 2)
        Points on the ellipse, closed (the last equals the first).
    """
    mu = as_point(mean, "mean")
    Sigma = as_covariance(cov, "cov", 2)
    p = as_probability(confidence, "confidence")
    radius = np.sqrt(stats.chi2.ppf(p, 2))
    t = np.linspace(0.0, 2.0 * np.pi, n_points)
    circle = np.column_stack([np.cos(t), np.sin(t)])
    return mu + radius * circle @ np.linalg.cholesky(Sigma).T


def plot_map(ax=None, *, poses=None, landmarks=None, landmap=None, confidence: float = 0.95,
             ellipses: bool = True, title: str | None = None):
    """Plot a path, true landmarks and an estimated map with covariance ellipses.

    Parameters
    ----------
    ax : matplotlib Axes, optional
        Where to draw; a new figure when omitted.
    poses : array_like, shape (K, 3), optional
        The robot path.
    landmarks : array_like, shape (N, 2), optional
        True landmark positions.
    landmap : LandmarkMap, optional
        The estimate: means as dots, each with its ``confidence`` ellipse.

    Returns
    -------
    matplotlib Axes
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(7, 5))
    if poses is not None:
        P = np.asarray(poses, dtype=float)
        ax.plot(P[:, 0], P[:, 1], "-", color="0.5", lw=1.2, label="robot path (known)")
    if landmarks is not None:
        L = np.asarray(landmarks, dtype=float)
        ax.scatter(L[:, 0], L[:, 1], marker="x", s=60, color="k", label="true landmarks", zorder=3)
    if landmap is not None and landmap.n_landmarks:
        ax.scatter(landmap.means[:, 0], landmap.means[:, 1], s=18, color="C3",
                   label="estimated landmarks", zorder=4)
        if ellipses:
            for k, (mu, Sigma) in enumerate(zip(landmap.means, landmap.covs)):
                e = covariance_ellipse(mu, Sigma, confidence)
                ax.plot(e[:, 0], e[:, 1], color="C3", lw=0.8,
                        label=f"{confidence:.0%} ellipses" if k == 0 else None)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    if title:
        ax.set_title(title)
    return ax
