r"""The types a mapping run produces and consumes, in a module of their own.

:mod:`lmlib.mapper` (the lesson's mapper) and :mod:`lmlib.robust` (the mapper with
map management) both return a :class:`LandmarkMap` and both check their inputs with
:func:`check_scans`; keeping these here lets each mapper import them without
importing the other (``lmlib.mapper`` re-exports every name, so
``from lmlib.mapper import LandmarkMap`` keeps working).
"""

from __future__ import annotations

from dataclasses import FrozenInstanceError
from typing import NamedTuple

import numpy as np

from ._validation import ArgumentTypeError, as_float_array

#: The lesson's gate: chi-square with 2 degrees of freedom at 0.99, rounded to 9.21
#: (the exact quantile is ``chi2_gate(0.99)`` = 9.2103...).  Kept as the default so
#: that ``map_landmarks`` reproduces the lesson's lab exactly.
LESSON_GATE = 9.21

#: The lesson's constant initial standard deviation of a new landmark, metres.
LESSON_SIGMA0 = 1.5


class LandmarkMap:
    """The result of a mapping run: one Gaussian per landmark.

    ``LandmarkMap(means, covs, counts, associations)``, or with the associations
    in flat form: ``LandmarkMap(means, covs, counts, assignments=a, scan_offsets=o)``.
    Read-only (setting an attribute raises ``dataclasses.FrozenInstanceError``);
    compared by identity (``==`` on arrays is elementwise, so no honest ``==``).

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
        went to (a new landmark's own index when it started one).  From the
        flat form, made on first access (views of ``assignments``: one Python
        object per scan, which costs more than the compiled mapper spends on
        the scan's measurements) and kept.
    assignments : ndarray of int64, shape (M,)
        The same indices, all scans in order in one array (made from
        ``associations`` on first access when the map was built from them).
    scan_offsets : ndarray of int64, shape (K + 1,)
        Scan ``k``'s indices are ``assignments[scan_offsets[k]:scan_offsets[k + 1]]``.
    """

    __slots__ = ("means", "covs", "counts", "_associations", "_assignments", "_offsets")

    def __init__(self, means, covs, counts, associations=None, *, assignments=None,
                 scan_offsets=None):
        if associations is None and (assignments is None or scan_offsets is None):
            raise ArgumentTypeError("LandmarkMap needs associations (one array per scan), or "
                                    "both assignments and scan_offsets")
        if associations is not None and (assignments is not None or scan_offsets is not None):
            raise ArgumentTypeError("LandmarkMap takes associations or assignments and "
                                    "scan_offsets, not both")
        for name, value in (("means", means), ("covs", covs), ("counts", counts),
                            ("_associations", associations), ("_assignments", assignments),
                            ("_offsets", scan_offsets)):
            object.__setattr__(self, name, value)

    def __setattr__(self, name, value):
        raise FrozenInstanceError(f"cannot assign to field {name!r}: a LandmarkMap is read-only")

    def __delattr__(self, name):
        raise FrozenInstanceError(f"cannot delete field {name!r}: a LandmarkMap is read-only")

    def __reduce__(self):  # copy, deepcopy, pickle: the same form, nothing materialised
        return (_landmark_map, (self.means, self.covs, self.counts, self._associations,
                                self._assignments, self._offsets))

    def __repr__(self):
        return (f"LandmarkMap(n_landmarks={self.n_landmarks}, n_scans={self.n_scans}, "
                f"means={self.means!r}, counts={self.counts!r})")

    @property
    def associations(self) -> list:
        """One array per scan (see the class docstring); made on first access from the flat form."""
        if self._associations is None:
            off = self._offsets.tolist()
            # views of one array, made by two maps (np.split costs microseconds a piece)
            object.__setattr__(self, "_associations",
                               list(map(self._assignments.__getitem__,
                                        map(slice, off[:-1], off[1:]))))
        return self._associations

    @property
    def assignments(self) -> np.ndarray:
        """Every measurement's landmark index, all scans in one (M,) int64 array."""
        if self._assignments is None:
            parts = [np.asarray(a, dtype=np.int64).reshape(-1) for a in self._associations]
            object.__setattr__(self, "_assignments",
                               np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64))
        return self._assignments

    @property
    def scan_offsets(self) -> np.ndarray:
        """(K + 1,) int64: where each scan's indices start in :attr:`assignments`, and M last."""
        if self._offsets is None:
            lens = np.fromiter(map(len, self._associations), dtype=np.int64,
                               count=len(self._associations))
            object.__setattr__(self, "_offsets", np.concatenate([[0], np.cumsum(lens)]))
        return self._offsets

    @property
    def n_landmarks(self) -> int:
        """Number of landmarks in the map."""
        return len(self.means)

    @property
    def n_scans(self) -> int:
        """Number of scans the associations cover."""
        if self._associations is not None:
            return len(self._associations)
        return len(self._offsets) - 1


def _landmark_map(means, covs, counts, associations, assignments, offsets):
    """Rebuild a :class:`LandmarkMap` from :meth:`LandmarkMap.__reduce__`'s state."""
    if associations is not None:
        return LandmarkMap(means, covs, counts, associations)
    return LandmarkMap(means, covs, counts, assignments=assignments, scan_offsets=offsets)


