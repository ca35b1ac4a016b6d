r"""Calibrating a sensor's noise against surveyed landmarks, and testing consistency.

Calibration
-----------
With known poses :math:`\mathbf{x}_k`, known landmark positions
:math:`\mathbf{m}_i` and the landmark :math:`i` of each detection (a barcode, or
the nearest surveyed landmark), the residual of a detection is

.. math:: \mathbf{e} = \mathbf{z} - \mathbf{h}(\mathbf{x}_k, \mathbf{m}_i)
    \quad \text{(bearing wrapped)}.

:func:`calibrate_noise` estimates, per component, the **bias** (median residual)
and the **robust standard deviation**
:math:`\hat\sigma = 1.4826\,\operatorname{median}|e - \operatorname{median}(e)|`
(the MAD, scaled to equal :math:`\sigma` for Gaussian residuals, and unmoved by a
few per cent of outliers), pooled and in range bins: the bins' values at their
median ranges make a :class:`lmlib.noise.TabulatedNoise`.  It also measures what
the lesson's model assumes away: the fraction of residuals beyond
:math:`3\hat\sigma(r)` (0.27 % if Gaussian), the ratio of the plain variance to
:math:`\hat\sigma^2` (1 if Gaussian) and the lag-one correlation of the
standardised residuals of one landmark in consecutive scans (0 if white).

Consistency
-----------
A filter is *consistent* when its covariances describe its errors
:cite:`barshalom2001estimation`.  Two tests, each with its chi-square band
(:func:`consistency_report`):

* **NIS** of re-observations: :math:`\nu = \mathbf{y}^\top\mathbf{S}^{-1}\mathbf{y}`
  of each update is :math:`\chi^2_2`; the mean of n values lies in
  :math:`[\chi^2_{2n}(0.025)/n,\ \chi^2_{2n}(0.975)/n]` with probability 0.95, and the
  fraction above the 0.99 gate is 1 % (binomial band).  These are the updates of
  an EKF per landmark replayed along the given association.
* **NEES** of the final estimates against the truth,
  :math:`\epsilon = (\boldsymbol{\mu}-\mathbf{m})^\top\boldsymbol{\Sigma}^{-1}(\boldsymbol{\mu}-\mathbf{m})`,
  also :math:`\chi^2_2`: the band of the mean as above, and the band of the
  **median** of n values from the order statistic :math:`U_{(k)} \sim
  \mathrm{Beta}(k, n+1-k)` of uniforms, :math:`k = (n+1)/2`, mapped through
  the :math:`\chi^2_2` quantile :math:`-2\ln(1-u)` (the median of :math:`\chi^2_2`
  is :math:`2\ln 2 \approx 1.386`).

Both work on simulated runs and on real logs (:mod:`lmlib.mrclam`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._validation import ArgumentTypeError, as_float_array, as_points, as_positive_int
from .angles import _wrap
from .ekf import _update
from .initialization import init_landmark
from .maptypes import check_scans
from .noise import NoiseModel, TabulatedNoise, as_noise

#: 1 / Phi^{-1}(3/4): the MAD of a Gaussian times this is its standard deviation.
MAD_SCALE = 1.4826


class NoiseCalibration(NamedTuple):
    """The result of :func:`calibrate_noise`.

    Pass ``noise`` (or the whole result, which also carries ``rho``) to
    :func:`lmlib.sensor_options`.
    """

    noise: TabulatedNoise
    """Robust standard deviations at the bins' median ranges (range-dependent R)."""
    variance_noise: TabulatedNoise
    """``noise`` scaled by ``sqrt(variance_ratio)``: standard deviations whose squares
    are the residuals' variance, tails included.  What an EKF's averaging needs (a
    mean of many detections has the variance of the data, not of its core), and what
    the recipe maps with."""
    R: np.ndarray
    """Constant R from the pooled robust standard deviations, shape (2, 2)."""
    bias: np.ndarray
    """Median residual (range m, bearing rad), shape (2,)."""
    sigma: np.ndarray
    """Pooled robust standard deviations (m, rad), shape (2,)."""
    bin_edges: np.ndarray
    """Range bin edges, metres, shape (B + 1,)."""
    bin_ranges: np.ndarray
    """Median range in each bin, shape (B,)."""
    bin_sigma: np.ndarray
    """Robust standard deviations per bin, shape (B, 2)."""
    bin_counts: np.ndarray
    """Residuals per bin, shape (B,)."""
    tail_fraction: np.ndarray
    """Fraction of residuals beyond 3 robust sigma at their range, shape (2,)."""
    variance_ratio: np.ndarray
    """Plain variance over robust variance of the standardised residuals, shape (2,)."""
    rho: np.ndarray
    """Lag-one correlation of one landmark's standardised residuals, shape (2,)."""
    residuals: np.ndarray
    """Every residual (range, bearing), shape (N, 2)."""
    ranges: np.ndarray
    """The measured range of each residual, shape (N,)."""


