r"""The lesson's landmark mapper with known poses.

For every scan, in order, and every measurement of the scan, in order:

1. find the nearest landmark in Mahalanobis distance (:mod:`lmlib.association`);
2. if its :math:`d^2` is within the gate, update that landmark with the EKF
   (:mod:`lmlib.ekf`);
3. otherwise start a new landmark at :math:`\mathbf{g}(\mathbf{x}, \mathbf{z})`
   with covariance :math:`\sigma_0^2\mathbf{I}` (:mod:`lmlib.initialization`).

This is deliberately the lesson's greedy algorithm, kept as the teaching
baseline; chapter 10 shows where it makes duplicate landmarks.

Four ways to find the nearest landmark, one result
--------------------------------------------------
``method="loop"``
    Visits the landmarks one by one, as the lesson's lab does, computing each
    one's y and S with :func:`lmlib.ekf._innovation` (the first half of the EKF
    update) and d^2 by a linear solve, and the update with
    :func:`lmlib.ekf._update`: the teaching version and the test oracle, an
    independent route to the same map (equal associations, means equal to
    round-off).  :math:`O(N)` Python steps per measurement.
``method="scan"``
    One vectorised pass of :func:`_d2_kernel` (the d^2 of
    :func:`lmlib.association.innovations`, written out for d^2 alone) over the
    whole map: still :math:`O(N)` work per measurement, but in numpy.  The EKF
    update of the chosen landmark is :func:`_ekf_step`, the same Joseph-form
    equations as :mod:`lmlib.ekf` on Python floats (a numpy call on a 2x2 array
    costs about a microsecond, and the update is the one step no index skips).
``method="compiled"`` (the default for all but small runs, :func:`default_method`)
    The whole run in one numba-compiled loop (:mod:`lmlib._compiled`): the
    pruning of ``"indexed"`` with two grids (landmarks whose covariance has
    shrunk below ``LAM_SMALL_FRACTION`` sigma0^2 are queried with a much smaller
    radius), the d^2 of ``"scan"`` and the update of :func:`_ekf_step`, operation
    for operation.  About two d^2 per measurement instead of thirty, and no
    Python step per measurement; given the flat form (one (M, 2) array and
    ``scan_offsets``, :func:`flatten_scans`) no Python step per scan either, in
    or out (the result's per-scan ``associations`` are made when first read).
    The first call in a process compiles the kernels (seconds; cached on disk
    by numba, so later processes load them in about half a second); importing
    lmlib compiles nothing, and a small run with the default method never loads
    them (:func:`default_method`).
``method="indexed"``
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
    the map changes.  The readable version of the idea, taught in chapter 11.

The guarantee
-------------
``"compiled"``, ``"indexed"`` and ``"scan"`` give identical maps (means,
covariances, counts, associations) except where two d^2 differ by an ulp at a
tie or at the gate's edge: the compiled d^2 calls the C library's ``atan2``, and
``np.arctan2`` may differ from it in the last bit (how often depends on the CPU
and the libraries: on the machine the tests were written on, never in 200,000
random inputs, and ``tests/test_compiled.py`` counts them), so a d^2 can differ
in its last bit; a decision changes only if that bit decides a tie or the
comparison with the gate.
``"loop"`` goes through :func:`lmlib.ekf.ekf_update` and computes d^2 by a
linear solve of S: its d^2 can differ from the closed form of the others in the
last bits, so for a measurement exactly on the gate (d^2 equal to it within
1e-12) or exactly between two landmarks (mirror images, equal d^2 within 1e-12)
it may decide otherwise; everywhere else it makes the same associations and
counts, with means equal to round-off.  ``tests/test_mapper_compiled.py`` and
``tests/test_mapper_indexed.py`` check all of this on many seeded worlds and on
measurements placed on the gate and on mirror-image ties.

Numerical range: a landmark within :data:`MIN_RANGE` of the sensor is
unobservable (d^2 = inf, never chosen, as one exactly on it), and the update on
floats stays accurate to about 1e-15 relative for priors as wide as 1e30 I
(``tests/test_mapper.py`` compares it with 60-digit arithmetic).
"""

from __future__ import annotations

