r"""The lesson's landmark mapper with known poses.

For every scan, in order, and every measurement of the scan, in order:

1. find the nearest landmark in Mahalanobis distance (:mod:`lmlib.association`);
2. if its :math:`d^2` is within the gate, update that landmark with the EKF
   (:mod:`lmlib.ekf`);
3. otherwise start a new landmark at :math:`\mathbf{g}(\mathbf{x}, \mathbf{z})`
   with covariance :math:`\sigma_0^2\mathbf{I}` (:mod:`lmlib.initialization`).

This is deliberately the lesson's greedy algorithm, kept as the teaching
baseline; chapter 9 shows where it makes duplicate landmarks.

Three ways to find the nearest landmark, one result
---------------------------------------------------
``method="loop"``
    Visits the landmarks one by one, as the lesson's lab does, computing d^2
    and the update with :func:`lmlib.ekf._update` and a linear solve: the
    teaching version and the test oracle, an independent route to the same map
    (equal associations, means equal to round-off).  :math:`O(N)` Python steps
    per measurement.
``method="scan"``
    One vectorised pass of :func:`_d2_kernel` (the d^2 of
    :func:`lmlib.association.innovations`, written out for d^2 alone) over the
    whole map: still :math:`O(N)` work per measurement, but in numpy.  The EKF
    update of the chosen landmark is :func:`_ekf_step`, the same Joseph-form
    equations as :mod:`lmlib.ekf` on Python floats (a numpy call on a 2x2 array
    costs about a microsecond, and the update is the one step no index skips).
``method="indexed"`` (the default)
    Asks a :class:`lmlib.spatial_index.GridIndex` of the landmark means for the
    landmarks within :func:`lmlib.spatial_index.gate_radius` of
    :math:`\mathbf{g}(\mathbf{x}, \mathbf{z})`, and evaluates the same
    d^2 kernel on those only.  The radius is a proof, not a
    heuristic: a landmark outside it has :math:`d^2` above the gate (the
    derivation is in :mod:`lmlib.spatial_index`).  So every landmark that could
    be chosen is a candidate, the candidates come in increasing index order,
    their d^2 come from the same :func:`_d2_kernel`, and ``argmin`` keeps the
    lowest index among equal :math:`d^2` exactly as the full scan does; the
    update is the same :func:`_ekf_step`.  So the map and the
    associations are identical to ``"scan"``, bit for bit, at a cost per
    measurement that depends on the local density of landmarks, not on :math:`N`.
    The index is moved whenever an update moves a mean, and the radius uses the
    largest covariance eigenvalue the map has ever held, so it stays valid as
    the map changes.
"""

from __future__ import annotations

import math

import numpy as np

from ._validation import as_covariance, as_positive
from .ekf import _update
from .maptypes import LESSON_GATE, LESSON_SIGMA0, GrowingMap, LandmarkMap, check_scans
from .sensor import inverse_range_bearing
from .spatial_index import GridIndex, _gate_radius, max_eigenvalue

__all__ = ["LESSON_GATE", "LESSON_SIGMA0", "METHODS", "LandmarkMap", "check_scans",
           "map_landmarks"]

METHODS = ("indexed", "scan", "loop")

# The lesson's storage helper under its old private name (the grader's student view
# of exercise 7 removes it by this name).
_GrowingMap = GrowingMap


