# Reference solutions of ex01-ex10 adapted BY HAND to a term's conventions: a fixture of
# tests/test_grading_variants.py, which appends the solution's fit_circle (ex09's: it is
# scale-free, so the lesson's code already works in the term's length unit; renamed
# _lesson_fit_circle and wrapped below for the diameter) and the term's
# constants (they are read when a function runs, so the values below are only placeholders,
# the lesson's; defaults that depend on them are None, filled in at the call):
#   A, B   the mount (forward, left), metres
#   KR     range units per metre (100 for cm); also ex08's and ex10's length unit
#   SB     bearing units per radian counter-clockwise (-180/pi: degrees clockwise)
#   HALF   half a turn in the angle unit (180 or pi)
#   PCT    confidence units per fraction (100 for percent)
#   CB, LB ex08's default bytes per grid cell and per landmark
#   INFO   True: uncertainties are information matrices (ex04's mahalanobis2, ex08, ex10's nees)
#   DIAM   True: ex09's fit_circle returns the diameter (and the covariance of cx, cy, 2a)
#   VAR    True: ex10's robust_sigma and calibrate return variances
#   PER    True: ex08's Problem 5 resolution is in cells per unit of length
# Written from the statement's formulas, not from lmgrade.variants (an independent route).
from typing import NamedTuple

import numpy as np
import sympy as sp
from scipy import stats

A, B, KR, SB, HALF, PCT, CB, LB = 0.0, 0.0, 1.0, 1.0, np.pi, 1.0, 4, 56
INFO = DIAM = VAR = PER = False
NEAR = 1e-9       # "at the sensor": closer than this, in metres (the statement's rule)


def wrap_angle(a):
    a = np.asarray(a, dtype=float)
    w = a - 2.0 * HALF * np.floor((a + HALF) / (2.0 * HALF))
    return float(w) if w.ndim == 0 else w


def _sensor(pose):
    x, y, th = (float(v) for v in pose)
    return (x + np.cos(th) * A - np.sin(th) * B, y + np.sin(th) * A + np.cos(th) * B, th)


def range_bearing(pose, landmark):
    m = np.asarray(landmark, dtype=float)
    xs, ys, th = _sensor(pose)
    dx, dy = m[..., 0] - xs, m[..., 1] - ys
    r = np.hypot(dx, dy)
    if np.any(r < NEAR):
        raise ValueError("landmark at the sensor")
    return np.stack([KR * r, wrap_angle(SB * (np.arctan2(dy, dx) - th))], axis=-1)


def inverse_range_bearing(pose, z):
    r, phi = float(z[0]) / KR, float(z[1]) / SB
    if not r > 0:
        raise ValueError("z: the range must be > 0")
    xs, ys, th = _sensor(pose)
    return np.array([xs + r * np.cos(th + phi), ys + r * np.sin(th + phi)])


def landmark_jacobian(pose, landmark):
    xs, ys, _ = _sensor(pose)
    dx, dy = float(landmark[0]) - xs, float(landmark[1]) - ys
    q = dx * dx + dy * dy
    if q < NEAR**2:
        raise ValueError("landmark at the sensor")
    r = np.sqrt(q)
    return np.array([[KR * dx / r, KR * dy / r], [-SB * dy / q, SB * dx / q]])


def inverse_jacobians(pose, z):
    r, phi = float(z[0]) / KR, float(z[1]) / SB
    if not r > 0:
        raise ValueError("z: the range must be > 0")
    th = float(pose[2])
    psi = th + phi
    # d sensor / d theta, plus the ray's turn with the robot
    G_x = np.array([[1.0, 0.0, -np.sin(th) * A - np.cos(th) * B - r * np.sin(psi)],
                    [0.0, 1.0, np.cos(th) * A - np.sin(th) * B + r * np.cos(psi)]])
    G_z = np.array([[np.cos(psi) / KR, -r * np.sin(psi) / SB],
                    [np.sin(psi) / KR, r * np.cos(psi) / SB]])
    return G_x, G_z