import math
import sys
import warnings

import numpy as np

from ._validation import ArgumentTypeError, as_covariances, as_points, as_positive
from .association import _innovation_terms, _model_covariances, _noise_entries
from .ekf import _innovation, _update, _update_floats
from .gating import _d2_2x2
from .maptypes import (
    LESSON_GATE,
    LESSON_SIGMA0,
    FlatScans,
    GrowingMap,
    LandmarkMap,
    _check_scans_flat,
    _offsets_of,
    check_flat,
    check_scans,
    flatten_scans,
)
from .noise import NoiseModel, as_noise
from .sensor import _inverse
from .spatial_index import GridIndex, _gate_radius, max_eigenvalue

__all__ = ["LESSON_GATE", "LESSON_SIGMA0", "METHODS", "FlatScans", "LandmarkMap", "check_scans",
           "default_method", "flatten_scans", "map_landmarks"]

METHODS = ("compiled", "indexed", "scan", "loop")

#: The method ``map_landmarks`` uses for large runs when none is given (see
#: :func:`default_method` for small ones).
DEFAULT_METHOD = "compiled"

#: The default runs ``"scan"`` while its estimated CPU time stays below this many
#: seconds and the compiled kernels are not loaded yet: about half of what loading
#: them from numba's cache costs a fresh process (0.5 to 0.7 s measured; compiling
#: them with an empty cache costs 3 to 5 s).  ``tools/benchmark_mapper.py`` measures
#: both sides of the break-even (``break_even`` in ``lmlib/data/mapper_scaling.json``).
SCAN_BUDGET_S = 0.25
#: CPU seconds of ``"scan"`` per measurement, and per landmark compared with a
#: measurement (measured by the benchmark: about 100 us, and 30 to 60 ns).
SCAN_S_PER_MEASUREMENT = 100e-6
SCAN_S_PER_PAIR = 60e-9

# The lesson's storage helper under its old private name (the grader's student view
# of exercise 7 removes it by this name).
_GrowingMap = GrowingMap


