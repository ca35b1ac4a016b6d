r"""The lesson's landmark mapper with known poses.

For every scan, in order, and every measurement of the scan, in order:

1. find the nearest landmark in Mahalanobis distance (:mod:`lmlib.association`);
2. if its :math:`d^2` is within the gate, update that landmark with the EKF
   (:mod:`lmlib.ekf`);
3. otherwise start a new landmark at :math:`\mathbf{g}(\mathbf{x}, \mathbf{z})`
   with covariance :math:`\sigma_0^2\mathbf{I}` (:mod:`lmlib.initialization`).

This is deliberately the lesson's greedy algorithm, kept as the teaching
baseline; chapter 9 shows where it makes duplicate landmarks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validation import as_covariance, as_float_array, as_positive
from .association import innovations
from .ekf import _update
from .sensor import inverse_range_bearing

#: The lesson's gate: chi-square with 2 degrees of freedom at 0.99, rounded to 9.21
#: (the exact quantile is ``chi2_gate(0.99)`` = 9.2103...).  Kept as the default so
#: that ``map_landmarks`` reproduces the lesson's lab exactly.
LESSON_GATE = 9.21

#: The lesson's constant initial standard deviation of a new landmark, metres.
LESSON_SIGMA0 = 1.5

METHODS = ("scan", "loop")


@dataclass(frozen=True)
class LandmarkMap:
    """The result of a mapping run: one Gaussian per landmark.

    Attributes
    ----------
    means : ndarray, shape (N, 2)
        Landmark means, metres.
    covs : ndarray, shape (N, 2, 2)
        Landmark covariances, m^2.
    counts : ndarray of int, shape (N,)
        Number of measurements each landmark absorbed (1 = seen once).
    associations : list of ndarray of int
        One array per scan, shape (M_k,): the landmark index each measurement
        went to (a new landmark's own index when it started one).
    """

    means: np.ndarray
    covs: np.ndarray
    counts: np.ndarray
    associations: list

    @property
    def n_landmarks(self) -> int:
        """Number of landmarks in the map."""
        return len(self.means)


def check_scans(poses, measurements):
    """Validate a run's inputs: poses (K, 3) and K measurement arrays of shape (M_k, 2).

    Returns
    -------
    poses : ndarray, shape (K, 3)
    measurements : list of ndarray, each shape (M_k, 2)
    """
    P = as_float_array(poses, "poses", (None, 3))
    if isinstance(measurements, np.ndarray) and measurements.ndim == 3:
        measurements = list(measurements)
    if not isinstance(measurements, (list, tuple)):
        raise ValueError("measurements must be a list with one (M_k, 2) array per pose, "
                         f"got {type(measurements).__name__}")
    if len(measurements) != len(P):
        raise ValueError(f"measurements must hold one scan per pose: {len(P)} poses, "
                         f"{len(measurements)} scans")
    scans = []
    for k, scan in enumerate(measurements):
        arr = np.asarray(scan, dtype=float) if not isinstance(scan, (str, bytes)) else scan
        if isinstance(arr, np.ndarray) and arr.size == 0:
            scans.append(np.zeros((0, 2)))
            continue
        arr = as_float_array(scan, f"measurements[{k}]", (None, 2))
        if np.any(arr[:, 0] <= 0.0):
            raise ValueError(f"measurements[{k}] has a range <= 0 in column 0; ranges must be "
                             f"> 0 metres, got {arr[:, 0].tolist()!r}")
        scans.append(arr)
    return P, scans


class _GrowingMap:
    """Landmark storage that grows by doubling, so appends are amortised O(1)."""

    def __init__(self, capacity: int = 64):
        self.means = np.empty((capacity, 2))
        self.covs = np.empty((capacity, 2, 2))
        self.counts = np.zeros(capacity, dtype=np.int64)
        self.n = 0

    def add(self, mu, Sigma) -> int:
        if self.n == len(self.means):
            self.means = np.concatenate([self.means, np.empty_like(self.means)])
            self.covs = np.concatenate([self.covs, np.empty_like(self.covs)])
            self.counts = np.concatenate([self.counts, np.zeros_like(self.counts)])
        i = self.n
        self.means[i], self.covs[i], self.counts[i] = mu, Sigma, 1
        self.n += 1
        return i

    def result(self, associations) -> LandmarkMap:
        n = self.n
        return LandmarkMap(self.means[:n].copy(), self.covs[:n].copy(),
                           self.counts[:n].copy(), associations)


def map_landmarks(poses, measurements, R, gate=LESSON_GATE, sigma0=LESSON_SIGMA0, *,
                  method="scan"):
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
    method : {"scan", "loop"}
        How the nearest neighbour is found; both give the same map.
        ``"scan"`` computes d^2 against the whole map in one vectorised pass;
        ``"loop"`` visits landmarks one by one as the lesson's lab does (slow,
        kept for teaching and as a test oracle).

    Returns
    -------
    LandmarkMap
    """
    P, scans = check_scans(poses, measurements)
    R_ = as_covariance(R, "R", 2)
    g = as_positive(gate, "gate")
    s0 = as_positive(sigma0, "sigma0")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    Sigma0 = s0 * s0 * np.eye(2)
    store = _GrowingMap()
    associations = []
    for pose, scan in zip(P, scans):
        chosen = np.empty(len(scan), dtype=np.int64)
        for j, z in enumerate(scan):
            best, best_d2 = _nearest(store, pose, z, R_, method)
            if best >= 0 and best_d2 <= g:
                mu, Sigma, _, _ = _update(store.means[best], store.covs[best], pose, z, R_)
                store.means[best], store.covs[best] = mu, Sigma
                store.counts[best] += 1
            else:
                best = store.add(inverse_range_bearing(pose, z), Sigma0)
            chosen[j] = best
        associations.append(chosen)
    return store.result(associations)


def _nearest(store: _GrowingMap, pose, z, R, method):
    """Index and d^2 of the landmark nearest to ``z`` (-1, inf for an empty map)."""
    if store.n == 0:
        return -1, np.inf
    if method == "scan":
        _, _, d2 = innovations(pose, z, store.means[: store.n], store.covs[: store.n], R)
        best = int(np.argmin(d2))
        return best, float(d2[best])
    best, best_d2 = -1, np.inf
    for i in range(store.n):
        _, _, y, S = _update(store.means[i], store.covs[i], pose, z, R)
        d2 = float(y @ np.linalg.solve(S, y))
        if d2 < best_d2:  # strict: ties keep the lowest index, as argmin does
            best, best_d2 = i, d2
    return best, best_d2
