"""Input checks shared by every public function of lmlib.

Each checker turns an array-like into a float numpy array of the expected
shape, or raises a :class:`ValueError` that names the argument and says what
was expected.  Doing this once at the boundary means no caller ever sees a
bare numpy traceback from deep inside a formula.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

# Relative tolerance for "this covariance is symmetric": round-off from a few
# thousand products stays far below it, a transposition typo does not.
SYMMETRY_RTOL = 1e-9

_FLOAT64 = np.dtype(np.float64)


class ArgumentTypeError(TypeError, ValueError):
    """An argument of the wrong type (a string, a bool, a non-number) where a number was expected.

    A ``TypeError``, as the validation contract asks, and also a ``ValueError``, so
    callers and tests written against the earlier ``ValueError`` keep working.
    """


def as_float_array(value, name: str, shape: tuple[int | None, ...] | None = None) -> np.ndarray:
    """Return ``value`` as a finite float array, checking its shape.

    ``shape`` may contain ``None`` for a free dimension.
    """
    if type(value) is np.ndarray and value.dtype == _FLOAT64:
        # The common case, a float array: the same copy np.array would make, without
        # the type checks below (a float64 array is neither a string nor booleans).
        arr = value.copy()
    else:
        if isinstance(value, (str, bytes)):
            raise ArgumentTypeError(f"{name} must be numeric, got a string {value!r}")
        if isinstance(value, (bool, np.bool_)) or getattr(value, "dtype", None) == np.bool_:
            raise ArgumentTypeError(f"{name} must be numeric, got booleans {value!r}")
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError) as exc:  # ragged nesting, None, objects
            raise ValueError(f"{name} must be an array of numbers, got {type(value).__name__}") from exc
    # An exact shape match needs no loop; a shape with a free (None) dimension never
    # compares equal and takes the loop.
    if shape is not None and arr.shape != shape:
        ok = arr.ndim == len(shape) and all(
            want is None or want == got for want, got in zip(shape, arr.shape)
        )
        if not ok:
            expected = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
            if len(shape) == 1:
                expected = expected[:-1] + ",)"
            raise ValueError(f"{name} must have shape {expected}, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must contain only finite numbers, got {arr.tolist()!r}")
    return arr


def _try_float_array(value):
    """``value`` as a float array, or None when it is not one (as_float_array then says why)."""
    if isinstance(value, (str, bytes)):
        return None
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):  # ragged, or not numbers
        return None


def as_pose(pose, name: str = "pose") -> np.ndarray:
    """A pose ``(x, y, theta)``: metres, metres, radians. Shape (3,)."""
    return as_float_array(pose, name, (3,))


def as_point(point, name: str = "landmark") -> np.ndarray:
    """A planar point ``(m_x, m_y)`` in metres. Shape (2,)."""
    return as_float_array(point, name, (2,))


def as_points(points, name: str = "landmarks") -> np.ndarray:
    """A stack of planar points. Shape (N, 2); N may be 0."""
    arr = _try_float_array(points)
    if isinstance(arr, np.ndarray) and arr.size == 0:
        return np.zeros((0, 2))
    return as_float_array(points, name, (None, 2))


def as_measurement(z, name: str = "z") -> np.ndarray:
    """A range-bearing measurement ``(r, bearing)``: r > 0 in metres, bearing in radians."""
    arr = as_float_array(z, name, (2,))
    if arr[0] <= 0.0:
        raise ValueError(f"{name}[0] is a range and must be > 0 metres, got {arr[0]!r}")
    return arr


def as_covariance(matrix, name: str, dim: int) -> np.ndarray:
    """A symmetric positive-definite ``dim`` x ``dim`` covariance matrix."""
    arr = as_float_array(matrix, name, (dim, dim))
    check_spd(arr, name)
    return arr


def as_covariances(matrices, name: str, dim: int, count: int | None = None) -> np.ndarray:
    """A stack of symmetric positive-definite covariances. Shape (N, dim, dim)."""
    arr = _try_float_array(matrices)
    if isinstance(arr, np.ndarray) and arr.size == 0 and (count in (None, 0)):
        return np.zeros((0, dim, dim))
    arr = as_float_array(matrices, name, (count, dim, dim))
    check_spd(arr, name)
    return arr


def check_spd(arr: np.ndarray, name: str) -> None:
    """Raise unless every matrix in ``arr`` (shape (..., n, n)) is symmetric positive-definite."""
    if arr.shape == (2, 2) and _clearly_spd_2x2(*arr.ravel().tolist()):
        return
    stack = arr.reshape((-1,) + arr.shape[-2:])
    asym = np.abs(stack - np.swapaxes(stack, -1, -2)).max(axis=(-1, -2), initial=0.0)
    scale = np.abs(stack).max(axis=(-1, -2), initial=1e-300)
    bad = asym > SYMMETRY_RTOL * scale
    if np.any(bad):
        k = int(np.argmax(bad))
        label = name if arr.ndim == 2 else f"{name}[{k}]"
        raise ValueError(f"{label} must be symmetric, got {stack[k].tolist()!r}")
    try:
        np.linalg.cholesky(stack)
    except np.linalg.LinAlgError:
        eig = np.linalg.eigvalsh(stack)
        k = int(np.argmin(eig.min(axis=-1)))
        label = name if arr.ndim == 2 else f"{name}[{k}]"
        raise ValueError(
            f"{label} must be positive-definite (all eigenvalues > 0), "
            f"got eigenvalues {eig[k].tolist()!r}"
        ) from None


def _clearly_spd_2x2(a: float, b: float, c: float, d: float) -> bool:
    """True when ``[[a, b], [c, d]]`` passes both checks of :func:`check_spd` with room to spare.

    The same two tests on Python floats, for the one matrix shape that every EKF step
    checks (numpy's reductions and LAPACK cost microseconds each on a 2x2). The symmetry
    test is :func:`check_spd`'s, operation for operation. Positive-definiteness is the
    2x2 Cholesky factorisation written out (``l11 = sqrt(a)``, ``l21 = c / l11``, then
    ``d - l21^2 > 0``), accepted only with a relative margin of 1e-12, far above its
    round-off; anything closer to the boundary, and every failure, goes to the general
    path, so the decisions and the messages are numpy's.
    """
    scale = max(abs(a), abs(b), abs(c), abs(d), 1e-300)
    if abs(b - c) > SYMMETRY_RTOL * scale or not a > 0.0:
        return False
    l21 = c / math.sqrt(a)
    return d - l21 * l21 > 1e-12 * abs(d)


def as_probability(p, name: str) -> float:
    """A probability strictly inside (0, 1)."""
    if isinstance(p, bool) or not isinstance(p, (numbers.Real, np.floating, np.integer)):
        raise ArgumentTypeError(f"{name} must be a number in (0, 1), got {p!r}")
    p = float(p)
    if not (0.0 < p < 1.0):
        raise ValueError(f"{name} must lie strictly between 0 and 1, got {p!r}")
    return p


def as_positive(value, name: str) -> float:
    """A finite number > 0."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise ArgumentTypeError(f"{name} must be a positive number, got {value!r}")
    value = float(value)
    if not (np.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return value


def as_positive_int(value, name: str) -> int:
    """An integer >= 1."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Integral, np.integer)):
        raise ArgumentTypeError(f"{name} must be an integer >= 1, got {value!r}")
    if value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)