def derive_landmark_jacobian():
    x, y, theta, m_x, m_y = sp.symbols("x y theta m_x m_y", real=True)
    xs = x + sp.cos(theta) * A - sp.sin(theta) * B
    ys = y + sp.sin(theta) * A + sp.cos(theta) * B
    h = sp.Matrix([KR * sp.sqrt((m_x - xs) ** 2 + (m_y - ys) ** 2),
                   SB * (sp.atan2(m_y - ys, m_x - xs) - theta)])
    return h.jacobian([m_x, m_y])


def ekf_update(mu, Sigma, pose, z, R):
    mu, Sigma = np.asarray(mu, dtype=float), np.asarray(Sigma, dtype=float)
    z, R = np.asarray(z, dtype=float), np.asarray(R, dtype=float)
    H = landmark_jacobian(pose, mu)
    y = z - range_bearing(pose, mu)
    y[1] = wrap_angle(y[1])
    S = H @ Sigma @ H.T + R
    K = Sigma @ H.T @ np.linalg.inv(S)
    IKH = np.eye(2) - K @ H
    P = IKH @ Sigma @ IKH.T + K @ R @ K.T
    return mu + K @ y, 0.5 * (P + P.T), y, S


def _covariance(C, name, n):
    C = np.asarray(C, dtype=float)
    if C.shape != (n, n) or not np.allclose(C, C.T, rtol=0, atol=1e-15 * np.abs(C).max()) \
            or np.linalg.eigvalsh(0.5 * (C + C.T)).min() < 0:
        raise ValueError(f"{name} must be a symmetric positive semi-definite {n}x{n} matrix")
    return C


def init_landmark(pose, z, R, pose_cov=None):
    R = _covariance(R, "R", 2)
    G_x, G_z = inverse_jacobians(pose, z)
    Sigma = G_z @ R @ G_z.T
    if pose_cov is not None:
        Sigma = Sigma + G_x @ _covariance(pose_cov, "pose_cov", 3) @ G_x.T
    return inverse_range_bearing(pose, z), 0.5 * (Sigma + Sigma.T)


def _d2(y, S):
    """y^T S^-1 y through the Cholesky factor of the covariance S."""
    y, S = np.asarray(y, dtype=float), np.asarray(S, dtype=float)
    try:
        L = np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        raise ValueError("S must be symmetric positive-definite") from None
    if y.ndim == 1:
        u = np.linalg.solve(L, y)
        return float(u @ u)
    L = np.broadcast_to(L, (len(y),) + L.shape[-2:])
    u = np.linalg.solve(L, y[..., None])[..., 0]
    return np.sum(u * u, axis=1)


def _d2_information(y, W):
    """y^T W y with W = L L^T: |L^T y|^2 (Cholesky refuses a W that is not positive-definite)."""
    y, W = np.asarray(y, dtype=float), np.asarray(W, dtype=float)
    if not np.allclose(W, np.swapaxes(W, -1, -2), rtol=1e-12, atol=0):
        raise ValueError("W must be symmetric positive-definite")
    try:
        L = np.linalg.cholesky(W)
    except np.linalg.LinAlgError:
        raise ValueError("W must be symmetric positive-definite") from None
    u = np.einsum("...ji,...j->...i", L, y)
    d2 = np.sum(u * u, axis=-1)
    return float(d2) if y.ndim == 1 else d2


def mahalanobis2(y, S):
    return _d2_information(y, S) if INFO else _d2(y, S)


def chi2_gate(confidence, dof=2):
    p = float(confidence) / PCT
    if not 0.0 < p < 1.0:
        raise ValueError(f"confidence must lie strictly between 0 and {PCT:g}")
    return float(stats.chi2.ppf(p, dof))


def gate_acceptance_rate(S, confidence, n_samples, seed):
    S = np.asarray(S, dtype=float)
    if int(n_samples) != n_samples or n_samples < 1:
        raise ValueError("n_samples must be an integer >= 1")
    gate = chi2_gate(confidence, S.shape[0])
    L = np.linalg.cholesky(S)
    y = np.random.default_rng(seed).standard_normal((int(n_samples), S.shape[0])) @ L.T
    return float(np.mean(_d2(y, S) <= gate))


