# Reference solutions of ex01-ex07 and ex09 adapted BY HAND to a term's conventions: a fixture of
# tests/test_grading_variants.py, which appends the solution's fit_circle (ex09's, which has
# no term convention) and the term's constants (they are read when a
# function runs, so the values below are only placeholders, the lesson's):
#   A, B   the mount (forward, left), metres
#   KR     range units per metre (100 for cm)
#   SB     bearing units per radian counter-clockwise (-180/pi: degrees clockwise)
#   HALF   half a turn in the angle unit (180 or pi)
#   PCT    confidence units per fraction (100 for percent)
# Written from the statement's formulas, not from lmgrade.variants (an independent route).
import numpy as np
import sympy as sp
from scipy import stats

A, B, KR, SB, HALF, PCT = 0.0, 0.0, 1.0, 1.0, np.pi, 1.0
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


def mahalanobis2(y, S):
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
    return float(np.mean(mahalanobis2(y, S) <= gate))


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
        d2.append(mahalanobis2(y, H @ C @ H.T + R))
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
