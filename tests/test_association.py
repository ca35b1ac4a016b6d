import numpy as np
import pytest
from _helpers import random_pose, random_spd

from lmlib import LESSON_R, associate, ekf_update, mahalanobis2, range_bearing


def brute_force(pose, z, means, covs, R):
    """d^2 landmark by landmark, through the public EKF update and mahalanobis2."""
    d2 = []
    for mu, Sigma in zip(means, covs):
        _, _, y, S = ekf_update(mu, Sigma, pose, z, R)
        d2.append(mahalanobis2(y, S))
    return np.array(d2)


def test_matches_brute_force(rng):
    for _ in range(50):
        pose = random_pose(rng, 3.0)
        means = rng.uniform(-8, 8, (15, 2))
        covs = np.stack([random_spd(rng, scale=0.2) for _ in means])
        z = range_bearing(pose, means[3]) + np.array([0.1, 0.01])
        d2 = brute_force(pose, z, means, covs, LESSON_R)
        for gate in [1.0, 9.21, 1e6]:
            idx, best = associate(pose, z, means, covs, LESSON_R, gate)
            assert best == pytest.approx(d2.min(), rel=1e-9)
            assert idx == (int(np.argmin(d2)) if d2.min() <= gate else -1)


def test_empty_map():
    assert associate([0.0, 0.0, 0.0], [1.0, 0.0], np.zeros((0, 2)), np.zeros((0, 2, 2)),
                     LESSON_R, 9.21) == (-1, float("inf"))
    assert associate([0.0, 0.0, 0.0], [1.0, 0.0], [], [], LESSON_R, 9.21)[0] == -1


def test_gate_boundary_is_inclusive():
    pose, z = np.zeros(3), np.array([5.0, 0.0])
    means, covs = np.array([[5.3, 0.0]]), np.array([0.01 * np.eye(2)])
    idx, d2 = associate(pose, z, means, covs, LESSON_R, 9.21)
    assert associate(pose, z, means, covs, LESSON_R, d2)[0] == 0
    assert associate(pose, z, means, covs, LESSON_R, d2 * (1 - 1e-9))[0] == -1


def test_nearest_in_mahalanobis_not_euclidean():
    # Landmark 0 is closer in metres but confidently somewhere else; landmark 1 is vague.
    pose, z = np.zeros(3), np.array([5.0, 0.0])
    means = np.array([[5.4, 0.0], [6.0, 0.0]])
    covs = np.array([1e-4 * np.eye(2), 1.0 * np.eye(2)])
    idx, _ = associate(pose, z, means, covs, LESSON_R, 1e9)
    assert idx == 1


def test_ties_go_to_the_lowest_index():
    pose, z = np.zeros(3), np.array([5.0, 0.0])
    means = np.array([[5.2, 0.0], [5.2, 0.0]])
    covs = np.array([0.1 * np.eye(2)] * 2)
    assert associate(pose, z, means, covs, LESSON_R, 9.21)[0] == 0


@pytest.mark.parametrize("means, covs, gate, name", [
    ([[1.0, 2.0]], np.zeros((2, 2, 2)) + np.eye(2), 9.21, "covs"),
    ([[1.0, 2.0, 3.0]], [np.eye(2)], 9.21, "means"),
    ([[1.0, 2.0]], [[[1.0, 0.0], [0.0, -1.0]]], 9.21, "covs"),
    ([[1.0, 2.0]], [np.eye(2)], -1.0, "gate"),
    ([[1.0, 2.0]], [np.eye(2)], np.nan, "gate"),
])
def test_bad_input(means, covs, gate, name):
    with pytest.raises(ValueError, match=name):
        associate([0.0, 0.0, 0.0], [1.0, 0.0], means, covs, LESSON_R, gate)


def test_innovations_with_one_measurement_per_landmark_match_one_call_per_row(rng):
    # z of shape (N, 2): row i against landmark i, the numbers of N separate calls, bit for bit.
    from lmlib import innovations
    for _ in range(20):
        pose = random_pose(rng, 3.0)
        means = rng.uniform(-8, 8, (40, 2))
        covs = np.stack([random_spd(rng, scale=0.2) for _ in means])
        zs = range_bearing(pose, means) + rng.normal(0.0, [0.1, 0.05], (40, 2))
        zs[:, 0] = np.abs(zs[:, 0])
        y, S, d2 = innovations(pose, zs, means, covs, LESSON_R)
        for i in range(len(means)):
            yi, Si, d2i = innovations(pose, zs[i], means[i:i + 1], covs[i:i + 1], LESSON_R)
            assert np.array_equal(y[i], yi[0]) and np.array_equal(S[i], Si[0])
            assert d2[i] == d2i[0]


def test_innovations_per_landmark_measurements_are_checked():
    from lmlib import innovations
    means, covs = np.array([[5.0, 0.0], [6.0, 1.0]]), np.array([np.eye(2)] * 2)
    with pytest.raises(ValueError, match="z"):
        innovations(np.zeros(3), np.ones((3, 2)), means, covs, LESSON_R)      # 3 rows, 2 landmarks
    with pytest.raises(ValueError, match="z"):
        innovations(np.zeros(3), [[5.0, 0.0], [-1.0, 0.0]], means, covs, LESSON_R)  # a range < 0
    with pytest.raises(TypeError, match="z"):
        innovations(np.zeros(3), np.array([[True, False]] * 2), means, covs, LESSON_R)