def map_landmarks(poses, measurements, R, gate=None, sigma0=None, *,
                  method=None, options=None, initial=None, scan_offsets=None):
    r"""Build a landmark map from known poses and range-bearing scans (the lesson's algorithm).

    Parameters
    ----------
    poses : array_like, shape (K, 3)
        Known robot poses ``(x, y, theta)``, one per scan.
    measurements : list of array_like, or array_like of shape (M, 2)
        ``K`` arrays of shape (M_k, 2), the measurements ``(r, bearing)`` of each
        scan; or, with ``scan_offsets``, all of them in one (M, 2) array (the flat
        form, :func:`lmlib.maptypes.flatten_scans`: no Python step per scan, the
        fastest way in).
    R : array_like, shape (2, 2), or lmlib.noise.NoiseModel
        Measurement noise covariance; or a noise model, whose covariance
        :math:`\mathbf{R}(\mathbf{z})` is evaluated once for every measurement
        (vectorised, before the run).  Every method takes either and gives the
        same map for it.
    gate : float > 0, optional
        Threshold on d^2 (default: the lesson's 9.21, i.e. chi-square(2) at 0.99).
    sigma0 : float > 0, optional
        Standard deviation of a new landmark's constant covariance, metres
        (default the lesson's 1.5).
    method : {"compiled", "indexed", "scan", "loop"}, optional
        How the nearest neighbour is found; all four give the same map and the
        same associations (see the module docstring for the exceptions).  By
        default :func:`default_method` picks ``"scan"`` for a small run while
        the compiled kernels are not loaded (no first-call tax), ``"compiled"``
        otherwise.  ``"compiled"`` runs the whole mapper in one numba-compiled
        loop with a two-tier grid index; ``"indexed"`` is the same exact pruning
        in numpy, the readable version chapter 11 teaches; ``"scan"`` computes
        d^2 against the whole map in one vectorised pass; ``"loop"`` visits
        landmarks one by one as the lesson's lab does (slow, kept for teaching
        and as a test oracle).
    options : lmlib.robust.MapperOptions, optional
        When given, the run is delegated to
        :func:`lmlib.robust.map_landmarks_robust` ``(poses, measurements, R, options)``,
        the mapper with map management; its gate and sigma0 then come from
        ``options``, so ``gate``, ``sigma0``, ``method`` and ``initial`` must not be given.
        With every remedy off (``MapperOptions()``, or only the gate and sigma0
        changed) that is the lesson's algorithm, and it runs here, on the default
        method: the same associations and counts, means equal to round-off.
    initial : LandmarkMap, optional
        A map to continue from (for instance the result of an earlier run over
        the first scans): its landmarks keep their indices, new ones are numbered
        after them, and the result's ``associations`` are ``initial.associations``
        followed by those of these scans.  Its covariances are symmetrised exactly.
    scan_offsets : array_like of int, shape (K + 1,), optional
        With a flat ``measurements``: scan ``k`` is
        ``measurements[scan_offsets[k]:scan_offsets[k + 1]]`` (0 first, M last,
        never decreasing).  The map is the one the list of scans gives.

    Returns
    -------
    LandmarkMap
        Its ``assignments`` and ``scan_offsets`` hold the associations in flat
        form; the per-scan list ``associations`` is made when first read.

    Raises
    ------
    TypeError
        When ``method`` is not a string, ``initial`` not a LandmarkMap,
        ``measurements`` not a list of scans (without ``scan_offsets``), or
        ``scan_offsets`` not integers.
    ValueError
        On any malformed array, a non-positive gate or sigma0, an unknown method,
        or ``options`` together with ``gate``, ``sigma0``, ``method`` or ``initial``.
    """
    if options is not None:
        given = {k: v for k, v in dict(gate=gate, sigma0=sigma0, method=method,
                                       initial=initial).items() if v is not None}
        if scan_offsets is not None:  # the robust mapper takes scans
            measurements = _scans_of(*check_flat(poses, measurements, scan_offsets)[1:])
        if given:
            raise ValueError("with options, the gate and sigma0 are options.gate and "
                             "options.sigma0 and the association is options.association: "
                             "do not pass gate, sigma0, method or initial as well, got "
                             + ", ".join(f"{k}={v!r}" for k, v in given.items()))
        from .robust import MapperOptions, map_landmarks_robust  # lazy: the larger module

        if isinstance(options, MapperOptions) and _no_remedy(options):
            # every remedy off: the lesson's algorithm, so the lesson's fast path
            return map_landmarks(poses, measurements, R, options.gate, options.sigma0)
        return map_landmarks_robust(poses, measurements, R, options)
    if scan_offsets is not None:
        P, Z, offsets = check_flat(poses, measurements, scan_offsets)
        scans = None
    else:
        # the compiled mapper reads Z alone: the scans are wanted only for another method
        P, scans, Z, lens = _check_scans_flat(poses, measurements,
                                              want_scans=method not in (None, "compiled"))
        offsets = _offsets_of(lens)
    R_ = as_noise(R)
    g = LESSON_GATE if gate is None else as_positive(gate, "gate")
    s0 = LESSON_SIGMA0 if sigma0 is None else as_positive(sigma0, "sigma0")
    if method is not None and not isinstance(method, str):
        raise ArgumentTypeError(f"method must be a string, one of {METHODS}, got {method!r}")
    if method is not None and method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    start = _check_initial(initial)
    if method is None:
        method = default_method(len(Z), 0 if start is None else len(start.means))
    if method == "compiled" and not _numba_available():
        method = "indexed"  # the same map (see the module docstring), in numpy
    if method == "compiled":
        return _map_compiled(P, scans, R_, g, s0 * s0, start, flat=(Z, offsets))
    if scans is None:
        scans = _scans_of(Z, offsets)
    if isinstance(R_, NoiseModel) and len(Z):
        _model_covariances(R_, Z)  # a bad model is named before the run, as for "compiled"
    run = _MapperRun(R_, g, s0 * s0 * np.eye(2), method)
    if start is not None:
        run.load(start)
    run.process(P, scans)
    return run.result()


def _no_remedy(options) -> bool:
    """Is every remedy of these MapperOptions off (the lesson's algorithm, its gate and sigma0)?"""
    return (options.association == "nearest" and not options.jacobian_init
            and not options.tentative and options.prune_sigma is None and not options.merge)


