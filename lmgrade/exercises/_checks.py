"""Helpers shared by the tests of exercises ex02-ex08: reference models and input generators.

Everything here runs in the grading process.  The models below are written
again from the equations (not imported from lmlib) so that tests can compare a
student's answer with an independent route, such as central finite differences
of the range-bearing model, as well as with lmlib.
"""

from __future__ import annotations

import numpy as np

from ..spec import Failure, _describe_inputs, as_result_array, show


def wrap(a):
    """Wrap angle(s) into [-pi, pi)."""
    return np.mod(np.asarray(a, dtype=float) + np.pi, 2.0 * np.pi) - np.pi


def h_model(pose, m) -> np.ndarray:
    """Range and bearing of point ``m`` (2,) seen from ``pose`` (3,)."""
    dx, dy = m[0] - pose[0], m[1] - pose[1]
    return np.array([np.hypot(dx, dy), wrap(np.arctan2(dy, dx) - pose[2])])


def g_model(pose, z) -> np.ndarray:
    """The inverse model: the point at range ``z[0]``, bearing ``z[1]`` from ``pose``."""
    a = pose[2] + z[1]
    return np.array([pose[0] + z[0] * np.cos(a), pose[1] + z[0] * np.sin(a)])


def fd_jacobian(f, x0, eps: float = 1e-6, angle_rows=()) -> np.ndarray:
    """Central finite-difference Jacobian of ``f`` at ``x0``.

    Rows listed in ``angle_rows`` are angles: their differences are wrapped, so
    a bearing that crosses +-pi between the two probes does not jump by 2 pi.
    """
    x0 = np.asarray(x0, dtype=float)
    cols = []
    for k in range(len(x0)):
        e = np.zeros_like(x0)
        e[k] = eps
        diff = np.asarray(f(x0 + e)) - np.asarray(f(x0 - e))
        for row in angle_rows:
            diff[row] = wrap(diff[row])
        cols.append(diff / (2.0 * eps))
    return np.column_stack(cols)


def random_spd(rng, n: int = 2, scale: float = 1.0, cond: float = 10.0) -> np.ndarray:
    """A random symmetric positive-definite matrix, eigenvalues in [scale, scale*cond]."""
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    eig = scale * np.exp(rng.uniform(0.0, np.log(cond), n))
    S = (Q * eig) @ Q.T
    return 0.5 * (S + S.T)


def random_pose(rng, spread: float = 10.0) -> np.ndarray:
    """A pose with position in [-spread, spread]^2 and any heading."""
    return np.array([*rng.uniform(-spread, spread, 2), rng.uniform(-np.pi, np.pi)])


def point_at(pose, r: float, bearing: float) -> np.ndarray:
    """The point at range ``r`` and bearing ``bearing`` from ``pose``."""
    return g_model(np.asarray(pose, dtype=float), np.array([r, bearing]))


def random_R(rng) -> np.ndarray:
    """A diagonal sensor noise: 0.05-0.3 m in range, 0.5-3 degrees in bearing."""
    return np.diag([rng.uniform(0.05, 0.3) ** 2, np.deg2rad(rng.uniform(0.5, 3.0)) ** 2])


def unpack(got, n: int, what: str, inputs=None):
    """The student's return value as a sequence of ``n`` items, or a Failure saying why not."""
    if not isinstance(got, (list, tuple)) or len(got) != n:
        kind = type(got).__name__
        size = f" of length {len(got)}" if isinstance(got, (list, tuple)) else ""
        raise Failure(f"{what}: expected a tuple of {n} values, got a {kind}{size}"
                      + _describe_inputs(inputs))
    return got


def _sci(a) -> str:
    """Numbers printed with 4 significant digits, tiny entries included."""
    return show(a, 4)


def expect_spd(matrix, what: str, inputs=None, rtol: float = 1e-9, shape=None) -> np.ndarray:
    """Fail unless ``matrix`` is a symmetric positive-definite 2-D array (of ``shape``).

    A negative variance on the diagonal is named as such: it is the commonest way a
    covariance goes wrong (a subtracted term, a sign error), and a comparison with
    a loose tolerance could otherwise let an elongated one through.
    """
    A = as_result_array(matrix, what, shape=shape, inputs=inputs)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] == 0:
        raise Failure(f"{what}: expected a square matrix, got shape {A.shape}"
                      + _describe_inputs(inputs))
    diag = np.diag(A)
    if np.any(diag <= 0.0):
        raise Failure(f"{what}: a covariance has positive variances on its diagonal, got "
                      f"{_sci(diag)} in {_sci(A)}" + _describe_inputs(inputs)
                      + "\n  hint: every term of a propagated covariance, J C J^T, adds "
                        "variance; nothing is subtracted")
    asym = np.max(np.abs(A - A.T))
    if asym > rtol * max(np.max(np.abs(A)), 1e-300):
        raise Failure(f"{what}: not symmetric (largest |A - A^T| = {asym:.3g}): {_sci(A)}"
                      + _describe_inputs(inputs)
                      + "\n  hint: symmetrise the result, 0.5 * (A + A.T), or use the Joseph form")
    with np.errstate(all="ignore"):
        try:
            eig = np.linalg.eigvalsh(0.5 * (A + A.T))
        except np.linalg.LinAlgError:
            eig = np.array([np.nan])
    if not np.all(np.isfinite(eig)):
        # Entries near the float limit (1e308) overflow in the eigen-solver: no covariance.
        raise Failure(f"{what}: its eigenvalues cannot be computed (entries too large?): {_sci(A)}"
                      + _describe_inputs(inputs))
    if eig.min() <= 0.0:
        raise Failure(f"{what}: not positive-definite: a direction with variance "
                      f"{_sci(eig.min())} <= 0 (eigenvalues {_sci(eig)}) in {_sci(A)}"
                      + _describe_inputs(inputs)
                      + "\n  hint: a covariance propagated as J C J^T (plus such terms) has no "
                        "direction of negative variance: compute it from the products, and "
                        "change none of its parts afterwards")
    return A


def _one_number(got, what, kind, inputs):
    arr = as_result_array(got, what, inputs=inputs, allow_inf=True)
    if arr.size != 1:
        raise Failure(f"{what}: expected {kind}, got shape {arr.shape}: {show(got)}"
                      + _describe_inputs(inputs))
    return float(arr.reshape(()))


def as_int(got, what: str, inputs=None) -> int:
    """The student's value as a Python int (an integral float is accepted)."""
    value = _one_number(got, what, "an integer", inputs)
    if not np.isfinite(value) or value != int(value):
        raise Failure(f"{what}: expected an integer, got {show(got)}" + _describe_inputs(inputs))
    return int(value)


def as_scalar(got, what: str, inputs=None, allow_inf: bool = False) -> float:
    """The student's value as one float (NaN never; infinity only if ``allow_inf``)."""
    value = _one_number(got, what, "one number", inputs)
    if np.isinf(value) and not allow_inf:
        raise Failure(f"{what}: expected a finite number, got {show(value)}"
                      + _describe_inputs(inputs))
    return value
