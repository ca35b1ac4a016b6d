r"""Point features from a 2-D laser scan: poles (tree trunks) as range-bearing measurements.

The mapper of the lesson starts from range-bearing measurements of point landmarks. A real
robot gets a laser scan: one range per beam, hitting poles, walls and nothing. This module
closes that gap in four small steps, each a pure function:

1. :func:`simulate_scan`: cast the scanner's beams into a world of circles (poles) and
   line segments (walls); add range noise and dropouts (:func:`simulate_scans`: many
   scans from one pose, the beams cast once).
2. :func:`segment_scan`: split the scan where consecutive points are more than a
   jump distance apart (breakpoint detection) or where a beam returned nothing.
3. :func:`fit_circle`: fit a circle to one segment, first algebraically (the linear
   least-squares fit of Kåsa) and then by Gauss-Newton on the geometric residuals
   :math:`e_i = \lVert \mathbf{p}_i - \mathbf{c} \rVert - a`, with the covariance of
   :math:`(c_x, c_y, a)`; :func:`fit_circles` does the same for many segments of one
   length at once (a Monte Carlo over repeated scans).
   :func:`fit_pole` refines that fit by maximum likelihood in the ranges of the beams.
4. :func:`fit_measurement`: the centre seen from the sensor as a range-bearing
   measurement :math:`\mathbf{z} = \mathbf{h}(\mathbf{0}, \mathbf{c})` with
   :math:`\mathbf{R} = \mathbf{H}\,\boldsymbol{\Sigma}_c\,\mathbf{H}^\top`, where
   :math:`\mathbf{H}` is :func:`lmlib.jacobians.landmark_jacobian` (its one home).

The geometric fit's covariance is first order and its centre is biased toward the sensor
(with noise along the beams its residual grows outward by a second-order term).
:func:`fit_pole` (:func:`fit_poles` vectorised), the fit :func:`extract_features` uses,
refines it by maximum likelihood in range space and leaves out grazing beams. Over the
poles of the book's feature chapter (radii 8 to 25 cm at 1 to 7 m, :math:`\sigma_r` = 1 cm;
``test_feature_covariance_is_honest_over_the_chapters_poles_*`` in ``tests/test_features.py``):

========================  ==================  ======================================
fit                       sigma_r given       sigma_r estimated
========================  ==================  ======================================
geometric (fit_circle)    NEES 2.38, 96.8 %   NEES 1.73, 98.7 % (chi-square gate)
range space (fit_pole)    NEES 2.13, 97.4 %   NEES 1.97, 98.7 % (F(2, nu) gate)
========================  ==================  ======================================

(mean NEES of the centre; share inside the 99 % gate). The estimated-noise case meets
issue 24's target (2 +- 0.1, 99 +- 0.5 % inside the gate that is right for it) at 1 cm;
with ``sigma_r`` given the mean is near 2 but the tails are heavier than chi-square's
(issue 24, item 6 stays open there): at seeds 1 to 7 instead of the tests' 24, mean NEES
1.99 to 2.06 and 97.3 to 98.2 % inside the gate. The cause is the shape of the error, not
its size: the maximum-likelihood centre is skewed along the line of sight, which no
Gaussian covariance describes (see "Why the tails stay heavy" in :func:`fit_poles`).
Over those eight seeds the share inside the gate spreads by 0.33 % (standard deviation),
twice the 0.17 % of independent draws that the tests' comments assume: the 40 scans of
one heading share its beam geometry (the mean's 0.045, or 0.026 without seed 24, agrees
with their 0.034). The grazing-beam cut costs
precision: the centre's standard deviation along the line of sight is 46 % (25 cm pole)
and 64 % (15 cm) larger than the geometric fit's at 1 m, 23 % (25 cm) at 3 m; and fits
with fewer than 3 kept beams (6 with the noise estimated) are refused: 3,397 and 3,117 of
the 3,570 fits the geometric route keeps remain.
At 3 cm noise (``_feature_nees(..., sigma_r=0.03)`` in the tests) the range-space fit gives
NEES 2.07 and 97.3 % (sigma_r given; geometric 6.70 and 78.6 %) but keeps only 1,642 of
3,073 fits: on small poles too few beams stay within the cut. With the noise estimated,
3 cm gives mean NEES 2.37 and 98.0 % inside the F(2, nu) gate (1,443 fits): the
estimated-noise case meets issue 24's target at 1 cm only.

:func:`extract_features` chains 2-4 and rejects segments that are not poles (too few points,
radius outside the expected range, residuals larger than the noise explains, or an arc that
bulges away from the sensor).

All coordinates of a scan are in the **sensor frame** (x forward, y to the left, metres);
bearings are in radians, counter-clockwise, 0 straight ahead.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._validation import as_float_array, as_pose, as_positive, as_positive_int
from .jacobians import landmark_jacobian
from .sensor import range_bearing


class PoleWorld(NamedTuple):
    """Poles (circles) and walls (segments) in the world frame.

    Attributes
    ----------
    centres : ndarray, shape (P, 2)
        Pole centres [m]: the landmarks a map should hold.
    radii : ndarray, shape (P,)
        Pole radii [m].
    walls : ndarray, shape (W, 2, 2)
        Wall segments, each as its two end points [m].
    """

    centres: np.ndarray
    radii: np.ndarray
    walls: np.ndarray


class LaserScanner(NamedTuple):
    """A planar laser scanner.

    Attributes
    ----------
    n_beams : int
        Number of beams, evenly spread over the field of view (both ends included).
    fov : float
        Field of view [rad], centred on the heading.
    max_range : float
        Largest range that returns [m]; farther hits give no return.
    sigma_r : float
        Standard deviation of the range noise [m].
    dropout : float
        Probability that a beam returns nothing although it hit something.
    """

    n_beams: int = 361
    fov: float = np.pi
    max_range: float = 8.0
    sigma_r: float = 0.01
    dropout: float = 0.02

    def bearings(self) -> np.ndarray:
        """Beam bearings in the sensor frame [rad], shape (n_beams,)."""
        return np.linspace(-self.fov / 2, self.fov / 2, self.n_beams)


class Scan(NamedTuple):
    """One laser scan in the sensor frame.

    Attributes
    ----------
    bearings : ndarray, shape (n,)
        Beam bearings [rad].
    ranges : ndarray, shape (n,)
        Measured ranges [m]; NaN where the beam returned nothing.
    """

    bearings: np.ndarray
    ranges: np.ndarray

    def points(self) -> np.ndarray:
        """Cartesian end points in the sensor frame, shape (n, 2); NaN rows for no return."""
        return np.column_stack([self.ranges * np.cos(self.bearings), self.ranges * np.sin(self.bearings)])


class CircleFit(NamedTuple):
    """A circle fitted to the points of one scan segment (sensor frame).

    Attributes
    ----------
    centre : ndarray, shape (2,)
        Centre :math:`\\mathbf{c}` [m].
    radius : float
        Radius :math:`a` [m].
    cov : ndarray, shape (3, 3)
        Covariance of :math:`(c_x, c_y, a)` [m²].
    rms : float
        Root mean square of the geometric residuals [m].
    n_points : int
        Number of points fitted.
    """

    centre: np.ndarray
    radius: float
    cov: np.ndarray
    rms: float
    n_points: int


class Features(NamedTuple):
    """Pole features extracted from one scan.

    Attributes
    ----------
    z : ndarray, shape (K, 2)
        Range-bearing measurement of each pole centre, ``(r [m], phi [rad])``.
    R : ndarray, shape (K, 2, 2)
        The measurement covariance of each, propagated from its circle fit.
    fits : list of CircleFit
        The fits they came from, in scan order.
    """

    z: np.ndarray
    R: np.ndarray
    fits: list


# ----------------------------------------------------------------------------- validation


def _as_world(world) -> PoleWorld:
    if not isinstance(world, PoleWorld):
        raise TypeError(f"world must be a lmlib.features.PoleWorld, got {type(world).__name__}")
    centres = as_float_array(world.centres, "world.centres", (None, 2))
    radii = as_float_array(world.radii, "world.radii", (centres.shape[0],))
    if np.any(radii <= 0):
        raise ValueError("world.radii must all be positive")
    walls = as_float_array(world.walls, "world.walls", (None, 2, 2))
    return PoleWorld(centres, radii, walls)


def _as_scanner(scanner) -> LaserScanner:
    if not isinstance(scanner, LaserScanner):
        raise TypeError(f"scanner must be a lmlib.features.LaserScanner, got {type(scanner).__name__}")
    n = as_positive_int(scanner.n_beams, "scanner.n_beams")
    if n < 2:
        raise ValueError(f"scanner.n_beams must be at least 2, got {n}")
    fov = as_positive(scanner.fov, "scanner.fov")
    if fov > 2 * np.pi:
        raise ValueError(f"scanner.fov must be at most 2*pi rad, got {fov}")
    dropout = float(scanner.dropout)
    if isinstance(scanner.dropout, bool) or not 0.0 <= dropout < 1.0:
        raise ValueError(f"scanner.dropout must be a probability in [0, 1), got {scanner.dropout!r}")
    sigma_r = float(scanner.sigma_r)
    if isinstance(scanner.sigma_r, bool) or not (np.isfinite(sigma_r) and sigma_r >= 0):
        raise ValueError(f"scanner.sigma_r must be a finite number >= 0, got {scanner.sigma_r!r}")
    return LaserScanner(n, fov, as_positive(scanner.max_range, "scanner.max_range"), sigma_r, dropout)


def _as_scan(scan) -> Scan:
    if not isinstance(scan, Scan):
        raise TypeError(f"scan must be a lmlib.features.Scan, got {type(scan).__name__}")
    bearings = as_float_array(scan.bearings, "scan.bearings", (None,))
    ranges = np.asarray(scan.ranges, dtype=float)
    if ranges.shape != bearings.shape:
        raise ValueError(f"scan.ranges must have the shape of scan.bearings {bearings.shape}, "
                         f"got {ranges.shape}")
    if np.any(np.isinf(ranges)) or np.any(ranges[~np.isnan(ranges)] <= 0):
        raise ValueError("scan.ranges must be positive, or NaN for no return")
    return Scan(bearings, ranges)


def _check_sigma_r(sigma_r) -> None:
    """A fit's ``sigma_r``: None (estimate the noise) or a finite number >= 0 [m]."""
    if sigma_r is None:
        return
    if isinstance(sigma_r, bool) or not isinstance(sigma_r, (int, float, np.floating, np.integer)):
        raise TypeError(f"sigma_r must be a number or None, got {type(sigma_r).__name__}")
    if not (np.isfinite(sigma_r) and sigma_r >= 0):
        raise ValueError(f"sigma_r must be a finite number >= 0, got {sigma_r!r}")