def associate(pose, z, means, covs, R, gate):
    z, R = np.asarray(z, dtype=float), np.asarray(R, dtype=float)
    means = np.asarray(means, dtype=float).reshape(-1, 2)
    covs = np.asarray(covs, dtype=float).reshape(-1, 2, 2)
    if len(covs) != len(means):
        raise ValueError("covs must hold one 2x2 matrix per mean")
    if len(means) == 0:
        return -1, float("inf")
    d2 = []
    for m, C in zip(means, covs):
        H = landmark_jacobian(pose, m)
        y = z - range_bearing(pose, m)
        y[1] = wrap_angle(y[1])
        d2.append(_d2(y, H @ C @ H.T + R))
    best = int(np.argmin(d2))
    return (best if d2[best] <= gate else -1), float(d2[best])


def map_landmarks(poses, measurements, R, gate=9.21, sigma0=1.5):
    from lmlib import LandmarkMap

    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    R = np.asarray(R, dtype=float)
    means, covs, counts, associations = [], [], [], []
    for pose, scan in zip(poses, measurements):
        scan = np.asarray(scan, dtype=float).reshape(-1, 2)
        chosen = np.empty(len(scan), dtype=np.int64)
        for j, z in enumerate(scan):
            i, _ = associate(pose, z, np.reshape(means, (-1, 2)), np.reshape(covs, (-1, 2, 2)),
                             R, gate)
            if i >= 0:
                means[i], covs[i], _, _ = ekf_update(means[i], covs[i], pose, z, R)
                counts[i] += 1
            else:
                i = len(means)
                means.append(inverse_range_bearing(pose, z))
                covs.append(sigma0**2 * np.eye(2))
                counts.append(1)
            chosen[j] = i
        associations.append(chosen)
    return LandmarkMap(np.reshape(means, (-1, 2)), np.reshape(covs, (-1, 2, 2)),
                       np.array(counts, dtype=np.int64), associations)


def segment_scan(bearings, ranges, jump=0.2, min_points=3, max_gap=2):
    phi = np.asarray(bearings, dtype=float) / SB          # radians counter-clockwise
    r = np.asarray(ranges, dtype=float) / KR              # metres: jump is in metres
    if phi.ndim != 1 or r.shape != phi.shape:
        raise ValueError("bearings and ranges must be 1-D of one length")
    if not jump > 0:
        raise ValueError(f"jump must be > 0, got {jump}")
    pts = np.column_stack([r * np.cos(phi), r * np.sin(phi)])
    segments, current = [], []
    for i in np.flatnonzero(~np.isnan(r)):
        if current:
            gap = i - current[-1] - 1
            if gap > max_gap or np.linalg.norm(pts[i] - pts[current[-1]]) > jump:
                if len(current) >= min_points:
                    segments.append(np.array(current, dtype=int))
                current = []
        current.append(int(i))
    if len(current) >= min_points:
        segments.append(np.array(current, dtype=int))
    return segments


# --- ex08: lengths in the term's unit (means k, covariances k^2), the merge's confidence ---

def fuse_gaussians(mu_a, Sigma_a, mu_b, Sigma_b):
    mu_a, mu_b = np.asarray(mu_a, dtype=float), np.asarray(mu_b, dtype=float)
    Sa, Sb = np.asarray(Sigma_a, dtype=float), np.asarray(Sigma_b, dtype=float)
    if INFO:                        # information form: W = W_a + W_b, W mu = W_a mu_a + W_b mu_b
        W = Sa + Sb
        return np.linalg.solve(W, Sa @ mu_a + Sb @ mu_b), 0.5 * (W + W.T)
    K = Sa @ np.linalg.inv(Sa + Sb)                    # the gain form
    P = (np.eye(len(mu_a)) - K) @ Sa
    return mu_a + K @ (mu_b - mu_a), 0.5 * (P + P.T)


