r"""Nearest-neighbour data association with a chi-square gate.

For a measurement :math:`\mathbf{z}` and every landmark :math:`i` of the map,
form the innovation :math:`\mathbf{y}_i` and its covariance
:math:`\mathbf{S}_i = \mathbf{H}_i\boldsymbol{\Sigma}_i\mathbf{H}_i^\top + \mathbf{R}`,
then :math:`d_i^2 = \mathbf{y}_i^\top\mathbf{S}_i^{-1}\mathbf{y}_i`.  The
measurement goes to :math:`i^* = \arg\min_i d_i^2` if :math:`d_{i^*}^2` is
within the gate, and starts a new landmark otherwise.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._validation import (
    SYMMETRY_RTOL,
    _try_float_array,
    as_covariances,
    as_float_array,
    as_measurement,
    as_points,
    as_pose,
    as_positive,
)
from .angles import _wrap
from .gating import _d2_2x2
from .jacobians import _H
from .noise import NoiseModel, as_noise


class Innovations(NamedTuple):
    """Innovations of one measurement against many landmarks; unpacks as ``y, S, d2``."""

    y: np.ndarray
    """``z - h(pose, mu_i)``, bearing wrapped into [-pi, pi), shape (N, 2)."""
    S: np.ndarray
    """``H_i Sigma_i H_i^T + R``, shape (N, 2, 2), exactly symmetric."""
    d2: np.ndarray
    """``y_i^T S_i^{-1} y_i``, shape (N,); ``inf`` for a mean exactly on the sensor."""


def innovations(pose, z, means, covs, R) -> Innovations:
    r"""Innovations, their covariances and d^2 of one measurement against many landmarks.

    Parameters
    ----------
    pose : array_like, shape (3,)
        Robot pose ``(x, y, theta)``.
    z : array_like, shape (2,) or (N, 2)
        Measurement ``(r, bearing)`` against every landmark; or one measurement per
        landmark, row ``i`` against landmark ``i`` (many independent trials at once:
        the same numbers as one call per row).
    means : array_like, shape (N, 2)
        Landmark means; N may be 0.
    covs : array_like, shape (N, 2, 2)
        Landmark covariances, symmetric positive-definite.
    R : array_like, shape (2, 2), or lmlib.noise.NoiseModel
        Measurement noise covariance; or a noise model, evaluated at ``z`` (at
        each row of ``z`` for one measurement per landmark).

    Returns
    -------
    Innovations
        ``(y, S, d2)`` of shapes (N, 2), (N, 2, 2), (N,).  d2 is ``inf`` for a
        landmark whose mean sits exactly on the sensor, which a range-bearing
        sensor cannot observe.

    Notes
    -----
    The arithmetic is that of the mappers' d^2 (:func:`_innovation_terms`, then
    :func:`lmlib.gating._d2_2x2`), so the d^2 are the mappers' bit for bit.
    """
    x = as_pose(pose)
    mu = as_points(means, "means")
    zz = _as_z(z, len(mu))
    Sig = _as_covs_2x2(covs, "covs")
    if len(Sig) != len(mu):
        raise ValueError(f"covs must hold one 2x2 matrix per mean: {len(mu)} means, "
                         f"{len(Sig)} covariances")
    noise = as_noise(R)
    if isinstance(noise, NoiseModel):
        # zz is (2,) or transposed (2, n): the model wants rows (r, bearing), and
        # _innovation_terms one R per landmark as (2, 2, n)
        noise = (_model_covariances(noise, zz.T).transpose(1, 2, 0) if zz.ndim == 2
                 else _model_covariances(noise, zz))
    return _innovations(x, zz, mu, Sig, noise)


def _model_covariances(model, z):
    """``model.covariance(z)`` checked: (2, 2) or (n, 2, 2), each symmetric positive-definite.

    A model written by a user can return anything; a covariance that is not a
    finite SPD matrix is reported with the measurement it was evaluated at.
    """
    try:
        Rz = np.asarray(model.covariance(z), dtype=float)
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"R: the noise model {type(model).__name__} failed on z: {exc}") from None
    want = np.shape(z)[:-1] + (2, 2)
    if Rz.shape != want:
        raise ValueError(f"R: the noise model {type(model).__name__} must return covariances "
                         f"of shape {want} for z of shape {np.shape(z)}, got shape {Rz.shape}")
    a, b, c, d = Rz[..., 0, 0], Rz[..., 0, 1], Rz[..., 1, 0], Rz[..., 1, 1]
    ok = (np.isfinite(Rz).all(axis=(-1, -2)) & (a > 0.0) & (a * d - b * c > 0.0)
          & (np.abs(b - c) <= SYMMETRY_RTOL * np.maximum(np.abs(a), np.abs(d))))
    if not np.all(ok):
        k = int(np.argmin(np.ravel(ok)))
        zk = np.reshape(z, (-1, 2))[k]
        Rk = np.reshape(Rz, (-1, 2, 2))[k]
        raise ValueError(f"R: the noise model {type(model).__name__} must give a finite "
                         f"symmetric positive-definite 2x2 covariance, got {Rk.tolist()!r} "
                         f"at z = {zk.tolist()!r}")
    return Rz


def _noise_entries(R, Z):
    """The entries ``(R_rr, R_rb, R_bb)`` of every measurement's R, as arrays, for the mappers.

    Parameters
    ----------
    R : ndarray, shape (2, 2), or NoiseModel
        Checked by :func:`lmlib.noise.as_noise`.
    Z : ndarray, shape (M, 2)
        The measurements ``(r, bearing)``.

    Returns
    -------
    R_rr, R_rb, R_bb : ndarray, shape (M,), or shape (1,) for a constant R
        m^2, m rad, rad^2; ``R_rb`` is the mean of the two off-diagonal entries,
        as :func:`_innovation_terms` forms it.  A constant R stays one entry (the
        mappers' fast case); a model is evaluated once, vectorised, for all M.
    """
    if isinstance(R, NoiseModel):
        Rz = _model_covariances(R, Z) if len(Z) else np.zeros((0, 2, 2))
    else:
        Rz = np.asarray(R, dtype=float)[None]
    return (np.ascontiguousarray(Rz[:, 0, 0]), 0.5 * (Rz[:, 0, 1] + Rz[:, 1, 0]),
            np.ascontiguousarray(Rz[:, 1, 1]))


def _as_z(z, n):
    """One measurement, shape (2,); or one per landmark, shape (n, 2), returned transposed.

    Transposed, ``z[0]`` and ``z[1]`` are the ranges and the bearings, so
    :func:`_innovation_terms` broadcasts them against the landmarks unchanged.
    """
    arr = _try_float_array(z)
    if arr is None or arr.ndim != 2:
        return as_measurement(z)
    zz = as_float_array(z, "z", (n, 2))
    if np.any(zz[:, 0] <= 0.0):
        raise ValueError(f"z[:, 0] are ranges and must be > 0 metres, got {zz[:, 0].min()!r}")
    return zz.T


def _as_covs_2x2(covs, name):
    """A stack of 2x2 covariances, checked in closed form (a > 0 and det > 0, symmetric).

    The same acceptance as :func:`lmlib._validation.as_covariances` (Sylvester's
    criterion is exact for 2x2) at a fraction of its cost, so that validating the
    input does not cost more than computing the innovations; a stack that fails
    goes through ``as_covariances`` for its error message.
    """
    arr = as_float_array(covs, name) if not (isinstance(covs, np.ndarray)
                                              and covs.dtype == np.float64) else covs
    if arr.ndim == 3 and arr.shape[1:] == (2, 2) and np.isfinite(arr).all():
        a, b, c, d = arr[:, 0, 0], arr[:, 0, 1], arr[:, 1, 0], arr[:, 1, 1]
        scale = np.maximum(np.maximum(np.abs(a), np.abs(b)), np.maximum(np.abs(c), np.abs(d)))
        if (np.all(np.abs(b - c) <= SYMMETRY_RTOL * scale) and np.all(a > 0.0)
                and np.all(a * d - b * c > 0.0)):
            return arr
    return as_covariances(covs, name, 2)


def _innovations(pose, z, means, covs, R) -> Innovations:
    """:func:`innovations` on checked arrays (the robust mapper's kernel)."""
    y_r, y_b, S_rr, S_rb, S_bb, at_sensor = _innovation_terms(pose, z, means, covs, R)
    d2 = _d2_2x2(y_r, y_b, S_rr, S_rb, S_bb)
    if at_sensor.any():
        d2[at_sensor] = np.inf
    S = np.empty((len(means), 2, 2))
    S[:, 0, 0], S[:, 0, 1], S[:, 1, 0], S[:, 1, 1] = S_rr, S_rb, S_rb, S_bb
    return Innovations(np.stack([y_r, y_b], axis=-1), S, d2)


def _innovation_terms(pose, z, means, covs, R):
    r"""The innovation and the entries of S for many landmarks, on checked arrays.

    The one home of the innovation of many landmarks: :func:`innovations`, the
    mappers' d^2 (:func:`lmlib.mapper._d2_kernel`) and, as a copy checked against
    it, the compiled kernel.  With :math:`\mathbf{h}_r, \mathbf{h}_\beta` the rows of
    H (:func:`lmlib.jacobians._H`),
    :math:`S_{rr} = \mathbf{h}_r^\top\boldsymbol{\Sigma}\mathbf{h}_r + R_{rr}`,
    :math:`S_{\beta\beta} = \mathbf{h}_\beta^\top\boldsymbol{\Sigma}\mathbf{h}_\beta + R_{\beta\beta}`
    and :math:`S_{r\beta}` the mean of the two off-diagonal products, the same
    operations as the EKF update on floats (:func:`lmlib.ekf._update_floats`).

    Returns
    -------
    y_r, y_b, S_rr, S_rb, S_bb : ndarray, shape (N,)
    at_sensor : ndarray of bool, shape (N,)
        Means exactly on the sensor (their entries are meaningless; d^2 is inf there).
    """
    dx = means[:, 0] - pose[0]
    dy = means[:, 1] - pose[1]
    at_sensor = (dx == 0.0) & (dy == 0.0)
    if at_sensor.any():
        dx = np.where(at_sensor, 1.0, dx)
    h00, h01, h10, h11 = _H(dx, dy)
    r = np.sqrt(dx * dx + dy * dy)
    y_r = z[0] - r
    y_b = _wrap(z[1] - np.arctan2(dy, dx) + pose[2])
    s00, s01, s11 = covs[:, 0, 0], covs[:, 0, 1], covs[:, 1, 1]
    u0, u1 = s00 * h00 + s01 * h01, s01 * h00 + s11 * h01  # Sigma h_r
    w0, w1 = s00 * h10 + s01 * h11, s01 * h10 + s11 * h11  # Sigma h_b
    # R is one (2, 2) matrix, or one per landmark stored as (2, 2, N): R[a, b] is then
    # the (N,) row of entries (the robust mapper's d^2 tables use the same layout)
    S_rr = h00 * u0 + h01 * u1 + R[0, 0]
    S_bb = h10 * w0 + h11 * w1 + R[1, 1]
    S_rb = 0.5 * ((h00 * w0 + h01 * w1) + (h10 * u0 + h11 * u1)) + 0.5 * (R[0, 1] + R[1, 0])
    return y_r, y_b, S_rr, S_rb, S_bb, at_sensor


def associate(pose, z, means, covs, R, gate):
    r"""Nearest landmark in Mahalanobis distance, if it passes the gate.

    Parameters
    ----------
    pose : array_like, shape (3,)
        Robot pose ``(x, y, theta)``.
    z : array_like, shape (2,)
        Measurement ``(r, bearing)``.
    means : array_like, shape (N, 2)
        Landmark means; N may be 0 (an empty map).
    covs : array_like, shape (N, 2, 2)
        Landmark covariances, each symmetric positive-definite.
    R : array_like, shape (2, 2), or lmlib.noise.NoiseModel
        Measurement noise covariance, or a noise model evaluated at ``z``.
    gate : float > 0
        Threshold on d^2, e.g. ``chi2_gate(0.99)``.

    Returns
    -------
    index : int
        The chosen landmark, or -1 when the map is empty or no landmark passes
        the gate (the caller then starts a new landmark).  Ties go to the lowest index.
    d2 : float
        The smallest d^2 over the map (``inf`` for an empty map), whether or
        not it passed the gate.
    """
    x = as_pose(pose)
    zz = as_measurement(z)
    mu = as_points(means, "means")
    Sig = as_covariances(covs, "covs", 2)
    if len(Sig) != len(mu):
        raise ValueError(f"covs must hold one 2x2 matrix per mean: {len(mu)} means, "
                         f"{len(Sig)} covariances")
    R_ = as_noise(R)
    if isinstance(R_, NoiseModel):
        R_ = _model_covariances(R_, zz)
    g = as_positive(gate, "gate")
    if len(mu) == 0:
        return -1, float("inf")
    _, _, d2 = _innovations(x, zz, mu, Sig, R_)
    best = int(np.argmin(d2))
    best_d2 = float(d2[best])
    return (best if best_d2 <= g else -1), best_d2