class FlatScans(NamedTuple):
    """A run's measurements in one array, the flat form :func:`lmlib.map_landmarks` takes.

    Attributes
    ----------
    measurements : ndarray, shape (M, 2)
        Every measurement ``(r, bearing)`` of every scan, scans in order.
    scan_offsets : ndarray of int64, shape (K + 1,)
        Scan ``k`` is ``measurements[scan_offsets[k]:scan_offsets[k + 1]]``;
        ``scan_offsets[0] == 0`` and ``scan_offsets[-1] == M``.
    """

    measurements: np.ndarray
    scan_offsets: np.ndarray


def flatten_scans(measurements) -> FlatScans:
    """K scans of shape (M_k, 2) as one (M, 2) array and K + 1 offsets (checked).

    ``Z, offsets = flatten_scans(scans)``, then ``map_landmarks(poses, Z, R,
    scan_offsets=offsets)`` is ``map_landmarks(poses, scans, R)``; a caller that
    holds its data flat already skips this step (and the Python work per scan it
    costs).

    Raises
    ------
    TypeError, ValueError
        As :func:`check_scans`, naming the offending scan.
    """
    _, _, Z, lens = _check_scans_flat(np.zeros((_n_scans(measurements), 3)), measurements)
    return FlatScans(Z, _offsets_of(lens))


def _n_scans(measurements) -> int:
    if isinstance(measurements, np.ndarray) and measurements.ndim == 3:
        return len(measurements)
    if not isinstance(measurements, (list, tuple)):
        raise ArgumentTypeError("measurements must be a list with one (M_k, 2) array per scan, "
                                f"got {type(measurements).__name__}")
    return len(measurements)


def _offsets_of(lens):
    off = np.zeros(len(lens) + 1, dtype=np.int64)
    np.cumsum(lens, out=off[1:])
    return off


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


def _check_scans_flat(poses, measurements, want_scans=True):
    """:func:`check_scans`, also returning every measurement in one array and the scans' sizes.

    Returns
    -------
    poses : ndarray, shape (K, 3)
    measurements : list of ndarray, each shape (M_k, 2), or None
        The caller's arrays when all are float arrays of that shape, else checked
        copies; None when ``want_scans`` is false and the fast path held (the
        compiled mapper reads ``Z`` only).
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
    # on the scan's measurements).  np.concatenate refuses scans of other dimensions
    # or widths, and casting="no" refuses arrays of any other dtype (booleans,
    # integers, strings, objects); every failure falls through to the per-scan
    # checks, which name the offending scan.
    if len(measurements):
        try:
            Z = np.concatenate(measurements, dtype=np.float64, casting="no")
        except (ValueError, TypeError):
            Z = None
        if (Z is not None and Z.ndim == 2 and Z.shape[1] == 2
                and np.isfinite(Z).all() and (Z[:, 0] > 0.0).all()):
            lens = np.fromiter(map(len, measurements), dtype=np.int64, count=len(measurements))
            if not want_scans:
                return P, None, Z, lens
            # the scans themselves are returned: they must be arrays (a nested list
            # of floats concatenates too)
            if set(map(type, measurements)) == {np.ndarray}:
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


def check_flat(poses, measurements, scan_offsets):
    """Validate a run's inputs in flat form: poses (K, 3), measurements (M, 2), offsets (K + 1,).

    Returns
    -------
    poses : ndarray, shape (K, 3)
    measurements : ndarray, shape (M, 2)
    scan_offsets : ndarray of int64, shape (K + 1,)

    Raises
    ------
    TypeError
        When ``scan_offsets`` does not hold integers.
    ValueError
        On a wrong shape, a non-finite number, a range <= 0, or offsets that do not
        start at 0, end at M and never decrease.
    """
    P = as_float_array(poses, "poses", (None, 3))
    Z = measurements
    if not (type(Z) is np.ndarray and Z.dtype is _F64 and Z.ndim == 2 and Z.shape[1] == 2):
        Z = as_float_array(Z, "measurements", (None, 2))  # a copy, and the shape checked
    elif not np.isfinite(Z).all():  # the caller's array, read and never written
        bad = np.flatnonzero(~np.isfinite(Z).all(axis=1))[0]
        raise ValueError(f"measurements must contain only finite numbers, got row {bad}: "
                         f"{Z[bad].tolist()!r}")
    off = np.asarray(scan_offsets)
    if off.dtype.kind not in "iu":
        raise ArgumentTypeError("scan_offsets must be integers (K + 1 of them), got dtype "
                                f"{off.dtype}")
    if off.shape != (len(P) + 1,):
        raise ValueError(f"scan_offsets must have shape ({len(P) + 1},) for {len(P)} poses, "
                         f"got {off.shape}")
    off = off.astype(np.int64, copy=False)
    if off[0] != 0 or off[-1] != len(Z) or np.any(off[1:] < off[:-1]):
        raise ValueError(f"scan_offsets must start at 0, end at len(measurements) = {len(Z)} "
                         f"and never decrease, got {off.tolist()[:8]}...")
    bad = np.flatnonzero(Z[:, 0] <= 0.0)
    if len(bad):
        raise ValueError(f"measurements[{bad[0]}] has a range <= 0 in column 0; ranges must be "
                         f"> 0 metres, got {Z[bad[0], 0]!r}")
    return P, Z, off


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