def difference_d2(mu_a, Sigma_a, mu_b, Sigma_b):
    e = np.asarray(mu_a, dtype=float) - np.asarray(mu_b, dtype=float)
    Sa, Sb = np.asarray(Sigma_a, dtype=float), np.asarray(Sigma_b, dtype=float)
    if INFO:                        # the difference's covariance is W_a^-1 + W_b^-1
        Sa, Sb = np.linalg.inv(Sa), np.linalg.inv(Sb)
    return float(e @ np.linalg.solve(Sa + Sb, e))


def merge_duplicates(means, covs, counts, confidence=None):
    gate = chi2_gate(0.99 * PCT if confidence is None else confidence, 2)
    means = [np.asarray(m, dtype=float) for m in np.reshape(means, (-1, 2))]
    covs = [np.asarray(c, dtype=float) for c in np.reshape(covs, (-1, 2, 2))]
    counts = [int(n) for n in np.reshape(counts, -1)]
    labels = np.arange(len(means))
    while len(means) > 1:
        d2, i, j = min((difference_d2(means[i], covs[i], means[j], covs[j]), i, j)
                       for i in range(len(means)) for j in range(i + 1, len(means)))
        if d2 > gate:
            break
        means[i], covs[i] = fuse_gaussians(means[i], covs[i], means[j], covs[j])
        counts[i] += counts.pop(j)
        del means[j], covs[j]
        labels[labels == j] = i
        labels[labels > j] -= 1
    return (np.reshape(means, (-1, 2)), np.reshape(covs, (-1, 2, 2)),
            np.array(counts, dtype=np.int64), labels)


def linear_map_estimate(mu, Sigma, H, z, R):
    mu, Sigma, H = (np.asarray(v, dtype=float) for v in (mu, Sigma, H))
    z, R = np.asarray(z, dtype=float), np.asarray(R, dtype=float)
    if INFO:                        # Sigma and R are information matrices: no inverse needed
        Lam = Sigma + H.T @ R @ H
        return np.linalg.solve(Lam, Sigma @ mu + H.T @ R @ z), 0.5 * (Lam + Lam.T)
    # the minimiser of J: (Sigma^-1 + H^T R^-1 H) m = Sigma^-1 mu + H^T R^-1 z
    Lam = np.linalg.inv(Sigma) + H.T @ np.linalg.solve(R, H)
    P = np.linalg.inv(Lam)
    m = P @ (np.linalg.solve(Sigma, mu) + H.T @ np.linalg.solve(R, z))
    return m, 0.5 * (P + P.T)


def _positive(value, name):
    value = float(value)
    if not value > 0:
        raise ValueError(f"{name} must be > 0, got {value}")
    return value


def memory_bytes(area, resolution, density, cell_bytes=None, landmark_bytes=None):
    cb = _positive(CB if cell_bytes is None else cell_bytes, "cell_bytes")
    lb = _positive(LB if landmark_bytes is None else landmark_bytes, "landmark_bytes")
    a = _positive(area, "area")
    q = _positive(resolution, "resolution")
    cells = a * q**2 if PER else a / q**2          # PER: q cells per unit of length
    return cb * cells, lb * _positive(density, "density") * a


def break_even_resolution(density, cell_bytes=None, landmark_bytes=None):
    cb = _positive(CB if cell_bytes is None else cell_bytes, "cell_bytes")
    lb = _positive(LB if landmark_bytes is None else landmark_bytes, "landmark_bytes")
    side = np.sqrt(cb / (lb * _positive(density, "density")))
    return float(1.0 / side if PER else side)


# --- ex10: detections and residuals in the term's units, the band's confidence ---------