def _robust_sigma(e):
    """1.4826 x the median absolute deviation from the median, per column."""
    return MAD_SCALE * np.median(np.abs(e - np.median(e, axis=0)), axis=0)


def residuals(poses, scans, landmarks, ids):
    r"""Residuals :math:`\mathbf{z} - \mathbf{h}(\mathbf{x}_k, \mathbf{m}_{i})` of labelled detections.

    Parameters
    ----------
    poses : array_like, shape (K, 3)
    scans : list of array_like, each shape (M_k, 2)
    landmarks : array_like, shape (N, 2)
        Known landmark positions, metres.
    ids : list of array_like of int, each shape (M_k,)
        The landmark of each detection; negative for none (clutter, unknown).

    Returns
    -------
    e : ndarray, shape (n, 2)
        Residuals (range m, bearing rad, wrapped) of the labelled detections.
    r : ndarray, shape (n,)
        Their measured ranges.
    scan : ndarray of int, shape (n,)
        Their scan index.
    landmark : ndarray of int, shape (n,)
        Their landmark index.
    """
    P, Z = check_scans(poses, scans)
    L = as_points(landmarks, "landmarks")
    I = _check_ids(ids, Z, len(L))
    k = np.concatenate([np.full(len(z), i) for i, z in enumerate(Z)] or [np.zeros(0, int)])
    z = np.concatenate(Z) if Z else np.zeros((0, 2))
    lm = np.concatenate(I) if I else np.zeros(0, np.int64)
    use = lm >= 0
    k, z, lm = k[use].astype(np.int64), z[use], lm[use]
    d = L[lm] - P[k, :2]
    e = np.column_stack([z[:, 0] - np.hypot(d[:, 0], d[:, 1]),
                         _wrap(z[:, 1] - np.arctan2(d[:, 1], d[:, 0]) + P[k, 2])])
    return e, z[:, 0], k, lm


def _check_ids(ids, scans, n_landmarks):
    if not isinstance(ids, (list, tuple)):
        raise ArgumentTypeError(f"ids must be a list with one integer array per scan, "
                                f"got {type(ids).__name__}")
    if len(ids) != len(scans):
        raise ValueError(f"ids must hold one array per scan: {len(scans)} scans, {len(ids)} arrays")
    out = []
    for k, (i, z) in enumerate(zip(ids, scans)):
        a = np.asarray(i)
        if a.size == 0:
            a = np.zeros(0, np.int64)
        if a.shape != (len(z),) or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"ids[{k}] must be {len(z)} integers (one per detection), "
                             f"got {a.tolist()!r}")
        if np.any(a >= n_landmarks):
            raise ValueError(f"ids[{k}] refers to a landmark >= {n_landmarks} "
                             f"(the number of landmarks)")
        out.append(a.astype(np.int64))
    return out


def nearest_ids(poses, scans, landmarks, R):
    r"""The landmark each detection is nearest to, in :math:`d^2` with covariance R.

    :math:`d^2_i = \mathbf{y}_i^\top\mathbf{R}(\mathbf{z})^{-1}\mathbf{y}_i`,
    :math:`\mathbf{y}_i = \mathbf{z} - \mathbf{h}(\mathbf{x}, \mathbf{m}_i)`: nearest
    neighbour against the *surveyed* positions, the best any association can do
    without labels.  Against the true labels, its error rate is the floor that no
    mapper's association can be expected to beat (:func:`association_floor`).

    Returns
    -------
    list of ndarray of int
        Per scan, shape (M_k,).
    """
    P, Z = check_scans(poses, scans)
    L = as_points(landmarks, "landmarks")
    noise = as_noise(R)
    out = []
    for pose, z in zip(P, Z):
        if len(z) == 0 or len(L) == 0:
            out.append(np.full(len(z), -1, np.int64))
            continue
        Rz = noise.covariance(z) if isinstance(noise, NoiseModel) else np.broadcast_to(noise, (len(z), 2, 2))
        d = L - pose[:2]
        r = np.hypot(d[:, 0], d[:, 1])
        b = np.arctan2(d[:, 1], d[:, 0]) - pose[2]
        y = np.stack([z[:, None, 0] - r[None], _wrap(z[:, None, 1] - b[None])], axis=-1)
        Rinv = np.linalg.inv(Rz)
        d2 = np.einsum("mni,mij,mnj->mn", y, Rinv, y)
        out.append(np.argmin(d2, axis=1).astype(np.int64))
    return out


