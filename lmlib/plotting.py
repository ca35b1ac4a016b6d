"""Figures: covariance ellipses and map plots.

Matplotlib is imported inside each function, so ``import lmlib`` stays fast and
headless test runs never touch a display.
"""

from __future__ import annotations

import numpy as np

from ._validation import as_covariance, as_point, as_probability
from .gating import chi2_gate

#: Width of the book's content column in inches at matplotlib's 72 pt per inch. The
#: sphinx-book-theme column is about 610 CSS px at a 1280 px window; a figure this wide
#: is shown at 1:1, so a font of ``n`` pt is displayed at ``n`` pt. A wider figure is
#: scaled down and its fonts shrink with it (a 12 in figure halves them).
COLUMN_WIDTH = 6.3

#: The book-wide matplotlib settings (see :func:`use_book_style`).
BOOK_STYLE = {
    "figure.figsize": (COLUMN_WIDTH, 3.9),
    "figure.dpi": 96,              # 6.3 in * 96 = 605 px: the column's width
    "savefig.dpi": 192,            # figures saved to files at twice that (the notebook's
                                   # inline PNGs are doubled by use_book_style's "retina")
    "figure.constrained_layout.use": True,
    # Sized for a phone: a 390 px screen shows a column-wide figure (605 CSS px) in its
    # 358 px column, at 0.59 of its size, so a font of n pt shows as n * 96/72 * 358/605
    # CSS px. 11.5 pt, the smallest here, shows as 9.1 px there (tests/test_plotting.py
    # checks every stored figure against 9 px) and as 15 px on a laptop.
    "font.size": 12,
    "axes.titlesize": 12.5,
    "axes.labelsize": 12,
    "xtick.labelsize": 11.5,
    "ytick.labelsize": 11.5,
    "legend.fontsize": 11.5,
    "legend.framealpha": 0.85,
    "lines.linewidth": 1.6,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
}


def use_book_style() -> None:
    """Apply the book's figure style: column-wide figures, fonts of at least 11.5 pt (15 CSS
    px on a laptop, 9 CSS px on a 390 px phone).

    Every chapter calls this once, in its first (hidden) cell, so all figures share one
    size, font and colour cycle. Use :func:`figsize` for figures with several panels.
    """
    import matplotlib

    matplotlib.rcParams.update(BOOK_STYLE)
    try:  # the inline backend otherwise crops to the drawn area, changing the shown scale
        from IPython import get_ipython

        ip = get_ipython()
        if ip is not None:
            ip.run_line_magic("config", "InlineBackend.print_figure_kwargs = {'bbox_inches': None}")
            # The inline backend ignores savefig.dpi: "retina" renders each PNG at twice the
            # figure's dpi (1210 px for the column) and tells the page to show it at half
            # that size, so figures stay sharp on high-density screens.
            ip.run_line_magic("config", "InlineBackend.figure_formats = ['retina']")
    except ImportError:
        pass


def figsize(ncols: int = 1, aspect: float = 0.62, nrows: int = 1) -> tuple:
    """A figure size that fits the content column with ``ncols`` panels across.

    At most two panels sit side by side in the book (three would put each at 200 px);
    stack more in rows. ``aspect`` is each panel's height over its width.

    Returns
    -------
    tuple of float
        ``(width, height)`` in inches for ``plt.subplots(figsize=...)``.
    """
    if not isinstance(ncols, int) or isinstance(ncols, bool) or ncols not in (1, 2):
        raise ValueError(f"ncols must be 1 or 2 (panels across the column), got {ncols!r}")
    if not isinstance(nrows, int) or isinstance(nrows, bool) or nrows < 1:
        raise ValueError(f"nrows must be a positive int, got {nrows!r}")
    if not (isinstance(aspect, (int, float)) and 0.1 <= aspect <= 3):
        raise ValueError(f"aspect must be a number in [0.1, 3], got {aspect!r}")
    panel_w = COLUMN_WIDTH / ncols
    return (COLUMN_WIDTH, round(nrows * panel_w * aspect + 0.3 * (nrows - 1), 2))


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
    radius = np.sqrt(chi2_gate(p, 2))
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
        _, ax = plt.subplots(figsize=figsize(1, 0.75))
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
    ax.legend(loc="best")
    if title:
        ax.set_title(title)
    return ax