def default_method(n_measurements: int, n_initial: int = 0) -> str:
    r"""The method ``map_landmarks`` uses when none is given: the cheaper one for this run.

    ``"compiled"`` costs about 0.5 us per measurement once its kernels are in the
    process, but loading them costs a fresh process 0.5 to 0.7 s of CPU (3 to 5 s
    the first time, when numba compiles them); ``"scan"`` costs nothing up front
    and about :math:`a + b\,n` per measurement against a map of :math:`n`
    landmarks.  So a run goes to ``"scan"`` when the kernels are not loaded yet
    and the estimate

    .. math:: t_	ext{scan} = M\,igl(a + b\,(n_0 + M/2)igr)

    (:math:`M` measurements, :math:`n_0` initial landmarks, the map growing by at
    most one landmark per measurement, on average half of them over the run;
    :data:`SCAN_S_PER_MEASUREMENT`, :data:`SCAN_S_PER_PAIR`) is below
    :data:`SCAN_BUDGET_S`, and to ``"compiled"`` otherwise: the lesson's world
    (106 measurements, about 10 ms) never compiles anything, a run of a few
    thousand measurements and more does.  Both give the same map and the same
    associations (module docstring), so the choice changes only the time.

    Parameters
    ----------
    n_measurements : int
        :math:`M`, measurements in the run.
    n_initial : int
        :math:`n_0`, landmarks of the initial map.

    Returns
    -------
    str
        ``"compiled"`` or ``"scan"``.
    """
    if _kernels_loaded():
        return DEFAULT_METHOD
    m = float(n_measurements)
    t_scan = m * (SCAN_S_PER_MEASUREMENT + SCAN_S_PER_PAIR * (n_initial + 0.5 * m))
    return "scan" if t_scan < SCAN_BUDGET_S else DEFAULT_METHOD


def _kernels_loaded() -> bool:
    """Has this process already compiled (or loaded) the compiled mapper's main kernel?"""
    module = sys.modules.get(f"{__package__}._compiled")
    # .overloads, not .signatures: the latter builds (and hashes) a list on every call,
    # a tenth of a millisecond, more than a small run's mapping
    return module is not None and bool(module.map_run.overloads)


def _numba_available() -> bool:
    """Is numba importable?  Without it the default runs ``"indexed"`` (warned once)."""
    global _NUMBA
    if _NUMBA is None:
        try:
            import numba  # noqa: F401
            _NUMBA = True
        except ImportError:
            _NUMBA = False
            warnings.warn("numba is not installed: map_landmarks(method='compiled') runs the "
                          "numpy 'indexed' mapper instead (same map, about 50x slower); "
                          "pip install 'numba>=0.60,<1'", RuntimeWarning, stacklevel=3)
    return _NUMBA


_NUMBA = None


def _check_initial(initial):
    """``initial`` checked, with exactly symmetric covariances; None stays None."""
    if initial is None:
        return None
    if not isinstance(initial, LandmarkMap):
        raise ArgumentTypeError(f"initial must be a LandmarkMap, got {type(initial).__name__}")
    means = as_points(initial.means, "initial.means")
    covs = as_covariances(initial.covs, "initial.covs", 2, len(means))
    counts = np.asarray(initial.counts)
    if counts.shape != (len(means),) or not np.issubdtype(counts.dtype, np.integer):
        raise ValueError(f"initial.counts must be {len(means)} integers, got {initial.counts!r}")
    covs = 0.5 * (covs + np.swapaxes(covs, 1, 2))
    # the flat form (no Python step per scan of the initial map)
    return LandmarkMap(means.copy(), covs, counts.astype(np.int64),
                       assignments=np.array(initial.assignments, dtype=np.int64),
                       scan_offsets=np.array(initial.scan_offsets, dtype=np.int64))