def association_floor(poses, scans, landmarks, ids, R) -> float:
    """Fraction of labelled detections whose nearest surveyed landmark is not their own.

    Parameters as :func:`calibrate_noise`; only detections with ``ids >= 0`` count.
    """
    near = nearest_ids(poses, scans, landmarks, R)
    _, Z = check_scans(poses, scans)
    I = _check_ids(ids, Z, len(as_points(landmarks, "landmarks")))
    t = np.concatenate(I) if I else np.zeros(0, np.int64)
    n = np.concatenate(near) if near else np.zeros(0, np.int64)
    real = t >= 0
    return float(np.mean(n[real] != t[real])) if real.any() else 0.0


def calibrate_noise(poses, scans, landmarks, ids=None, *, n_bins=5, bin_edges=None,
                    min_per_bin=20) -> NoiseCalibration:
    r"""Estimate a range-dependent noise model from residuals against known landmarks.

    Parameters
    ----------
    poses : array_like, shape (K, 3)
        Known poses ``(x, y, theta)``, one per scan.
    scans : list of array_like, each shape (M_k, 2)
        Detections ``(r, bearing)``.
    landmarks : array_like, shape (N, 2)
        Surveyed landmark positions, metres.
    ids : list of array_like of int, optional
        The landmark of each detection (negative: none).  ``None``: the nearest
        surveyed landmark in Euclidean distance to :math:`\mathbf{g}(\mathbf{x}, \mathbf{z})`
        (inside clusters this mislabels some, see :func:`association_floor`).
    n_bins : int >= 1
        Range bins, at quantiles of the measured ranges (so each holds as many
        residuals), unless ``bin_edges`` is given.
    bin_edges : array_like, shape (B + 1,), optional
        Explicit increasing bin edges, metres.
    min_per_bin : int >= 1
        Bins with fewer residuals are dropped from the table.

    Returns
    -------
    NoiseCalibration

    Raises
    ------
    ValueError
        On malformed input, or fewer than ``min_per_bin`` labelled detections.
    """
    P, Z = check_scans(poses, scans)
    L = as_points(landmarks, "landmarks")
    if len(L) == 0:
        raise ValueError("landmarks must hold at least one known landmark position")
    if ids is None:
        ids = _euclidean_nearest(P, Z, L)
    e, r, k, lm = residuals(P, Z, L, ids)
    min_per_bin = as_positive_int(min_per_bin, "min_per_bin")
    if len(e) < min_per_bin:
        raise ValueError(f"calibration needs at least min_per_bin = {min_per_bin} labelled "
                         f"detections, got {len(e)}")
    if bin_edges is None:
        n_bins = as_positive_int(n_bins, "n_bins")
        edges = np.quantile(r, np.linspace(0.0, 1.0, n_bins + 1))
        edges[0], edges[-1] = 0.0, np.inf
    else:
        edges = as_float_array(bin_edges, "bin_edges", (None,))
        if len(edges) < 2 or np.any(np.diff(edges) <= 0):
            raise ValueError(f"bin_edges must be at least two strictly increasing ranges, "
                             f"got {edges.tolist()!r}")
    which = np.clip(np.searchsorted(edges, r, side="right") - 1, 0, len(edges) - 2)
    centre, sig, cnt = [], [], []
    for b in range(len(edges) - 1):
        sel = which == b
        if sel.sum() >= min_per_bin:
            centre.append(float(np.median(r[sel])))
            sig.append(_robust_sigma(e[sel]))
            cnt.append(int(sel.sum()))
    if not centre:
        raise ValueError(f"no range bin holds min_per_bin = {min_per_bin} residuals")
    sig = np.array(sig)
    keep = np.concatenate([[True], np.diff(centre) > 0])  # ties of bin medians: keep the first
    model = TabulatedNoise(np.array(centre)[keep], sig[keep, 0], sig[keep, 1])
    bias = np.median(e, axis=0)
    pooled = _robust_sigma(e)

    # Standardised residuals: the range dependence taken out, so tails and
    # correlation are not confused with it.
    s_r, s_b = model.sigmas(r)
    u = (e - bias) / np.column_stack([s_r, s_b])
    tail = np.mean(np.abs(u) > 3.0, axis=0)
    var_ratio = np.var(u, axis=0) / np.square(_robust_sigma(u))
    scale = np.sqrt(var_ratio)
    full = TabulatedNoise(model.ranges, model.sigma_r * scale[0], model.sigma_phi * scale[1])
    return NoiseCalibration(model, full, np.diag(np.square(pooled)), bias, pooled, edges,
                            np.array(centre), sig, np.array(cnt), tail, var_ratio,
                            _lag_one(u, k, lm), e, r)