def map_landmarks(poses, measurements, R, gate=LESSON_GATE, sigma0=LESSON_SIGMA0, *,
                  method="indexed", options=None):
    r"""Build a landmark map from known poses and range-bearing scans (the lesson's algorithm).

    Parameters
    ----------
    poses : array_like, shape (K, 3)
        Known robot poses ``(x, y, theta)``, one per scan.
    measurements : list of array_like
        ``K`` arrays of shape (M_k, 2), the measurements ``(r, bearing)`` of each scan.
    R : array_like, shape (2, 2)
        Measurement noise covariance.
    gate : float > 0
        Threshold on d^2 (default: the lesson's 9.21, i.e. chi-square(2) at 0.99).
    sigma0 : float > 0
        Standard deviation of a new landmark's constant covariance, metres.
    method : {"indexed", "scan", "loop"}
        How the nearest neighbour is found; all three give the same map and the
        same associations (see the module docstring).
        ``"indexed"`` (default) evaluates :math:`d^2` only on the landmarks a
        spatial index returns within a radius that provably holds every landmark
        able to pass the gate: the cost per measurement does not grow with the map.
        ``"scan"`` computes d^2 against the whole map in one vectorised pass;
        ``"loop"`` visits landmarks one by one as the lesson's lab does (slow,
        kept for teaching and as a test oracle).
    options : lmlib.robust.MapperOptions, optional
        When given, the run is delegated to
        :func:`lmlib.robust.map_landmarks_robust` ``(poses, measurements, R, options)``,
        the mapper with map management (exclusive association, Jacobian
        initialisation, tentative landmarks, merging); its ``gate`` and
        ``sigma0`` then come from ``options``, so ``gate``, ``sigma0`` and
        ``method`` must be left at their defaults.

    Returns
    -------
    LandmarkMap
    """
    if options is not None:
        if method != "indexed" or gate != LESSON_GATE or sigma0 != LESSON_SIGMA0:
            raise ValueError("with options, the gate and sigma0 are options.gate and "
                             "options.sigma0 and the association is options.association: "
                             "leave gate, sigma0 and method at their defaults, got "
                             f"gate={gate!r}, sigma0={sigma0!r}, method={method!r}")
        from .robust import map_landmarks_robust  # lazy: robust builds on this module

        return map_landmarks_robust(poses, measurements, R, options)
    P, scans = check_scans(poses, measurements)
    R_ = as_covariance(R, "R", 2)
    g = as_positive(gate, "gate")
    s0 = as_positive(sigma0, "sigma0")
    if not isinstance(method, str) or method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    run = _MapperRun(R_, g, s0 * s0 * np.eye(2), method)
    run.process(P, scans)
    return run.result()