def _map_compiled(P, scans, R, gate, sigma0_sq, start=None, lam_small=None, stats=None,
                  flat=None):
    """``map_landmarks(method="compiled")`` on checked inputs (see :mod:`lmlib._compiled`).

    ``R`` is a checked 2x2 matrix or a noise model (evaluated here for every
    measurement, vectorised; a constant R is passed as one entry, the fast case).
    ``flat`` is ``(Z, scan_offsets)``, the measurements in flat form, when the
    caller has them (then ``scans`` is not read); ``stats``, a dict, receives the
    kernel's counters.
    """
    from . import _compiled as C  # lazy: importing lmlib must not import numba

    if flat is None:
        lens = np.fromiter(map(len, scans), dtype=np.int64, count=len(scans))
        Z = np.concatenate(scans) if len(scans) else np.zeros((0, 2))
        scan_off = _offsets_of(lens)
    else:
        Z, scan_off = flat
    M = len(Z)
    pose_of = np.repeat(np.arange(len(P), dtype=np.int64), np.diff(scan_off))
    n0 = 0 if start is None else len(start.means)
    lam0 = sigma0_sq
    if n0:
        lam0 = max(lam0, float(np.max(_max_eigenvalues(start.covs))))
    if lam_small is None:
        lam_small = LAM_SMALL_FRACTION * sigma0_sq
    R00, R01, R11 = _noise_entries(R, Z)
    # one R per measurement (stride 1), or the constant one for all (stride 0)
    r_step = 1 if len(R00) == M and isinstance(R, NoiseModel) else 0
    if r_step == 0 and len(R00) == 0:
        R00, R01, R11 = np.ones(1), np.zeros(1), np.ones(1)  # no measurement reads them
    # The grids cover where the measurements put landmarks (and the initial means),
    # and nothing else: an extent taken from the data alone makes the cells, and so
    # the landmarks visited per measurement, the same for a world translated far from
    # the origin (UTM coordinates) or rotated.  Any extent keeps the queries exact
    # (points outside are clamped to the border cells).
    # every g(x, z) (filled by the box's pass, C.inverse_all) and both query radii
    G = np.empty((M, 4))
    x0, y0, w, h = _data_extent(P, Z, pose_of, None if start is None else start.means,
                                box=lambda P, Z, pose_of: C.inverse_all(P, Z, pose_of, G))
    # a typical range and R for the cells' size (any size is exact): the median of
    # a fixed subsample, as good for this and a fraction of a full median's cost
    step = max(1, M // 1024)
    r_typ = float(np.median(Z[::step, 0])) if M else 1.0
    max_cells = 4 * (M + n0) + 4096
    grid, offsets = [x0, y0], 0
    # the cells' size only sets how many cells a query visits (any size is exact)
    if r_step:
        step = max(1, len(R00) // 1024)
        R_rr, R_bb = float(np.median(R00[::step])), float(np.median(R11[::step]))
    else:
        R_rr, R_bb = float(R00[0]), float(R11[0])
    # The wide grid holds few landmarks (those seen once or twice), so its cells can be
    # wider than its radius: fewer cells per query for a few more landmarks visited
    # (twice the radius: 1.02 to 1.03x, measured side by side at N = 1e3 and 1e4)
    for lam, widen in ((lam0, 2.0), (lam_small, 1.0)):
        c = widen * C.gate_radius(r_typ, lam, gate, R_rr, R_bb)
        c = max(c, math.sqrt(w * h / max_cells))
        nx, ny = int(w // c) + 1, int(h // c) + 1
        grid += [c, nx, ny]
        offsets += nx * ny
    grid = np.array(grid + [lam0], dtype=float)  # lam0: the wide radii of G
    C.radii_all(Z, R00, R11, r_step, lam0, lam_small, gate, G)
    head = np.full(offsets, -1, dtype=np.int32)
    # room for a first guess of the map (the lesson's worlds start about one landmark
    # in six measurements); the loop returns when it is full and the store doubles
    cap = max(64, 2 * n0, n0 + M // 4)
    st = _CompiledStore(cap)
    if n0:
        st.mx[:n0], st.my[:n0] = start.means[:, 0], start.means[:, 1]
        st.s00[:n0], st.s01[:n0], st.s11[:n0] = (start.covs[:, 0, 0], start.covs[:, 0, 1],
                                                 start.covs[:, 1, 1])
        st.counts[:n0] = start.counts
        st.lam[:n0] = _max_eigenvalues(start.covs)
        C.file_all(n0, grid, head, lam_small, st.L, st.nxt, st.prv, st.cell_of)
    assoc = np.empty(M, dtype=np.int64)
    counters = np.zeros(2, dtype=np.int64)
    k, n, lam_wide = 0, n0, lam0
    while True:
        k, n, lam_wide = C.map_run(k, P, Z, pose_of, G, R00, R01, R11, r_step, gate, sigma0_sq,
                                   lam_small, grid, head, n, lam_wide, *st.arrays(), assoc,
                                   counters)
        if k == M:
            break
        st.grow()
    if stats is not None:
        stats.update(d2_evaluations=int(counters[0]), visited=int(counters[1]),
                     storage_bytes=st.nbytes() + head.nbytes + grid.nbytes, landmarks=n)
    covs = np.empty((n, 2, 2))
    covs[:, 0, 0], covs[:, 0, 1], covs[:, 1, 0], covs[:, 1, 1] = (st.s00[:n], st.s01[:n],
                                                                  st.s01[:n], st.s11[:n])
    if start is not None:  # the initial map's associations, then these scans'
        assoc = np.concatenate([start.assignments, assoc])
        scan_off = np.concatenate([start.scan_offsets, start.scan_offsets[-1] + scan_off[1:]])
    # the flat form: the per-scan list is made only if it is read (LandmarkMap)
    return LandmarkMap(np.column_stack([st.mx[:n], st.my[:n]]), covs, st.counts[:n].copy(),
                       assignments=assoc, scan_offsets=scan_off)


def _scans_of(Z, offsets):
    """The scans of a flat run, as views of ``Z`` (for the methods that go scan by scan)."""
    off = offsets.tolist()
    return list(map(Z.__getitem__, map(slice, off[:-1], off[1:])))


def _data_extent(P, Z, pose_of, means=None, box=None):
    """``(x0, y0, width, height)`` of the box holding every ``g(x, z)`` and ``means``, 1 m margin.

    Parameters
    ----------
    P : ndarray, shape (K, 3)
    Z : ndarray, shape (M, 2)
    pose_of : ndarray of int, shape (M,)
        The pose of each measurement.
    means : ndarray, shape (n, 2), optional
        Landmarks of an initial map.
    box : callable, optional
        ``box(P, Z, pose_of)`` -> ``(x_min, y_min, x_max, y_max)`` of the ``g(x, z)``
        (the compiled one-pass :func:`lmlib._compiled.extent`); numpy by default.

    Returns
    -------
    tuple of float
        Lower-left corner and side lengths, metres; a 2 m square around the first
        pose (or the origin) when there is nothing to cover.
    """
    if box is not None and len(Z):
        x_lo, y_lo, x_hi, y_hi = box(P, Z, pose_of)
        xs, ys = [np.array([x_lo, x_hi])], [np.array([y_lo, y_hi])]
    else:
        heading = P[pose_of, 2] + Z[:, 1]
        xs = [P[pose_of, 0] + Z[:, 0] * np.cos(heading)]
        ys = [P[pose_of, 1] + Z[:, 0] * np.sin(heading)]
    if means is not None:
        xs.append(means[:, 0])
        ys.append(means[:, 1])
    xs, ys = np.concatenate(xs), np.concatenate(ys)
    if len(xs) == 0:
        cx, cy = (float(P[0, 0]), float(P[0, 1])) if len(P) else (0.0, 0.0)
        return cx - 1.0, cy - 1.0, 2.0, 2.0
    x0, y0 = float(xs.min()) - 1.0, float(ys.min()) - 1.0
    return x0, y0, float(xs.max()) - x0 + 1.0, float(ys.max()) - y0 + 1.0


#: The narrow grid of the compiled mapper holds landmarks whose covariance's largest
#: eigenvalue is at most this fraction of sigma0^2 (a landmark seen twice is far below).
LAM_SMALL_FRACTION = 1.0 / 16.0


def _max_eigenvalues(covs):
    """Largest eigenvalue of each symmetric 2x2 in ``covs`` (n, 2, 2), in closed form."""
    a, b, c = covs[:, 0, 0], covs[:, 0, 1], covs[:, 1, 1]
    return 0.5 * (a + c) + np.hypot(0.5 * (a - c), b)


class _CompiledStore:
    """The compiled mapper's per-landmark arrays, grown by doubling between kernel calls.

    The floats a query reads, mean and covariance (and the eigenvalue bound), are one
    row of ``L`` (cap, 8), 64 bytes: one cache line per landmark visited, and one
    array for the loop to hold instead of six (fewer values spilled from registers).
    """

    _FIELDS = (("L", float), ("counts", np.int64), ("nxt", np.int32), ("prv", np.int32),
               ("cell_of", np.int64))

    def __init__(self, cap):
        for name, dtype in self._FIELDS:
            setattr(self, name, np.zeros((cap, 8) if name == "L" else cap, dtype=dtype))

    # the columns of L, by name (views)
    mx = property(lambda self: self.L[:, 0])
    my = property(lambda self: self.L[:, 1])
    s00 = property(lambda self: self.L[:, 2])
    s01 = property(lambda self: self.L[:, 3])
    s11 = property(lambda self: self.L[:, 4])
    lam = property(lambda self: self.L[:, 5])

    def arrays(self):
        return tuple(getattr(self, name) for name, _ in self._FIELDS)

    def grow(self):
        for name, dtype in self._FIELDS:
            old = getattr(self, name)
            new = np.zeros((2 * len(old),) + old.shape[1:], dtype=dtype)
            new[: len(old)] = old
            setattr(self, name, new)

    def nbytes(self):
        return sum(a.nbytes for a in self.arrays())


class _MapperRun:
    """The mapper between two measurements: map, index and associations so far.

    ``map_landmarks`` makes one, feeds it every scan and returns its result; the
    benchmark (``tools/benchmark_mapper.py``) also copies one part-way through a
    run, so that all three methods can be timed on the same stretch of
    measurements with the same map.  Inputs are assumed checked.
    """

    def __init__(self, R, gate, Sigma0, method):
        # R: a checked 2x2 matrix, or a noise model evaluated scan by scan (_scan_noise)
        self.R, self.gate, self.Sigma0, self.method = R, gate, Sigma0, method
        self.store = _GrowingMap()
        self.associations: list = []
        # Largest eigenvalue of any covariance ever stored: an upper bound on every
        # current one, so a gate radius computed from it holds for the whole map.
        self.lam = max_eigenvalue(Sigma0)
        # Cells as wide as twice the range half-width of the gate for a fresh (the
        # widest) landmark: a query then visits a handful of cells.
        R_cell = R.covariance(np.array([1.0, 0.0])) if isinstance(R, NoiseModel) else R
        self.index = GridIndex(2.0 * math.sqrt(gate * (self.lam + float(R_cell[0, 0]))))

    def _scan_noise(self, scan):
        """Every measurement's R in ``scan``: the constant matrix, or the model's (vectorised).

        The model's values are those :func:`_map_compiled` evaluates for the whole
        run at once (the same elementwise operations), so the decisions agree.
        """
        if isinstance(self.R, NoiseModel):
            return _model_covariances(self.R, scan) if len(scan) else []
        return [self.R] * len(scan)

    def load(self, start: LandmarkMap) -> None:
        """Continue from the checked map ``start`` instead of an empty one."""
        n = len(start.means)
        st = self.store = _GrowingMap(max(2 * n, 64))
        st.means[:n], st.covs[:n], st.counts[:n], st.n = start.means, start.covs, start.counts, n
        self.associations = [a.copy() for a in start.associations]
        if n:
            self.lam = max(self.lam, float(np.max(_max_eigenvalues(start.covs))))
        for x, y in start.means:
            self.index._insert(float(x), float(y))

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
        store, gate, Sigma0, method = self.store, self.gate, self.Sigma0, self.method
        for pose, scan in zip(P, scans):
            chosen = np.empty(len(scan), dtype=np.int64)
            for j, (z, R) in enumerate(zip(scan, self._scan_noise(scan))):
                best, best_d2 = _nearest(store, pose, z, R, method)
                if best >= 0 and best_d2 <= gate:
                    if method == "loop":  # the oracle: lmlib.ekf's own update
                        mu, Sigma, _, _ = _update(store.means[best], store.covs[best], pose, z, R)
                    else:
                        mu, Sigma = _ekf_step(store.means[best], store.covs[best], pose, z, R)
                    store.means[best], store.covs[best] = mu, Sigma
                    store.counts[best] += 1
                else:
                    best = store.add(np.array(_inverse(float(pose[0]), float(pose[1]),
                                                       float(pose[2]), float(z[0]), float(z[1]))),
                                     Sigma0)
                chosen[j] = best
            self.associations.append(chosen)

    def _process_indexed(self, P, scans) -> None:
        """The same steps as :meth:`process`, with d^2 evaluated on the index's candidates only.

        The candidates hold every landmark whose d^2 can be within the gate
        (:func:`lmlib.spatial_index.gate_radius`), in increasing index order, and
        d^2 comes from the same :func:`_d2_kernel` as ``"scan"``: so the
        chosen landmark, the gate decision and the update are those of ``"scan"``.
        """
        store, index, gate, Sigma0 = self.store, self.index, self.gate, self.Sigma0
        lam = self.lam
        for pose, scan in zip(P, scans):
            chosen = np.empty(len(scan), dtype=np.int64)
            px, py, th = float(pose[0]), float(pose[1]), float(pose[2])
            for j, (z, R) in enumerate(zip(scan, self._scan_noise(scan))):
                # the radius of this measurement's R: the proof holds for each R
                R_rr, R_bb = float(R[0, 0]), float(R[1, 1])
                r, phi = float(z[0]), float(z[1])
                # g(x, z): where this measurement puts its landmark (the disc's centre).
                cx, cy = _inverse(px, py, th, r, phi)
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
                    best = store.add((cx, cy), Sigma0)
                    index._insert(cx, cy)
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
        dx, dy = store.means[i, 0] - pose[0], store.means[i, 1] - pose[1]
        if dx * dx + dy * dy < _Q_MIN:
            continue  # a mean on (or next to) the sensor cannot be observed: d^2 = inf
        y, _, _, S = _innovation(store.means[i], store.covs[i], pose, z, R)
        d2 = float(y @ np.linalg.solve(S, y))
        if d2 < best_d2:  # strict: ties keep the lowest index, as argmin does
            best, best_d2 = i, d2
    return best, best_d2


#: The EKF update on floats shared by ``"scan"`` and ``"indexed"`` (its home is
#: :mod:`lmlib.ekf`; the compiled kernel holds a copy checked against it).
_ekf_step = _update_floats


def _d2_kernel(pose, z, means, covs, R):
    r"""d^2 of one measurement against many landmarks: the d^2 of ``innovations``, alone.

    The terms of :func:`lmlib.association._innovation_terms` and the closed form
    :func:`lmlib.gating._d2_2x2`, without assembling y and S: the d^2 of
    :func:`lmlib.association.innovations` bit for bit, at a third of its cost.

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
        d^2; ``inf`` for a mean within :data:`MIN_RANGE` of the sensor (exactly on
        it included, as in ``innovations``).
    """
    dx, dy = means[:, 0] - pose[0], means[:, 1] - pose[1]
    near = dx * dx + dy * dy < _Q_MIN
    if near.any():  # unobservable (H overflows): a harmless stand-in, then d^2 = inf
        means = np.where(near[:, None], np.asarray(pose[:2]) + 1.0, means)
    y_r, y_b, S_rr, S_rb, S_bb, _ = _innovation_terms(pose, z, means, covs, R)
    d2 = _d2_2x2(y_r, y_b, S_rr, S_rb, S_bb)
    if near.any():
        d2[near] = np.inf
    return d2


#: A landmark closer than this to the sensor (metres) cannot be observed: its d^2 is
#: ``inf`` in every mapper, as for one exactly on the sensor.  Nearer, the bearing
#: row of H (1/r) squared times a covariance overflows or loses every digit (r^2 is
#: subnormal below 1.5e-154 m); at 1e-100 m, priors up to 1e30 I stay finite.
MIN_RANGE = 1e-100
_Q_MIN = MIN_RANGE * MIN_RANGE