def _euclidean_nearest(P, Z, L):
    from .sensor import inverse_range_bearing

    out = []
    for pose, z in zip(P, Z):
        if len(z) == 0:
            out.append(np.zeros(0, np.int64))
            continue
        g = np.array([inverse_range_bearing(pose, zz) for zz in z])
        d = np.hypot(g[:, None, 0] - L[None, :, 0], g[:, None, 1] - L[None, :, 1])
        out.append(np.argmin(d, axis=1).astype(np.int64))
    return out


def _lag_one(u, scan, landmark):
    """Correlation of residual pairs of one landmark in scans k and k + 1, per column."""
    order = np.lexsort((scan, landmark))
    s, lm, uu = scan[order], landmark[order], u[order]
    nxt = (lm[1:] == lm[:-1]) & (s[1:] == s[:-1] + 1)
    if nxt.sum() < 3:
        return np.full(2, np.nan)
    a, b = uu[:-1][nxt], uu[1:][nxt]
    return np.array([np.corrcoef(a[:, j], b[:, j])[0, 1] for j in range(2)])


# ---------------------------------------------------------------- consistency

class Band(NamedTuple):
    """A statistic with its 95 % band for a consistent filter."""

    value: float
    low: float
    high: float

    @property
    def inside(self) -> bool:
        """Whether the value lies in the band."""
        return bool(self.low <= self.value <= self.high)


class ConsistencyReport(NamedTuple):
    """The result of :func:`consistency_report`."""

    nis: np.ndarray
    """NIS of every re-observation, shape (n_updates,)."""
    nis_mean: Band
    """Mean NIS against the chi-square(2n)/n band."""
    nis_gate_failures: Band
    """Fraction of NIS above the gate against its binomial band (1 - gate confidence)."""
    nees: np.ndarray
    """NEES of every final estimate against the truth, shape (n_landmarks,)."""
    nees_mean: Band
    """Mean NEES against the chi-square(2n)/n band."""
    nees_median: Band
    """Median NEES against the band of the median of n chi-square(2) values."""

    @property
    def consistent(self) -> bool:
        """Mean NIS and median NEES both inside their bands."""
        return self.nis_mean.inside and self.nees_median.inside


def _chi2():
    from scipy.stats import chi2  # here: importing scipy.stats costs every kernel ~0.6 s

    return chi2


def mean_band(n, dof=2, confidence=0.95):
    """Band of the mean of n chi-square(dof) values: chi2_{n dof}(a/2, 1 - a/2) / n."""
    chi2 = _chi2()
    a = 1.0 - confidence
    return (float(chi2.ppf(a / 2, n * dof) / n), float(chi2.ppf(1 - a / 2, n * dof) / n))


def median_band(n, dof=2, confidence=0.95):
    r"""Band of the sample median of n chi-square(dof) values (order statistic, Beta law)."""
    from scipy.stats import beta

    k = (n + 1) / 2.0
    a = 1.0 - confidence
    lo, hi = beta.ppf([a / 2, 1 - a / 2], k, n + 1 - k)
    chi2 = _chi2()
    return float(chi2.ppf(lo, dof)), float(chi2.ppf(hi, dof))


def nees_values(means, covs, truth) -> np.ndarray:
    r"""NEES of each estimate, shape (N,).

    :math:`\epsilon_i = (\boldsymbol{\mu}_i-\mathbf{m}_i)^\top\boldsymbol{\Sigma}_i^{-1}
    (\boldsymbol{\mu}_i-\mathbf{m}_i)`.
    """
    mu = as_points(means, "means")
    m = as_points(truth, "truth")
    S = as_float_array(covs, "covs", (len(mu), 2, 2)) if len(mu) else np.zeros((0, 2, 2))
    if m.shape != mu.shape:
        raise ValueError(f"truth must have the shape of means {mu.shape}, got {m.shape}")
    e = mu - m
    if len(e) == 0:
        return np.zeros(0)
    return np.einsum("ni,ni->n", e, np.linalg.solve(S, e[..., None])[..., 0])


