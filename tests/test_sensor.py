import math

import numpy as np
import pytest
from _helpers import random_pose

from lmlib import inverse_range_bearing, range_bearing


def test_known_geometry():
    # Robot at (1, 1) facing +y; a landmark 3 m straight ahead and one 2 m to its right.
    pose = [1.0, 1.0, np.pi / 2]
    np.testing.assert_allclose(range_bearing(pose, [1.0, 4.0]), [3.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(range_bearing(pose, [3.0, 1.0]), [2.0, -np.pi / 2], atol=1e-12)


def test_matches_scalar_math_formula(rng):
    for _ in range(200):
        pose = random_pose(rng)
        m = rng.uniform(-10, 10, 2)
        r = math.hypot(m[0] - pose[0], m[1] - pose[1])
        b = math.atan2(m[1] - pose[1], m[0] - pose[0]) - pose[2]
        b = (b + math.pi) % (2 * math.pi) - math.pi
        np.testing.assert_allclose(range_bearing(pose, m), [r, b], atol=1e-12)


def test_vectorised_over_landmarks_equals_one_at_a_time(rng):
    pose = random_pose(rng)
    L = rng.uniform(-10, 10, (50, 2))
    Z = range_bearing(pose, L)
    assert Z.shape == (50, 2)
    for m, z in zip(L, Z):
        np.testing.assert_array_equal(range_bearing(pose, m), z)


def test_inverse_undoes_forward(rng):
    for _ in range(200):
        pose = random_pose(rng)
        m = rng.uniform(-10, 10, 2)
        np.testing.assert_allclose(inverse_range_bearing(pose, range_bearing(pose, m)), m,
                                   atol=1e-10)


def test_forward_undoes_inverse_with_wrapped_bearing(rng):
    pose = random_pose(rng)
    for phi in [-np.pi, -3.0, -0.5, 0.0, 1.0, 3.1]:
        z = np.array([4.0, phi])
        np.testing.assert_allclose(range_bearing(pose, inverse_range_bearing(pose, z)), z,
                                   atol=1e-10)


def test_landmark_at_sensor_is_rejected():
    with pytest.raises(ValueError, match="landmark"):
        range_bearing([2.0, 3.0, 0.5], [2.0, 3.0])
    with pytest.raises(ValueError, match="landmark"):
        range_bearing([2.0, 3.0, 0.5], [[1.0, 1.0], [2.0, 3.0]])


@pytest.mark.parametrize("pose, landmark, name", [
    ([0.0, 0.0], [1.0, 1.0], "pose"),
    ([0.0, 0.0, np.nan], [1.0, 1.0], "pose"),
    ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], "landmark"),
    ([0.0, 0.0, 0.0], [[1.0, np.inf]], "landmark"),
    ([0.0, 0.0, 0.0], "here", "landmark"),
])
def test_bad_input_names_the_argument(pose, landmark, name):
    with pytest.raises(ValueError, match=name):
        range_bearing(pose, landmark)


@pytest.mark.parametrize("z", [[0.0, 0.1], [-1.0, 0.1], [1.0], [1.0, np.nan]])
def test_inverse_rejects_bad_measurement(z):
    with pytest.raises(ValueError, match=r"\bz\b"):
        inverse_range_bearing([0.0, 0.0, 0.0], z)