class _MapperRun:
    """The mapper between two measurements: map, index and associations so far.

    ``map_landmarks`` makes one, feeds it every scan and returns its result; the
    benchmark (``tools/benchmark_mapper.py``) also copies one part-way through a
    run, so that all three methods can be timed on the same stretch of
    measurements with the same map.  Inputs are assumed checked.
    """

    def __init__(self, R, gate, Sigma0, method):
        self.R, self.gate, self.Sigma0, self.method = R, gate, Sigma0, method
        self.store = _GrowingMap()
        self.associations: list = []
        # Largest eigenvalue of any covariance ever stored: an upper bound on every
        # current one, so a gate radius computed from it holds for the whole map.
        self.lam = max_eigenvalue(Sigma0)
        # Cells as wide as twice the range half-width of the gate for a fresh (the
        # widest) landmark: a query then visits a handful of cells.
        self.index = GridIndex(2.0 * math.sqrt(gate * (self.lam + float(R[0, 0]))))

    def copy(self, method=None) -> _MapperRun:
        """An independent copy, optionally continuing with another ``method``."""
        other = _MapperRun(self.R, self.gate, self.Sigma0, method or self.method)
        n = self.store.n
        st = other.store = _GrowingMap(max(len(self.store.means), 1))
        st.means[:n], st.covs[:n], st.counts[:n], st.n = (self.store.means[:n],
                                                          self.store.covs[:n],
                                                          self.store.counts[:n], n)
        other.associations = [a.copy() for a in self.associations]
        other.lam = self.lam
        for x, y in st.means[:n]:  # same ids: points are numbered in insertion order
            other.index._insert(float(x), float(y))
        return other

    def result(self) -> LandmarkMap:
        return self.store.result(list(self.associations))

    def process(self, P, scans) -> None:
        """Run the mapper over the scans ``scans`` taken at poses ``P`` (checked arrays)."""
        if self.method == "indexed":
            self._process_indexed(P, scans)
            return
        store, R, gate, Sigma0, method = self.store, self.R, self.gate, self.Sigma0, self.method
        for pose, scan in zip(P, scans):
            chosen = np.empty(len(scan), dtype=np.int64)
            for j, z in enumerate(scan):
                best, best_d2 = _nearest(store, pose, z, R, method)
                if best >= 0 and best_d2 <= gate:
                    if method == "loop":  # the oracle: lmlib.ekf's own update
                        mu, Sigma, _, _ = _update(store.means[best], store.covs[best], pose, z, R)
                    else:
                        mu, Sigma = _ekf_step(store.means[best], store.covs[best], pose, z, R)
                    store.means[best], store.covs[best] = mu, Sigma
                    store.counts[best] += 1
                else:
                    best = store.add(inverse_range_bearing(pose, z), Sigma0)
                chosen[j] = best
            self.associations.append(chosen)

    def _process_indexed(self, P, scans) -> None:
        """The same steps as :meth:`process`, with d^2 evaluated on the index's candidates only.

        The candidates hold every landmark whose d^2 can be within the gate
        (:func:`lmlib.spatial_index.gate_radius`), in increasing index order, and
        d^2 comes from the same :func:`_d2_kernel` as ``"scan"``: so the
        chosen landmark, the gate decision and the update are those of ``"scan"``.
        """
        store, index, R, gate, Sigma0 = self.store, self.index, self.R, self.gate, self.Sigma0
        R_rr, R_bb = float(R[0, 0]), float(R[1, 1])
        lam = self.lam
        for pose, scan in zip(P, scans):
            chosen = np.empty(len(scan), dtype=np.int64)
            px, py, th = float(pose[0]), float(pose[1]), float(pose[2])
            for j, z in enumerate(scan):
                r, phi = float(z[0]), float(z[1])
                # g(x, z): where this measurement puts its landmark (the disc's centre).
                cx, cy = px + r * math.cos(th + phi), py + r * math.sin(th + phi)
                cand = index._query_cells(cx, cy, _gate_radius(r, lam, gate, R_rr, R_bb))
                best = -1
                if len(cand):
                    d2 = _d2_kernel(pose, z, store.means[cand], store.covs[cand], R)
                    k = int(np.argmin(d2))  # candidates ascend: ties keep the lowest index
                    if d2[k] <= gate:
                        best = int(cand[k])
                if best >= 0:
                    mu, Sigma = _ekf_step(store.means[best], store.covs[best], pose, z, R)
                    store.means[best], store.covs[best] = mu, Sigma
                    store.counts[best] += 1
                    index._move(best, float(mu[0]), float(mu[1]))
                    lam = max(lam, max_eigenvalue(Sigma))
                else:
                    mu = inverse_range_bearing(pose, z)
                    best = store.add(mu, Sigma0)
                    index._insert(float(mu[0]), float(mu[1]))
                chosen[j] = best
            self.associations.append(chosen)
        self.lam = lam


def _nearest(store: _GrowingMap, pose, z, R, method):
    """Index and d^2 of the landmark nearest to ``z`` (-1, inf for an empty map)."""
    if store.n == 0:
        return -1, np.inf
    if method == "scan":
        d2 = _d2_kernel(pose, z, store.means[: store.n], store.covs[: store.n], R)
        best = int(np.argmin(d2))
        return best, float(d2[best])
    best, best_d2 = -1, np.inf
    for i in range(store.n):
        if store.means[i, 0] == pose[0] and store.means[i, 1] == pose[1]:
            continue  # a mean on the sensor cannot be observed: d^2 = inf, as in the scan
        _, _, y, S = _update(store.means[i], store.covs[i], pose, z, R)
        d2 = float(y @ np.linalg.solve(S, y))
        if d2 < best_d2:  # strict: ties keep the lowest index, as argmin does
            best, best_d2 = i, d2
    return best, best_d2


_TWO_PI = 2.0 * math.pi