def replay_true_association(poses, scans, ids, R, n_landmarks):
    r"""An EKF per landmark along the given association: final estimates and NIS of updates.

    Each landmark starts at its first detection with
    :math:`\mathbf{G}_z\mathbf{R}\mathbf{G}_z^\top` (:func:`lmlib.init_landmark`) and is
    updated by every later one (:func:`lmlib.ekf_update`'s arithmetic); R may be a
    noise model.

    Returns
    -------
    means : ndarray, shape (n_landmarks, 2)
        NaN for a landmark never detected.
    covs : ndarray, shape (n_landmarks, 2, 2)
    nis : ndarray, shape (n_updates,)
    """
    P, Z = check_scans(poses, scans)
    I = _check_ids(ids, Z, n_landmarks)
    noise = as_noise(R)
    means = np.full((n_landmarks, 2), np.nan)
    covs = np.full((n_landmarks, 2, 2), np.nan)
    seen = np.zeros(n_landmarks, bool)
    nis = []
    for pose, z, lab in zip(P, Z, I):
        for zz, i in zip(z, lab):
            if i < 0:
                continue
            Rz = noise.covariance(zz) if isinstance(noise, NoiseModel) else noise
            if not seen[i]:
                means[i], covs[i] = init_landmark(pose, zz, Rz)
                seen[i] = True
                continue
            mu, Sigma, y, S = _update(means[i], covs[i], pose, zz, Rz)
            nis.append(float(y @ np.linalg.solve(S, y)))
            means[i], covs[i] = mu, Sigma
    return means, covs, np.array(nis)


def consistency_report(poses, scans, landmarks, ids, R, *, means=None, covs=None,
                       truth=None, gate_confidence=0.99, confidence=0.95) -> ConsistencyReport:
    r"""NIS of re-observations and NEES of final estimates, each against its chi-square band.

    Parameters
    ----------
    poses, scans : as :func:`calibrate_noise`
    landmarks : array_like, shape (N, 2)
        True (surveyed) landmark positions.
    ids : list of array_like of int
        The true landmark of each detection (negative: clutter); the NIS are those
        of an EKF per landmark replayed along it (:func:`replay_true_association`).
    R : array_like (2, 2) or NoiseModel
        The noise the filter assumes.
    means, covs : array_like, shapes (n, 2) and (n, 2, 2), optional
        Final estimates of some mapper, with ``truth`` (shape (n, 2)) the true
        position of each; default: the replay's own final estimates against
        ``landmarks``.
    gate_confidence : float in (0, 1)
        The gate whose failure rate is tested (0.99: d^2 > 9.21).
    confidence : float in (0, 1)
        Of every band.

    Returns
    -------
    ConsistencyReport
    """
    L = as_points(landmarks, "landmarks")
    m, c, nis = replay_true_association(poses, scans, ids, R, len(L))
    if means is None:
        ok = np.isfinite(m[:, 0])
        means, covs, truth = m[ok], c[ok], L[ok]
    elif covs is None or truth is None:
        raise ValueError("means needs covs and truth (the true position of each estimate)")
    nees = nees_values(means, covs, truth)
    chi2 = _chi2()
    n = len(nis)
    if n:
        lo, hi = mean_band(n, 2, confidence)
        gate = float(chi2.ppf(gate_confidence, 2))
        p = 1.0 - gate_confidence
        from scipy.stats import binom

        b_lo, b_hi = binom.ppf([(1 - confidence) / 2, 1 - (1 - confidence) / 2], n, p) / n
        nis_mean = Band(float(nis.mean()), lo, hi)
        fails = Band(float(np.mean(nis > gate)), float(b_lo), float(b_hi))
    else:
        nis_mean = fails = Band(float("nan"), float("nan"), float("nan"))
    q = len(nees)
    if q:
        nees_mean = Band(float(nees.mean()), *mean_band(q, 2, confidence))
        nees_median = Band(float(np.median(nees)), *median_band(q, 2, confidence))
    else:
        nees_mean = nees_median = Band(float("nan"), float("nan"), float("nan"))
    return ConsistencyReport(nis, nis_mean, fails, nees, nees_mean, nees_median)


def map_nees(landmap, world) -> np.ndarray:
    """NEES of each true landmark's primary in a map (see :mod:`lmlib.metrics`), shape (n_found,)."""
    from .metrics import landmark_labels

    labels = landmark_labels(landmap, world)
    assoc = np.concatenate([np.asarray(a, np.int64) for a in landmap.associations] or [[]])
    counts = np.bincount(assoc[assoc >= 0], minlength=landmap.n_landmarks)
    primary = np.full(len(world.landmarks), -1, np.int64)
    for e in np.argsort(-counts, kind="stable"):  # the rule of lmlib.metrics: most measurements
        t = labels[e]
        if t >= 0 and primary[t] < 0:
            primary[t] = e
    found = np.flatnonzero(primary >= 0)
    return nees_values(landmap.means[primary[found]], landmap.covs[primary[found]],
                       world.landmarks[found])