def residuals(poses, scans, landmarks, ids):
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    landmarks = np.asarray(landmarks, dtype=float).reshape(-1, 2)
    if not len(poses) == len(scans) == len(ids):
        raise ValueError("poses, scans and ids must have one entry per scan")
    e, r = [], []
    for pose, z, lab in zip(poses, scans, ids):
        z = np.asarray(z, dtype=float).reshape(-1, 2)
        lab = np.asarray(lab, dtype=int).reshape(-1)
        if len(lab) != len(z) or np.any(lab >= len(landmarks)):
            raise ValueError("ids must hold one label below the number of landmarks per "
                             "detection")
        xs, ys, th = _sensor(pose)
        for zk, i in zip(z, lab):
            if i < 0:
                continue                                   # clutter: no landmark
            dx, dy = landmarks[i, 0] - xs, landmarks[i, 1] - ys
            e.append([zk[0] - KR * np.hypot(dx, dy),
                      wrap_angle(zk[1] - SB * (np.arctan2(dy, dx) - th))])
            r.append(zk[0])
    return np.reshape(e, (-1, 2)), np.array(r, dtype=float)


def robust_sigma(e):
    e = np.asarray(e, dtype=float)
    if e.ndim != 2 or len(e) == 0:
        raise ValueError("e must be a non-empty (n, k) array")
    sigma = 1.4826 * np.median(np.abs(e - np.median(e, axis=0)), axis=0)
    return sigma**2 if VAR else sigma


class NoiseCalibration(NamedTuple):
    bias: np.ndarray
    sigma: np.ndarray
    bin_ranges: np.ndarray
    bin_sigma: np.ndarray
    bin_counts: np.ndarray


def calibrate(e, r, bin_edges, min_per_bin=20):
    e, r = np.asarray(e, dtype=float).reshape(-1, 2), np.asarray(r, dtype=float).reshape(-1)
    edges = np.asarray(bin_edges, dtype=float).reshape(-1)
    if len(edges) < 2 or not np.all(edges[1:] > edges[:-1]) or len(e) != len(r):
        raise ValueError("bin_edges must be two or more increasing ranges, e and r one length")
    kept = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        inside = (r >= lo) & (r < hi)
        if inside.sum() >= min_per_bin:
            kept.append((np.median(r[inside]), robust_sigma(e[inside]), int(inside.sum())))
    return NoiseCalibration(np.median(e, axis=0), robust_sigma(e),
                            np.array([k[0] for k in kept]),
                            np.reshape([k[1] for k in kept], (-1, 2)),
                            np.array([k[2] for k in kept], dtype=int))


def nees(means, covs, truth):
    err = np.asarray(means, dtype=float) - np.asarray(truth, dtype=float)
    return np.array([d @ C @ d if INFO else d @ np.linalg.solve(C, d)
                     for d, C in zip(err, np.asarray(covs, dtype=float))])


def fit_circle(points, sigma_r=None, origin=(0.0, 0.0)):
    """The lesson's fit (appended below as _lesson_fit_circle), its size as the term asks."""
    c, a, cov = _lesson_fit_circle(points, sigma_r, origin)  # noqa: F821 - appended below
    if not DIAM:
        return c, a, cov
    J = np.diag([1.0, 1.0, 2.0])                  # (cx, cy, 2a) from (cx, cy, a)
    return c, 2.0 * a, J @ np.asarray(cov) @ J


def mean_band(n, dof=2, confidence=None):
    c = (0.95 * PCT if confidence is None else confidence) / PCT
    if n < 1 or dof < 1:
        raise ValueError("n and dof must be >= 1")
    if not 0.0 < c < 1.0:
        raise ValueError(f"confidence must lie strictly between 0 and {PCT:g}")
    # n times the mean of n chi-square(dof) values is chi-square(n dof)
    low, high = stats.chi2.ppf([(1.0 - c) / 2.0, (1.0 + c) / 2.0], n * dof) / n
    return float(low), float(high)


class Band(NamedTuple):
    value: float
    low: float
    high: float
    inside: bool


def consistency_test(values, dof=2, confidence=None):
    values = np.asarray(values, dtype=float).reshape(-1)
    if len(values) == 0:
        raise ValueError("values must hold at least one value")
    low, high = mean_band(len(values), dof, confidence)
    value = float(values.mean())
    return Band(value, low, high, bool(low <= value <= high))