def _ekf_step(mu, Sigma, pose, z, R):
    r"""The EKF update of :mod:`lmlib.ekf` (Joseph form), on Python floats.

    The same equations as :func:`lmlib.ekf.ekf_update`, written out for 2x2
    matrices: a numpy call on a 2x2 array costs about a microsecond, and the
    update is the one step of the mapper that no index can skip.  Shared by
    ``"scan"`` and ``"indexed"`` (so those two agree bit for bit); ``"loop"``
    keeps :func:`lmlib.ekf._update`, and the tests check the two agree to round-off.

    Returns
    -------
    mu_new : ndarray, shape (2,)
    Sigma_new : ndarray, shape (2, 2)
    """
    mx, my = float(mu[0]), float(mu[1])
    dx, dy = mx - float(pose[0]), my - float(pose[1])
    q = dx * dx + dy * dy
    r = math.sqrt(q)
    y0 = float(z[0]) - r
    # wrap into [-pi, pi), as lmlib.angles.wrap_angle does
    y1 = (float(z[1]) - math.atan2(dy, dx) + float(pose[2]) + math.pi) % _TWO_PI - math.pi
    if y1 >= math.pi:
        y1 -= _TWO_PI
    h00, h01, h10, h11 = dx / r, dy / r, -dy / q, dx / q
    s00, s01, s11 = float(Sigma[0, 0]), float(Sigma[0, 1]), float(Sigma[1, 1])
    r00, r01, r11 = float(R[0, 0]), 0.5 * float(R[0, 1] + R[1, 0]), float(R[1, 1])
    # P = Sigma H^T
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
    # A = I - K H
    a00, a01 = 1.0 - (k00 * h00 + k01 * h10), -(k00 * h01 + k01 * h11)
    a10, a11 = -(k10 * h00 + k11 * h10), 1.0 - (k10 * h01 + k11 * h11)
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


def _d2_kernel(pose, z, means, covs, R):
    r"""d^2 of one measurement against many landmarks: the d^2 of ``innovations``, alone.

    With :math:`(d_x, d_y) = \boldsymbol{\mu}_i - (x, y)`, :math:`q = d_x^2 + d_y^2` and
    :math:`\hat r = \sqrt{q}`, the rows of :math:`\mathbf{H}` are :math:`(d_x, d_y)/\hat r`
    and :math:`(-d_y, d_x)/q`, so the entries of :math:`\mathbf{S}` are quadratic forms
    of :math:`\boldsymbol{\Sigma}_i` in those two vectors (plus :math:`\mathbf{R}`), and
    :math:`d^2 = (S_{\beta\beta} y_r^2 - 2 S_{r\beta} y_r y_\beta + S_{rr} y_\beta^2) / \det\mathbf{S}`.
    About half the numpy calls of :func:`lmlib.association.innovations`, which
    matters because the indexed mapper calls it once per measurement on a
    handful of candidates; ``tests/test_mapper_indexed.py`` checks the two agree.

    Parameters
    ----------
    pose : ndarray, shape (3,)
    z : ndarray, shape (2,)
    means : ndarray, shape (n, 2)
    covs : ndarray, shape (n, 2, 2)
        Symmetric covariances.
    R : ndarray, shape (2, 2)

    Returns
    -------
    ndarray, shape (n,)
        d^2; ``inf`` for a mean exactly at the sensor, as in ``innovations``.
    """
    dx = means[:, 0] - pose[0]
    dy = means[:, 1] - pose[1]
    q = dx * dx + dy * dy
    at_sensor = q == 0.0
    if at_sensor.any():
        q = np.where(at_sensor, 1.0, q)
    r = np.sqrt(q)
    y_r = z[0] - r
    # the bearing innovation wrapped into [-pi, pi), as lmlib.angles.wrap_angle does
    y_b = np.mod(z[1] - np.arctan2(dy, dx) + pose[2] + math.pi, _TWO_PI) - math.pi
    y_b[y_b >= math.pi] -= _TWO_PI
    s00, s01, s11 = covs[:, 0, 0], covs[:, 0, 1], covs[:, 1, 1]
    u0, u1 = dx * s00 + dy * s01, dx * s01 + dy * s11   # Sigma (dx, dy)
    w0, w1 = dx * s01 - dy * s00, dx * s11 - dy * s01   # Sigma (-dy, dx)
    S_rr = (dx * u0 + dy * u1) / q + R[0, 0]
    S_rb = (dx * u1 - dy * u0) / q / r + 0.5 * (R[0, 1] + R[1, 0])
    S_bb = (dx * w1 - dy * w0) / q / q + R[1, 1]
    det = S_rr * S_bb - S_rb * S_rb
    d2 = (S_bb * y_r * y_r - 2.0 * S_rb * y_r * y_b + S_rr * y_b * y_b) / det
    if at_sensor.any():
        d2[at_sensor] = np.inf
    return d2
