r"""Scoring a landmark map against the simulator's ground truth, and an oracle mapper.

A simulated :class:`lmlib.World` knows, for every measurement, which true
landmark produced it (``world.ids``; -1 for clutter).  A
:class:`lmlib.LandmarkMap` knows which estimated landmark every measurement
went to (``landmap.associations``).  Joining the two:

* **label of an estimated landmark**: the true id held by most of the
  measurements it absorbed.  A tie goes to a true landmark rather than to
  clutter, and between true landmarks to the smaller id.  A landmark whose
  label is -1 is a *clutter landmark*.
* **primary** of a true landmark: of the estimated landmarks labelled with it,
  the one that absorbed the most measurements (ties: the smaller index).  The
  others labelled with it are its **duplicates**.
* a measurement of true landmark t is a **wrong association** when the
  estimated landmark it went to is labelled with something other than t.  A
  measurement that went to a duplicate of t is not wrong (the duplicate is
  counted once, as a duplicate); one whose landmark was pruned is **rejected**.
* **position error** and **NEES** are taken over primaries:
  :math:`e = \lVert\boldsymbol{\mu} - \mathbf{m}\rVert` and
  :math:`\epsilon = (\boldsymbol{\mu}-\mathbf{m})^\top\boldsymbol{\Sigma}^{-1}(\boldsymbol{\mu}-\mathbf{m})`.
  For a consistent estimator each :math:`\epsilon` is chi-square with 2
  degrees of freedom, so the average of n of them lies in
  :math:`[\chi^2_{2n}(0.025)/n,\ \chi^2_{2n}(0.975)/n]` with probability 0.95
  :cite:`barshalom2001estimation`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ._validation import ArgumentTypeError
from .ekf import _update
from .gating import chi2_gate
from .initialization import init_landmark
from .maptypes import LandmarkMap


@dataclass(frozen=True)
class MapMetrics:
    """How a map compares with the truth (see the module text for each definition).

    Attributes
    ----------
    n_observable : int
        True landmarks measured at least once.
    n_landmarks : int
        Landmarks in the map.
    n_found : int
        True landmarks that have a primary.
    n_missing : int
        Observable true landmarks with no estimated landmark labelled with them.
    n_duplicates : int
        Estimated landmarks labelled with a true landmark that already has a primary.
    n_clutter_landmarks : int
        Estimated landmarks labelled -1 (made mostly of false alarms).
    n_real_measurements, n_wrong, n_rejected : int
        Measurements of true landmarks; those that went to a landmark labelled
        otherwise; those whose landmark is not in the map.
    wrong_rate : float
        ``n_wrong / n_real_measurements`` (0 if there are none).
    n_clutter_measurements, n_clutter_absorbed, n_clutter_in_real : int
        False alarms; those that ended up in a landmark of the map; those that
        ended up in a landmark labelled with a true landmark (and corrupt it).
    mean_error, p95_error : float
        Mean and 95th percentile of the primaries' position errors, metres
        (nan when there is no primary).
    nees : float
        Average NEES of the primaries (2 degrees of freedom each).
    nees_bounds : tuple of float
        The 95% interval of that average for a consistent estimator.
    """

    n_observable: int
    n_landmarks: int
    n_found: int
    n_missing: int
    n_duplicates: int
    n_clutter_landmarks: int
    n_real_measurements: int
    n_wrong: int
    n_rejected: int
    wrong_rate: float
    n_clutter_measurements: int
    n_clutter_absorbed: int
    n_clutter_in_real: int
    mean_error: float
    p95_error: float
    nees: float
    nees_bounds: tuple

    @property
    def duplicate_rate(self) -> float:
        """Duplicates per observable true landmark."""
        return self.n_duplicates / self.n_observable if self.n_observable else 0.0

    def as_dict(self) -> dict:
        """Plain numbers (for JSON), with ``duplicate_rate`` added."""
        d = asdict(self)
        d["nees_bounds"] = list(self.nees_bounds)
        d["duplicate_rate"] = self.duplicate_rate
        return d


def _check(landmap, world):
    from .worlds import World

    if not isinstance(world, World):
        raise ArgumentTypeError(f"world must be an lmlib.World, got {type(world).__name__}")
    if not isinstance(landmap, LandmarkMap):
        raise ArgumentTypeError(f"landmap must be an lmlib.LandmarkMap, got {type(landmap).__name__}")
    if len(landmap.associations) != len(world.ids):
        raise ValueError(f"landmap.associations must hold one array per scan of the world: "
                         f"{len(world.ids)} scans, {len(landmap.associations)} arrays")
    for k, (a, t) in enumerate(zip(landmap.associations, world.ids)):
        if len(a) != len(t):
            raise ValueError(f"landmap.associations[{k}] must have one entry per measurement "
                             f"of scan {k}: {len(t)} measurements, {len(a)} entries")
    n = landmap.n_landmarks
    assoc = np.concatenate([np.asarray(a, np.int64) for a in landmap.associations] or [[]])
    if np.any((assoc < -1) | (assoc >= n)):
        raise ValueError(f"landmap.associations must hold indices in [-1, {n - 1}]")
    true = np.concatenate([np.asarray(t, np.int64) for t in world.ids] or [[]])
    return assoc.astype(np.int64), true.astype(np.int64)


def landmark_labels(landmap, world) -> np.ndarray:
    """The true id each estimated landmark stands for (majority vote of its measurements).

    Returns
    -------
    ndarray of int, shape (n_landmarks,)
        A true landmark index, -1 for a clutter landmark, -2 for a landmark that
        absorbed no measurement at all.
    """
    assoc, true = _check(landmap, world)
    return _labels(assoc, true, landmap.n_landmarks, len(world.landmarks))


def _labels(assoc, true, n_est, n_true):
    labels = np.full(n_est, -2, np.int64)
    used = assoc >= 0
    # votes[e, t + 1]: measurements of true id t (column 0: clutter) absorbed by e
    votes = np.zeros((n_est, n_true + 1), np.int64)
    np.add.at(votes, (assoc[used], true[used] + 1), 1)
    has = votes.sum(axis=1) > 0
    real_best = votes[:, 1:].argmax(axis=1) if n_true else np.zeros(n_est, np.int64)
    real_votes = votes[np.arange(n_est), real_best + 1] if n_true else np.zeros(n_est, np.int64)
    # ties between a true landmark and clutter go to the true landmark
    labels[has] = np.where(real_votes[has] >= votes[has, 0], real_best[has], -1)
    return labels


def map_metrics(landmap, world) -> MapMetrics:
    """Score ``landmap`` against ``world``'s truth.

    Parameters
    ----------
    landmap : LandmarkMap
        A map built from ``world.poses`` and ``world.measurements``, with its
        ``associations`` (one entry per measurement, -1 for a rejected one).
    world : World
        The simulated run, with true landmarks and true ids.

    Returns
    -------
    MapMetrics
    """
    assoc, true = _check(landmap, world)
    n_est, n_true = landmap.n_landmarks, len(world.landmarks)
    labels = _labels(assoc, true, n_est, n_true)
    counts = np.bincount(assoc[assoc >= 0], minlength=n_est)

    primary = np.full(n_true, -1, np.int64)
    for e in np.argsort(-counts, kind="stable"):  # most measurements first
        t = labels[e]
        if t >= 0 and primary[t] < 0:
            primary[t] = e
    observable = np.unique(true[true >= 0])
    found = np.flatnonzero(primary >= 0)
    n_dup = int(np.sum(labels >= 0)) - len(found)

    real = true >= 0
    went = assoc >= 0
    label_of = np.full(len(assoc), -3, np.int64)  # -3: went to no landmark
    label_of[went] = labels[assoc[went]]
    wrong = real & went & (label_of != true)
    n_real = int(real.sum())

    if len(found):
        e = landmap.means[primary[found]] - world.landmarks[found]
        err = np.hypot(e[:, 0], e[:, 1])
        nees_each = np.einsum("ni,ni->n", e,
                              np.linalg.solve(landmap.covs[primary[found]], e[..., None])[..., 0])
        n = len(found)
        bounds = (chi2_gate(0.025, 2 * n) / n, chi2_gate(0.975, 2 * n) / n)
        mean_err, p95 = float(err.mean()), float(np.percentile(err, 95))
        nees = float(nees_each.mean())
    else:
        mean_err = p95 = nees = float("nan")
        bounds = (float("nan"), float("nan"))
    return MapMetrics(
        n_observable=len(observable), n_landmarks=n_est, n_found=len(found),
        n_missing=int(len(np.setdiff1d(observable, found))), n_duplicates=n_dup,
        n_clutter_landmarks=int(np.sum(labels == -1)), n_real_measurements=n_real,
        n_wrong=int(wrong.sum()), n_rejected=int(np.sum(real & ~went)),
        wrong_rate=float(wrong.sum() / n_real) if n_real else 0.0,
        n_clutter_measurements=int(np.sum(~real)), n_clutter_absorbed=int(np.sum(~real & went)),
        n_clutter_in_real=int(np.sum(~real & (label_of >= 0))),
        mean_error=mean_err, p95_error=p95, nees=nees, nees_bounds=bounds)


def oracle_map(world):
    r"""The map an EKF makes when it is told the true association of every measurement.

    Each true landmark starts at its first measurement with the Jacobian-propagated
    covariance :math:`\mathbf{G}_z\mathbf{R}\mathbf{G}_z^\top` and is updated by
    every later measurement of it; clutter is ignored.  Landmarks are indexed in
    the order they are first seen.  It is the yardstick for the error a mapper
    could reach with perfect data association.

    Parameters
    ----------
    world : World

    Returns
    -------
    LandmarkMap
        With ``associations`` from the true ids (-1 for clutter).
    """
    from .worlds import World

    if not isinstance(world, World):
        raise ArgumentTypeError(f"world must be an lmlib.World, got {type(world).__name__}")
    R = world.R
    index = {}
    means, covs, counts, associations = [], [], [], []
    for pose, scan, ids in zip(world.poses, world.measurements, world.ids):
        out = np.full(len(scan), -1, np.int64)
        for j, (z, t) in enumerate(zip(scan, ids)):
            if t < 0:
                continue
            if t not in index:
                mu, Sigma = init_landmark(pose, z, R)  # g(x, z), G_z R G_z^T
                index[t] = len(means)
                means.append(mu)
                covs.append(Sigma)
                counts.append(1)
            else:
                i = index[t]
                means[i], covs[i], _, _ = _update(means[i], covs[i], pose, z, R)
                counts[i] += 1
            out[j] = index[t]
        associations.append(out)
    n = len(means)
    return LandmarkMap(np.array(means).reshape(n, 2), np.array(covs).reshape(n, 2, 2),
                       np.array(counts, np.int64), associations)
