r"""The types a mapping run produces and consumes, in a module of their own.

:mod:`lmlib.mapper` (the lesson's mapper) and :mod:`lmlib.robust` (the mapper with
map management) both return a :class:`LandmarkMap` and both check their inputs with
:func:`check_scans`; keeping these here lets each mapper import them without
importing the other (``lmlib.mapper`` re-exports every name, so
``from lmlib.mapper import LandmarkMap`` keeps working).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validation import ArgumentTypeError, as_float_array

#: The lesson's gate: chi-square with 2 degrees of freedom at 0.99, rounded to 9.21
#: (the exact quantile is ``chi2_gate(0.99)`` = 9.2103...).  Kept as the default so
#: that ``map_landmarks`` reproduces the lesson's lab exactly.
LESSON_GATE = 9.21

#: The lesson's constant initial standard deviation of a new landmark, metres.
LESSON_SIGMA0 = 1.5


# eq=False: a dataclass's generated __eq__ compares fields with ==, which for arrays
# is elementwise and makes ``map_a == map_b`` raise; identity comparison is honest.
@dataclass(frozen=True, eq=False)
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


_F64 = np.dtype(np.float64)  # the dtype of float arrays (numpy keeps one instance)


def check_scans(poses, measurements):
    """Validate a run's inputs: poses (K, 3) and K measurement arrays of shape (M_k, 2).

    Returns
    -------
    poses : ndarray, shape (K, 3)
    measurements : list of ndarray, each shape (M_k, 2)

    Raises
    ------
    TypeError
        When ``measurements`` is not a list (or tuple, or 3-d array) of scans.
    ValueError
        On a wrong shape, a non-finite number, a ragged scan or a range <= 0.
    """
    P, scans, _, _ = _check_scans_flat(poses, measurements)
    return P, scans


def _check_scans_flat(poses, measurements):
    """:func:`check_scans`, also returning every measurement in one array and the scans' sizes.

    Returns
    -------
    poses : ndarray, shape (K, 3)
    measurements : list of ndarray, each shape (M_k, 2)
    Z : ndarray, shape (M, 2)
        The measurements of all scans, in order.
    lens : ndarray of int64, shape (K,)
        ``M_k``.
    """
    P = as_float_array(poses, "poses", (None, 3))
    if isinstance(measurements, np.ndarray) and measurements.ndim == 3:
        measurements = list(measurements)
    if not isinstance(measurements, (list, tuple)):
        raise ArgumentTypeError("measurements must be a list with one (M_k, 2) array per pose, "
                        f"got {type(measurements).__name__}")
    if len(measurements) != len(P):
        raise ValueError(f"measurements must hold one scan per pose: {len(P)} poses, "
                         f"{len(measurements)} scans")
    # Fast path for the common case, float arrays of shape (M_k, 2): one check of all
    # of them at once, in numpy (the per-scan checks below cost tens of microseconds a
    # scan, and even a Python test per scan costs more than the compiled mapper spends
    # on the scan's measurements).  np.concatenate refuses scans of other shapes; any
    # failure falls through to the per-scan checks, which name the offending scan.
    if len(measurements) and all(type(s) is np.ndarray and s.dtype is _F64 for s in measurements):
        try:
            Z = np.concatenate(measurements)
        except ValueError:  # ragged: a scan of another shape or dimension
            Z = None
        if (Z is not None and Z.dtype == np.float64 and Z.ndim == 2 and Z.shape[1] == 2
                and np.isfinite(Z).all() and (Z[:, 0] > 0.0).all()):
            lens = np.fromiter(map(len, measurements), dtype=np.int64, count=len(measurements))
            return P, list(measurements), Z, lens
    scans = []
    for k, scan in enumerate(measurements):
        arr = as_float_array(scan, f"measurements[{k}]")
        if arr.size == 0:  # a scan that saw nothing, whatever its shape: (0,), (0, 2), []
            scans.append(np.zeros((0, 2)))
            continue
        arr = as_float_array(arr, f"measurements[{k}]", (None, 2))
        if np.any(arr[:, 0] <= 0.0):
            raise ValueError(f"measurements[{k}] has a range <= 0 in column 0; ranges must be "
                             f"> 0 metres, got {arr[:, 0].tolist()!r}")
        scans.append(arr)
    lens = np.array([len(s) for s in scans], dtype=np.int64)
    Z = np.concatenate(scans) if len(scans) else np.zeros((0, 2))
    return P, scans, Z, lens


class GrowingMap:
    """Landmark storage that grows by doubling, so appends are amortised O(1).

    Shared by the mappers; ``means[:n]``, ``covs[:n]``, ``counts[:n]`` are the map.
    """

    def __init__(self, capacity: int = 64):
        capacity = max(int(capacity), 1)
        self.means = np.empty((capacity, 2))
        self.covs = np.empty((capacity, 2, 2))
        self.counts = np.zeros(capacity, dtype=np.int64)
        self.n = 0

    def reserve(self, capacity: int) -> None:
        """Make room for ``capacity`` landmarks without further copies."""
        if capacity > len(self.means):
            n = self.n
            means, covs, counts = self.means, self.covs, self.counts
            self.means = np.empty((capacity, 2))
            self.covs = np.empty((capacity, 2, 2))
            self.counts = np.zeros(capacity, dtype=np.int64)
            self.means[:n], self.covs[:n], self.counts[:n] = means[:n], covs[:n], counts[:n]

    def add(self, mu, Sigma) -> int:
        if self.n == len(self.means):
            self.reserve(2 * len(self.means))
        i = self.n
        self.means[i], self.covs[i], self.counts[i] = mu, Sigma, 1
        self.n += 1
        return i

    def result(self, associations) -> LandmarkMap:
        n = self.n
        return LandmarkMap(self.means[:n].copy(), self.covs[:n].copy(),
                           self.counts[:n].copy(), associations)