# ----------------------------------------------------------------------------- simulation


def _ray_circle(origin, directions, centres, radii) -> np.ndarray:
    """Distance along each ray to each circle (inf where it misses); shape (n, P)."""
    oc = origin - centres                                  # (P, 2)
    b = directions @ oc.T                                  # (n, P): d . (o - c)
    k = np.sum(oc * oc, axis=1) - radii**2                 # (P,)
    disc = b * b - k
    with np.errstate(invalid="ignore"):
        t = -b - np.sqrt(disc)                             # the near intersection
    hit = (disc >= 0) & (t > 0) & (k > 0)                  # k <= 0: the sensor is inside
    return np.where(hit, t, np.inf)


def _ray_segment(origin, directions, walls) -> np.ndarray:
    """Distance along each ray to each wall segment (inf where it misses); shape (n, W)."""
    a = walls[:, 0, :]                                     # (W, 2)
    e = walls[:, 1, :] - a                                 # (W, 2)
    ao = a - origin
    # Solve t d - s e = a - o for (t, s) with Cramer's rule; cross(u, v) = u_x v_y - u_y v_x.
    det = directions[:, None, 0] * (-e[None, :, 1]) - directions[:, None, 1] * (-e[None, :, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ao[None, :, 0] * (-e[None, :, 1]) - ao[None, :, 1] * (-e[None, :, 0])) / det
        s = (directions[:, None, 0] * ao[None, :, 1] - directions[:, None, 1] * ao[None, :, 0]) / det
    hit = (np.abs(det) > 1e-12) & (t > 0) & (s >= 0) & (s <= 1)
    return np.where(hit, t, np.inf)


def true_ranges(pose, world: PoleWorld, bearings) -> np.ndarray:
    """Noise-free range of each beam to the first pole or wall it meets (inf: nothing).

    Parameters
    ----------
    pose : array_like, shape (3,)
        Sensor pose ``(x, y, theta)`` in the world frame.
    world : PoleWorld
    bearings : array_like, shape (n,)
        Beam bearings in the sensor frame [rad].

    Returns
    -------
    ndarray, shape (n,)
    """
    x = as_pose(pose)
    w = _as_world(world)
    phi = as_float_array(bearings, "bearings", (None,))
    psi = x[2] + phi
    d = np.column_stack([np.cos(psi), np.sin(psi)])
    t = np.full(phi.shape, np.inf)
    if len(w.radii):
        t = np.minimum(t, _ray_circle(x[:2], d, w.centres, w.radii).min(axis=1))
    if len(w.walls):
        t = np.minimum(t, _ray_segment(x[:2], d, w.walls).min(axis=1))
    return t


def simulate_scan(pose, world: PoleWorld, scanner: LaserScanner, rng: np.random.Generator) -> Scan:
    """One noisy scan of ``world`` from ``pose``.

    Each beam's range is the distance to the first pole or wall it meets, plus
    :math:`\\mathcal{N}(0, \\sigma_r^2)`; beams that meet nothing within ``max_range``, and a
    random ``dropout`` share of the others, return NaN.

    Parameters
    ----------
    pose : array_like, shape (3,)
        Sensor pose in the world frame.
    world : PoleWorld
    scanner : LaserScanner
    rng : numpy.random.Generator
        The source of noise (seed it for reproducible scans).

    Returns
    -------
    Scan
    """
    return simulate_scans(pose, world, scanner, rng, 1)[0]     # the noise model's one home


def simulate_scans(pose, world: PoleWorld, scanner: LaserScanner, rng: np.random.Generator,
                   n_scans: int) -> list:
    """Many noisy scans of ``world`` from one ``pose`` (a Monte Carlo's repeated scans).

    The same scans as ``[simulate_scan(pose, world, scanner, rng) for _ in range(n_scans)]``,
    bit for bit and leaving ``rng`` in the same state: the noise is drawn scan by scan in the
    same order, but the beams are cast once, since the noise-free ranges do not change
    between scans from one pose (``tests/test_features.py`` checks the two against each
    other).

    Parameters
    ----------
    pose : array_like, shape (3,)
        Sensor pose in the world frame, the same for every scan.
    world : PoleWorld
    scanner : LaserScanner
    rng : numpy.random.Generator
        The source of noise (seed it for reproducible scans).
    n_scans : int
        Number of scans, at least 1.

    Returns
    -------
    list of Scan
        The scans in the order they were drawn.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    sc = _as_scanner(scanner)
    n_scans = as_positive_int(n_scans, "n_scans")
    phi = sc.bearings()
    t = true_ranges(pose, world, phi)
    normal = np.empty((n_scans, len(t)))
    lost = np.empty((n_scans, len(t)), dtype=bool)
    for k in range(n_scans):              # the draws of simulate_scan, in its order
        normal[k] = rng.standard_normal(t.shape)
        lost[k] = rng.random(t.shape) < sc.dropout
    noisy = t + sc.sigma_r * normal
    valid = np.isfinite(t) & (t <= sc.max_range) & ~lost & (noisy > 0)
    ranges = np.where(valid, noisy, np.nan)
    return [Scan(phi.copy(), r) for r in ranges]


# ----------------------------------------------------------------------------- segmentation


def segment_scan(scan: Scan, jump: float = 0.2, min_points: int = 3, max_gap: int = 2) -> list:
    """Split a scan into segments of consecutive returns (jump-distance breakpoints).

    A segment ends where two consecutive returns are more than ``jump`` apart (Euclidean
    distance in the sensor frame), or where more than ``max_gap`` beams in a row returned
    nothing. Bridging a short run of dropouts keeps one pole one segment: a pole cut in two
    by a lost beam would otherwise be fitted, and mapped, twice.

    Parameters
    ----------
    scan : Scan
    jump : float
        Breakpoint distance [m]. It must exceed the spacing of neighbouring points on one
        object (about ``r * dphi``: 0.035 m at 8 m with 0.5 degree beams) and stay below
        the gap between objects.
    min_points : int
        Segments with fewer points are dropped.
    max_gap : int
        Longest run of missing returns bridged inside one segment (0: every missing
        return ends a segment).

    Returns
    -------
    list of ndarray of int
        Beam indices of the returns of each segment, in scan order.
    """
    s = _as_scan(scan)
    jump = as_positive(jump, "jump")
    min_points = as_positive_int(min_points, "min_points")
    if isinstance(max_gap, bool) or not isinstance(max_gap, (int, np.integer)) or max_gap < 0:
        raise ValueError(f"max_gap must be an integer >= 0, got {max_gap!r}")
    p = s.points()
    valid = np.flatnonzero(~np.isnan(s.ranges))
    # Consecutive returns: a break where more than max_gap beams are missing between them
    # or where they lie more than jump apart.
    step = p[valid[1:]] - p[valid[:-1]]
    breaks = (np.diff(valid) - 1 > max_gap) | (np.hypot(step[:, 0], step[:, 1]) > jump)
    runs = np.split(valid, np.flatnonzero(breaks) + 1)
    return [run for run in runs if len(run) >= min_points]


# ----------------------------------------------------------------------------- circle fit


def fit_circle_algebraic(points) -> tuple:
    """Kåsa's algebraic circle fit: linear least squares for :math:`x^2+y^2+Dx+Ey+F=0`.

    Fast and closed-form, but biased toward small radii on short arcs; :func:`fit_circle`
    uses it as the starting point of the geometric fit.

    Parameters
    ----------
    points : array_like, shape (n, 2), n >= 3

    Returns
    -------
    centre : ndarray, shape (2,)
    radius : float
    """
    P = as_float_array(points, "points", (None, 2))
    if len(P) < 3:
        raise ValueError(f"points must hold at least 3 points to fit a circle, got {len(P)}")
    shift = P.mean(axis=0)                      # centring keeps the system well conditioned
    Q = P - shift
    A = np.column_stack([Q, np.ones(len(Q))])
    b = -(Q**2).sum(axis=1)
    (D, E, F), _, rank, _ = np.linalg.lstsq(A, b, rcond=None)
    if rank < 3:
        raise ValueError("points are collinear or degenerate: no circle fits them")
    c = np.array([-D / 2, -E / 2])
    rho2 = c @ c - F
    if not np.isfinite(rho2) or rho2 <= 0:
        raise ValueError("points are collinear or degenerate: no circle fits them")
    return c + shift, float(np.sqrt(rho2))


def _residuals(P, c, rho):
    diff = P - c
    dist = np.hypot(diff[:, 0], diff[:, 1])
    return dist - rho, diff, dist


def fit_circle(points, sigma_r: float | None = None, origin=(0.0, 0.0), max_iter: int = 50) -> CircleFit:
    r"""Geometric least-squares circle fit with the covariance of centre and radius.

    Minimises :math:`\sum_i e_i^2`, :math:`e_i = \lVert\mathbf{p}_i-\mathbf{c}\rVert-a`,
    by Gauss-Newton from :func:`fit_circle_algebraic`. With the residual Jacobian
    :math:`\mathbf{J}` (rows :math:`[-\mathbf{n}_i^\top, -1]`, :math:`\mathbf{n}_i` the unit
    vector from the centre to point :math:`i`), the covariance of
    :math:`\boldsymbol{\beta} = (c_x, c_y, a)` is, to first order,

    .. math::
        \boldsymbol{\Sigma}_\beta = (\mathbf{J}^\top\mathbf{J})^{-1}
        \mathbf{J}^\top \mathbf{V} \mathbf{J} (\mathbf{J}^\top\mathbf{J})^{-1},

    where :math:`\mathbf{V}` is the covariance of the residuals. A laser's noise is along its
    beam: a range error :math:`\delta r` moves point :math:`i` by :math:`\delta r\,\mathbf{b}_i`
    (:math:`\mathbf{b}_i` the beam direction from ``origin``), which changes :math:`e_i` by
    :math:`\delta r\,\mathbf{b}_i^\top\mathbf{n}_i`; so with ``sigma_r`` given,
    :math:`\mathbf{V} = \sigma_r^2\,\mathrm{diag}((\mathbf{b}_i^\top\mathbf{n}_i)^2)`. Without
    it, the residuals are taken as independent with a common variance
    :math:`s^2 = \sum_i e_i^2/(n-3)` and
    :math:`\boldsymbol{\Sigma}_\beta = s^2(\mathbf{J}^\top\mathbf{J})^{-1}`.

    Parameters
    ----------
    points : array_like, shape (n, 2), n >= 3
        The segment's end points [m].
    sigma_r : float, optional
        Range noise of the scanner [m]; omit to estimate the noise from the residuals
        (needs n >= 4).
    origin : array_like, shape (2,)
        Where the beams come from (the sensor), in the frame of ``points``.
    max_iter : int
        Gauss-Newton iterations at most. It stops when every component of the step is below
        1e-12 (relative to the radius, if larger than 1 m): a well-sampled arc needs a handful
        of iterations, a short noisy arc up to about 40 (exercise 9's test arcs take 7 to 40).

    Returns
    -------
    CircleFit
    """
    P = as_float_array(points, "points", (None, 2))
    o = as_float_array(origin, "origin", (2,))
    _check_sigma_r(sigma_r)
    if sigma_r is None and len(P) < 4:
        raise ValueError("estimating the noise needs at least 4 points; pass sigma_r for 3")
    max_iter = as_positive_int(max_iter, "max_iter")
    c, rho = fit_circle_algebraic(P)
    for _ in range(max_iter):
        e, diff, dist = _residuals(P, c, rho)
        if np.any(dist == 0):
            raise ValueError("a point lies on the circle's centre: the fit is degenerate")
        J = np.column_stack([-diff / dist[:, None], -np.ones(len(P))])
        step, _, rank, _ = np.linalg.lstsq(J, -e, rcond=None)
        if rank < 3:
            raise ValueError("points are (nearly) collinear: centre and radius are not determined")
        c, rho = c + step[:2], rho + step[2]
        if np.max(np.abs(step)) < 1e-12 * max(1.0, abs(rho)):
            break
    e, diff, dist = _residuals(P, c, rho)
    U = diff / dist[:, None]
    J = np.column_stack([-U, -np.ones(len(P))])
    JtJ = J.T @ J
    if not np.isfinite(rho) or np.linalg.cond(JtJ) > 1e12:
        # A nearly straight segment: centre and radius run off together along the normal.
        raise ValueError("points are (nearly) collinear: centre and radius are not determined")
    JtJ_inv = np.linalg.inv(JtJ)
    if sigma_r is not None:
        beams = P - o
        beams /= np.hypot(beams[:, 0], beams[:, 1])[:, None]
        v = float(sigma_r) ** 2 * np.sum(beams * U, axis=1) ** 2
        cov = JtJ_inv @ (J.T * v) @ J @ JtJ_inv
    else:
        cov = float(e @ e) / (len(P) - 3) * JtJ_inv
    cov = 0.5 * (cov + cov.T)
    return CircleFit(c, float(abs(rho)), cov, float(np.sqrt(np.mean(e**2))), len(P))


def fit_circles(points, sigma_r: float | None = None, origin=(0.0, 0.0), max_iter: int = 50) -> list:
    """:func:`fit_circle` on many segments of one length at once (a Monte Carlo's repeated scans).

    The same Gauss-Newton iteration from the same algebraic start and the same covariance,
    vectorised over the segments; each segment stops iterating when its own step is
    negligible, as in :func:`fit_circle`. The step solves the normal equations where
    :func:`fit_circle` calls ``lstsq``, so the results agree with it to round-off
    (``tests/test_features.py`` checks them against it), not bit for bit.

    Parameters
    ----------
    points : array_like, shape (K, n, 2), n >= 3
        The end points of K segments of n points each [m].
    sigma_r, origin, max_iter
        As in :func:`fit_circle`.

    Returns
    -------
    list of CircleFit
        One fit per segment, in order.
    """
    P = as_float_array(points, "points", (None, None, 2))
    o = as_float_array(origin, "origin", (2,))
    K, n = P.shape[:2]
    if n < 3:
        raise ValueError(f"points must hold at least 3 points per segment to fit a circle, got {n}")
    _check_sigma_r(sigma_r)
    if sigma_r is None and n < 4:
        raise ValueError("estimating the noise needs at least 4 points; pass sigma_r for 3")
    max_iter = as_positive_int(max_iter, "max_iter")
    if K == 0:
        return []
    start = [fit_circle_algebraic(p) for p in P]
    c = np.array([cs for cs, _ in start])
    rho = np.array([r for _, r in start])
    active = np.ones(K, dtype=bool)
    minus_one = -np.ones((K, n, 1))

    def jacobian(c, rho):
        diff = P - c[:, None, :]
        dist = np.hypot(diff[..., 0], diff[..., 1])
        if np.any(dist == 0):
            raise ValueError("a point lies on the circle's centre: the fit is degenerate")
        U = diff / dist[..., None]
        return dist - rho[:, None], U, np.concatenate([-U, minus_one], axis=2)

    for _ in range(max_iter):
        e, _, J = jacobian(c, rho)
        Jt = J.transpose(0, 2, 1)
        try:
            step = np.linalg.solve(Jt @ J, -(Jt @ e[..., None]))[..., 0]
        except np.linalg.LinAlgError:
            raise ValueError("points are (nearly) collinear: centre and radius are not determined") from None
        step[~active] = 0.0
        c, rho = c + step[:, :2], rho + step[:, 2]
        active &= ~(np.max(np.abs(step), axis=1) < 1e-12 * np.maximum(1.0, np.abs(rho)))
        if not active.any():
            break
    e, U, J = jacobian(c, rho)
    Jt = J.transpose(0, 2, 1)
    JtJ = Jt @ J
    if not np.all(np.isfinite(rho)) or np.any(np.linalg.cond(JtJ) > 1e12):
        raise ValueError("points are (nearly) collinear: centre and radius are not determined")
    JtJ_inv = np.linalg.inv(JtJ)
    if sigma_r is not None:
        beams = P - o
        beams /= np.hypot(beams[..., 0], beams[..., 1])[..., None]
        v = float(sigma_r) ** 2 * np.sum(beams * U, axis=2) ** 2
        cov = JtJ_inv @ (Jt * v[:, None, :]) @ J @ JtJ_inv
    else:
        cov = (np.sum(e * e, axis=1) / (n - 3))[:, None, None] * JtJ_inv
    cov = 0.5 * (cov + cov.transpose(0, 2, 1))
    rms = np.sqrt(np.mean(e**2, axis=1))
    return [CircleFit(c[k], float(abs(rho[k])), cov[k], float(rms[k]), n) for k in range(K)]


# ----------------------------------------------------------------------------- range-space fit

MAX_INCIDENCE = np.deg2rad(65.0)   # see fit_poles: the beams that count


def _range_model(D, c, a):
    r"""Range along each beam to the circle, its Jacobian and the cosine of the incidence.

    For a beam of unit direction :math:`\mathbf{b}_i` from the sensor and
    :math:`\mathbf{u} = \mathbf{c} - \mathbf{o}`, with :math:`t_i = \mathbf{b}_i^\top\mathbf{u}`
    (along the beam) and :math:`q_i = \mathbf{b}_i \times \mathbf{u}` (across it), the beam
    meets the circle first at :math:`r_i = t_i - s_i`, :math:`s_i = \sqrt{a^2 - q_i^2}`; and
    :math:`\cos\alpha_i = s_i / a` is the cosine of its incidence on the surface.

    Parameters
    ----------
    D : ndarray, shape (K, n, 2)
        Points minus the sensor's position [m].
    c : ndarray, shape (K, 2)
        Centres minus the sensor's position [m].
    a : ndarray, shape (K,)
        Radii [m].

    Returns
    -------
    m : ndarray, shape (K, n)
        Measured ranges :math:`\lVert\mathbf{p}_i - \mathbf{o}\rVert` [m].
    r : ndarray, shape (K, n)
        Predicted ranges [m] (the closest approach :math:`t_i` where a beam misses).
    J : ndarray, shape (K, n, 3)
        :math:`\partial r_i/\partial(c_x, c_y, a) = [\mathbf{b}_i + (q_i/s_i)\mathbf{b}_i^\perp,
        -a/s_i]` (zero where the beam misses).
    cos_inc : ndarray, shape (K, n)
        :math:`\cos\alpha_i` (0 where the beam misses).
    """
    m = np.hypot(D[..., 0], D[..., 1])
    b = D / m[..., None]
    t = b[..., 0] * c[:, None, 0] + b[..., 1] * c[:, None, 1]
    q = b[..., 0] * c[:, None, 1] - b[..., 1] * c[:, None, 0]
    h = a[:, None] ** 2 - q**2
    hit = h > 0
    s = np.sqrt(np.where(hit, h, 1.0))
    r = np.where(hit, t - s, t)
    k = np.where(hit, q / s, 0.0)
    J = np.stack([b[..., 0] - k * b[..., 1], b[..., 1] + k * b[..., 0],
                  np.where(hit, -a[:, None] / s, 0.0)], axis=2)
    cos_inc = np.where(hit, s / np.abs(a)[:, None], 0.0)
    return m, r, J, cos_inc


def fit_poles(points, sigma_r: float | None = None, origin=(0.0, 0.0),
              max_incidence: float = MAX_INCIDENCE, max_iter: int = 20) -> list:
    r"""Maximum-likelihood circle fits in range space, for scan points of poles (vectorised).

    A laser's noise is along its beam, so the likelihood of a circle :math:`(\mathbf{c}, a)`
    is a least-squares problem in the ranges: minimise
    :math:`\sum_i w_i\,(m_i - r_i(\mathbf{c}, a))^2`, :math:`m_i` the measured range of beam
    :math:`i` and :math:`r_i` the range at which that beam meets the circle (see
    :func:`_range_model`). Gauss-Newton starts from the geometric fit of :func:`fit_circles`,
    which is biased toward the sensor (its residual :math:`\lVert\mathbf{p}_i-\mathbf{c}\rVert-a`
    grows by :math:`\delta r^2\sin^2\alpha_i/(2a)` for a range error :math:`\delta r`, always
    outward); the range-space fit has no such term.

    **Grazing beams.** :math:`\partial r_i/\partial\mathbf{c}` grows as :math:`1/\cos\alpha_i`:
    near the limb the range is a strongly nonlinear function of the centre, and the
    first-order information :math:`\mathbf{J}^\top\mathbf{J}/\sigma_r^2` counts such a beam as
    far more informative than it is (the second-order term
    :math:`\tfrac12\,\delta q^2\,a^2/s_i^3` is no longer small next to :math:`\sigma_r` once
    :math:`s_i` is a few times :math:`\sigma_c`). Beams whose incidence at the current estimate
    exceeds ``max_incidence`` (65 degrees: :math:`\cos\alpha < 0.42`, the outer 9 % of a
    pole's width) get :math:`w_i = 0`, in the estimate and in its covariance alike; the others
    :math:`w_i = 1`. The angle is a measured compromise, not a derived one: over the chapter's
    poles a wider cut (80 degrees) leaves the covariance optimistic (mean NEES 2.42), a
    narrower one (55 degrees) makes it pessimistic on average (1.86) and costs precision, and
    neither brings the share inside the 99 % gate above 98.1 %.
    The covariance is then the Cramér-Rao one of the kept beams,

    .. math::
        \boldsymbol{\Sigma}_\beta = \sigma^2(\mathbf{J}^\top\mathbf{W}\mathbf{J})^{-1}.

    **Why the tails stay heavy** (``sigma_r`` given). The centre lies a radius behind the
    arc, and the radius is a nonlinear function of the ranges (like :math:`1/\kappa` of a
    curvature :math:`\kappa` the ranges fix nearly linearly, and more so through the outer
    kept beams, whose range is quadratic in :math:`\delta a` with coefficient
    :math:`q_i^2/(2 s_i^3)`). So the estimate's error along the line of sight is skewed
    toward the far side, even where its variance is right. On a 25 cm pole at 3 m with the
    17 beams chosen once from the noise-free geometry (no selection by the noise), the
    standard deviations of 10,000 fits match this covariance to 1 %, yet only 98.3 % of the
    :math:`d^2` fall inside chi-square's 99 % gate: the line-of-sight error has skewness
    0.55 (``test_the_known_noise_tails_come_from_the_skew_of_the_ml_centre_not_its_covariance``).
    A covariance computed from the data cannot repair a skew: expanding :math:`d^2` to third
    order in the noise, its odd (cubic) term is the same for every smooth function of the
    data that is the right covariance wherever the truth lies (it is then the information at
    the estimate to first order, and its derivative is fixed with it); only the information
    at the truth, which no fit can compute, flips its sign, and the two measure alike. A
    uniform inflation that holds even 98.5 % in the gate pulls the mean to 1.7 to 1.8
    (``np.quantile(d2, 0.985) / 9.21`` on the d2 of ``_feature_nees`` in the tests, at 1
    and 3 cm). Measured over the chapter's poles with a scratch variant of this fit, and
    rejected for that reason (none reaches 98.2 % with the mean in 2 +- 0.1): beams chosen
    from the true incidence or from the segment's angular extent, the information at the
    truth, a second-order (curvature) bias correction, and the second-order mean square
    error :math:`\sigma^2\mathbf{A}^{-1} + E[\boldsymbol\delta_2\boldsymbol\delta_2^\top]`
    (the mean in the band at 1 cm but not the share; too large at 3 cm, where the expansion
    no longer holds).

    **Estimated noise.** Without ``sigma_r``, :math:`\hat\sigma^2 = \sum_i w_i e_i^2/\nu` with
    :math:`\nu = m - 3` degrees of freedom (:math:`m` kept beams); every range residual has the
    same variance, whatever the incidence, which is why the estimate is taken in range space.
    Then :math:`d^2/2` of the centre follows :math:`F(2, \nu)`, of mean :math:`\nu/(\nu-2)`,
    not :math:`\chi^2_2/2`: the covariance is scaled by :math:`\nu/(\nu-2)` (the Student-t
    covariance), so that the mean NEES is 2. Its tails stay those of :math:`F(2,\nu)`: the
    gate that keeps 99 % of such a feature is :math:`2\,F_{0.99}(2,\nu)\,(\nu-2)/\nu`
    (:math:`F_p(2,\nu) = \tfrac{\nu}{2}((1-p)^{-2/\nu}-1)`), wider than chi-square's 9.21 for a
    short arc (about 97 % of d^2 fall inside 9.21 at :math:`\nu = 5`).

    Parameters
    ----------
    points : array_like, shape (K, n, 2), n >= 3
        The end points of K segments of n returns each [m], each on its beam from ``origin``.
    sigma_r : float, optional
        Range noise of the scanner [m]; omit to estimate it (needs 6 kept beams or more).
    origin : array_like, shape (2,)
        The sensor's position, in the frame of ``points``.
    max_incidence : float
        Largest incidence [rad] of a beam that counts, in (0, pi/2).
    max_iter : int
        Gauss-Newton iterations at most (a handful suffice from the geometric fit).

    Returns
    -------
    list of CircleFit
        One fit per segment; ``rms`` is the RMS range residual of the kept beams and
        ``n_points`` their number.

    Raises
    ------
    ValueError
        Where :func:`fit_circles` does, or when fewer than 3 beams (6 with the noise
        estimated) stay within ``max_incidence``.
    """
    P = as_float_array(points, "points", (None, None, 2))
    o = as_float_array(origin, "origin", (2,))
    _check_sigma_r(sigma_r)
    max_inc = float(max_incidence)
    if not 0.0 < max_inc < np.pi / 2:
        raise ValueError(f"max_incidence must be an angle in (0, pi/2) rad, got {max_incidence!r}")
    max_iter = as_positive_int(max_iter, "max_iter")
    if len(P) == 0:
        return []
    start = fit_circles(P, sigma_r=1.0, origin=o)          # sigma_r: only the start is used
    D = P - o
    if np.any(np.hypot(D[..., 0], D[..., 1]) == 0):
        raise ValueError("a point lies on the origin: it is on no beam")
    c = np.array([f.centre for f in start]) - o
    a = np.array([f.radius for f in start])
    cos_min = np.cos(max_inc)
    need = 3 if sigma_r is not None else 6
    for _ in range(max_iter):
        m, r, J, cos_inc = _range_model(D, c, a)
        w = (cos_inc > cos_min).astype(float)
        Jt = J.transpose(0, 2, 1)
        A = (Jt * w[:, None, :]) @ J
        if np.any(w.sum(axis=1) < 3):
            break                                          # reported below
        step = np.linalg.solve(A, (Jt @ (w * (m - r))[..., None]))[..., 0]
        c, a = c + step[:, :2], a + step[:, 2]
        if np.all(np.max(np.abs(step), axis=1) < 1e-10):
            break
    m, r, J, cos_inc = _range_model(D, c, a)
    w = cos_inc > cos_min
    kept = w.sum(axis=1)
    if np.any(kept < need):
        raise ValueError(f"fewer than {need} beams meet the fitted circle at an incidence below "
                         f"max_incidence: the pole is not determined")
    e = np.where(w, m - r, 0.0)
    Jt = J.transpose(0, 2, 1)
    A = (Jt * w[:, None, :]) @ J
    if not np.all(np.isfinite(a)) or np.any(np.linalg.cond(A) > 1e12):
        raise ValueError("points are (nearly) collinear: centre and radius are not determined")
    A_inv = np.linalg.inv(A)
    if sigma_r is not None:
        var = np.full(len(P), float(sigma_r) ** 2)
    else:
        nu = kept - 3.0
        var = np.sum(e * e, axis=1) / nu * nu / (nu - 2.0)
    cov = var[:, None, None] * A_inv
    cov = 0.5 * (cov + cov.transpose(0, 2, 1))
    rms = np.sqrt(np.sum(e * e, axis=1) / kept)
    return [CircleFit(c[k] + o, float(abs(a[k])), cov[k], float(rms[k]), int(kept[k]))
            for k in range(len(P))]


def fit_pole(points, sigma_r: float | None = None, origin=(0.0, 0.0),
             max_incidence: float = MAX_INCIDENCE, max_iter: int = 20) -> CircleFit:
    """:func:`fit_poles` on one segment: points of shape (n, 2), one CircleFit."""
    P = as_float_array(points, "points", (None, 2))
    return fit_poles(P[None], sigma_r=sigma_r, origin=origin, max_incidence=max_incidence,
                     max_iter=max_iter)[0]


# ----------------------------------------------------------------------------- measurements


def fit_measurement(fit: CircleFit) -> tuple:
    r"""The fitted centre as a range-bearing measurement and its covariance.

    :math:`\mathbf{z} = \mathbf{h}(\mathbf{0}, \mathbf{c})` (the sensor at the origin of its
    own frame) and, to first order,
    :math:`\mathbf{R} = \mathbf{H}\,\boldsymbol{\Sigma}_c\,\mathbf{H}^\top` with
    :math:`\mathbf{H} = \partial\mathbf{h}/\partial\mathbf{m}` at :math:`\mathbf{c}` and
    :math:`\boldsymbol{\Sigma}_c` the centre block of the fit's covariance.

    Returns
    -------
    z : ndarray, shape (2,)
    R : ndarray, shape (2, 2)
    """
    if not isinstance(fit, CircleFit):
        raise TypeError(f"fit must be a lmlib.features.CircleFit, got {type(fit).__name__}")
    sensor = np.zeros(3)
    z = range_bearing(sensor, fit.centre)
    H = landmark_jacobian(sensor, fit.centre)
    R = H @ fit.cov[:2, :2] @ H.T
    return z, 0.5 * (R + R.T)


def is_pole(fit: CircleFit, points, radius_range=(0.05, 0.5), max_rms: float = 0.05,
            max_sd: float = 0.05) -> bool:
    """Whether a fitted segment looks like a pole seen from outside, well enough to map.

    A pole's arc faces the sensor: its centre lies beyond the points (farther than their
    mean range). Walls give huge radii or arcs that bulge away; corners and clutter give
    residuals the noise cannot explain. A far pole hit by a handful of beams is a pole, but
    its centre is poorly determined (standard deviations of centimetres to decimetres, with
    heavier tails than its covariance says): ``max_sd`` drops such fits rather than hand the
    mapper a measurement it would gate badly.

    Parameters
    ----------
    fit : CircleFit
    points : array_like, shape (n, 2)
        The segment's points, sensor frame.
    radius_range : (float, float)
        Accepted radii [m].
    max_rms : float
        Largest accepted RMS residual [m] (a few times the range noise).
    max_sd : float
        Largest accepted standard deviation of the centre along any direction [m]
        (the square root of the largest eigenvalue of its covariance).
    """
    P = as_float_array(points, "points", (None, 2))
    lo, hi = (as_positive(v, "radius_range") for v in radius_range)
    if not lo < hi:
        raise ValueError(f"radius_range must be (low, high) with low < high, got {radius_range!r}")
    if not (lo <= fit.radius <= hi) or fit.rms > as_positive(max_rms, "max_rms"):
        return False
    if np.sqrt(np.linalg.eigvalsh(fit.cov[:2, :2])[-1]) > as_positive(max_sd, "max_sd"):
        return False
    return bool(np.hypot(*fit.centre) > np.mean(np.hypot(P[:, 0], P[:, 1])))


def _check_pole_limits(radius_range, max_rms, max_sd) -> tuple:
    """The limits of :func:`is_pole`, checked as it checks them: (largest radius, max_rms)."""
    lo, hi = (as_positive(v, "radius_range") for v in radius_range)
    if not lo < hi:
        raise ValueError(f"radius_range must be (low, high) with low < high, got {radius_range!r}")
    as_positive(max_sd, "max_sd")
    return hi, as_positive(max_rms, "max_rms")


def extract_features(scan: Scan, *, jump: float = 0.2, min_points: int = 6, sigma_r: float | None = None,
                     radius_range=(0.05, 0.5), max_rms: float = 0.05, max_sd: float = 0.05) -> Features:
    """Pole features of one scan: segment, fit, reject what is not a pole, convert.

    A segment wider than any pole :func:`is_pole` could accept (a stretch of wall) is
    rejected before it is fitted; the features are the same as when every segment is fitted.

    Parameters
    ----------
    scan : Scan
    jump, min_points
        See :func:`segment_scan`.
    sigma_r : float, optional
        The scanner's range noise [m], for the fits' covariances (see :func:`fit_pole`).
    radius_range, max_rms, max_sd
        See :func:`is_pole`.

    Returns
    -------
    Features
    """
    s = _as_scan(scan)
    hi, rms_limit = _check_pole_limits(radius_range, max_rms, max_sd)
    pts = s.points()
    fits, zs, Rs = [], [], []
    for idx in segment_scan(s, jump=jump, min_points=min_points):
        # A fit that is_pole accepts has |e_i| <= sqrt(n) * rms <= sqrt(n) * max_rms for every
        # point, so every point lies within hi + sqrt(n) * max_rms of the centre: a segment
        # wider than twice that (a stretch of wall) would be rejected, and is not fitted.
        reach = 2.0 * (hi + np.sqrt(len(idx)) * rms_limit) * (1.0 + 1e-9)
        if np.max(np.hypot(*(pts[idx] - pts[idx[0]]).T)) > reach:
            continue
        try:
            fit = fit_pole(pts[idx], sigma_r=sigma_r)
        except ValueError:            # collinear points (a wall) or too few beams that count
            continue
        if not is_pole(fit, pts[idx], radius_range=radius_range, max_rms=max_rms, max_sd=max_sd):
            continue
        z, R = fit_measurement(fit)
        fits.append(fit)
        zs.append(z)
        Rs.append(R)
    return Features(np.array(zs).reshape(-1, 2), np.array(Rs).reshape(-1, 2, 2), fits)


# ----------------------------------------------------------------------------- worlds


def make_pole_world(n_poles: int = 20, size: float = 20.0, radius_range=(0.08, 0.25),
                    min_gap: float = 1.0, seed: int = 0) -> PoleWorld:
    """A square yard of ``size`` metres with walls on its four sides and random poles.

    Poles are drawn uniformly inside (1 m from the walls), with radii uniform in
    ``radius_range`` and at least ``min_gap`` metres between any two surfaces.

    Returns
    -------
    PoleWorld
    """
    n_poles = as_positive_int(n_poles, "n_poles")
    size = as_positive(size, "size")
    lo, hi = (as_positive(v, "radius_range") for v in radius_range)
    if not lo <= hi:
        raise ValueError(f"radius_range must be (low, high) with low <= high, got {radius_range!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an int, got {type(seed).__name__}")
    rng = np.random.default_rng(seed)
    centres, radii = [], []
    for _ in range(200 * n_poles):
        if len(centres) == n_poles:
            break
        c = rng.uniform(1.0, size - 1.0, 2)
        rad = rng.uniform(lo, hi)
        if all(np.hypot(*(c - q)) > rq + rad + min_gap for q, rq in zip(centres, radii)):
            centres.append(c)
            radii.append(rad)
    if len(centres) < n_poles:
        raise ValueError(f"cannot place {n_poles} poles {min_gap} m apart in a {size} m yard")
    corners = np.array([[0, 0], [size, 0], [size, size], [0, size]], dtype=float)
    walls = np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)
    return PoleWorld(np.array(centres), np.array(radii), walls)
