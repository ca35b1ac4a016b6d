"""Correct ex08, written differently: information-form fusion, groups of indices for the merge."""
import numpy as np
from scipy.stats import chi2


def fuse_gaussians(mu_a, Sigma_a, mu_b, Sigma_b):
    Ia, Ib = np.linalg.inv(Sigma_a), np.linalg.inv(Sigma_b)
    P = np.linalg.inv(Ia + Ib)
    return P @ (Ia @ np.asarray(mu_a) + Ib @ np.asarray(mu_b)), (P + P.T) / 2


def difference_d2(mu_a, Sigma_a, mu_b, Sigma_b):
    e = np.subtract(mu_a, mu_b)
    return float(e @ np.linalg.inv(np.add(Sigma_a, Sigma_b)) @ e)


def merge_duplicates(means, covs, counts, confidence=0.99):
    gate = chi2.ppf(confidence, 2)
    cur = [(np.asarray(m, float), np.asarray(c, float), int(n), [k])
           for k, (m, c, n) in enumerate(zip(means, covs, counts))]
    while True:
        pairs = [(difference_d2(cur[i][0], cur[i][1], cur[j][0], cur[j][1]), i, j)
                 for i in range(len(cur)) for j in range(i + 1, len(cur))]
        if not pairs or min(pairs)[0] > gate:
            break
        _, i, j = min(pairs)
        mu, P = fuse_gaussians(cur[i][0], cur[i][1], cur[j][0], cur[j][1])
        cur[i] = (mu, P, cur[i][2] + cur[j][2], cur[i][3] + cur[j][3])
        del cur[j]
    labels = np.zeros(len(means), dtype=int)
    for g, item in enumerate(cur):
        labels[item[3]] = g
    return (np.array([c[0] for c in cur]).reshape(-1, 2), np.array([c[1] for c in cur]).reshape(-1, 2, 2),
            np.array([c[2] for c in cur]), labels)


def linear_map_estimate(mu, Sigma, H, z, R):
    Si, Ri = np.linalg.inv(Sigma), np.linalg.inv(R)
    A = Si + np.asarray(H).T @ Ri @ H
    return np.linalg.solve(A, Si @ mu + np.asarray(H).T @ Ri @ z), np.linalg.inv(A)


def memory_bytes(area, resolution, density, cell_bytes=4, landmark_bytes=56):
    if min(area, resolution, density, cell_bytes, landmark_bytes) <= 0:
        raise ValueError("all sizes must be positive")
    return cell_bytes * area / resolution**2, landmark_bytes * density * area


def break_even_resolution(density, cell_bytes=4, landmark_bytes=56):
    if min(density, cell_bytes, landmark_bytes) <= 0:
        raise ValueError("all sizes must be positive")
    return (cell_bytes / (landmark_bytes * density)) ** 0.5
