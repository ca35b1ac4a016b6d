"""ex01's grader-side references agree with lmlib, and small edge cases of its tests."""

from __future__ import annotations

import numpy as np

import lmlib
from lmgrade.exercises.ex01_measurement_model import (
    circle_distance,
    reference_inverse,
    reference_range_bearing,
)


def test_references_agree_with_lmlib(rng):
    for _ in range(50):
        pose = np.array([*rng.uniform(-10, 10, 2), rng.uniform(-4, 4)])
        landmarks = rng.uniform(-12, 12, (5, 2))
        want = lmlib.range_bearing(pose, landmarks)
        got = reference_range_bearing(pose, landmarks)
        np.testing.assert_allclose(got[:, 0], want[:, 0], atol=1e-12)
        assert np.all(circle_distance(got[:, 1], want[:, 1]) < 1e-12)
        z = np.array([rng.uniform(0.1, 10), rng.uniform(-7, 7)])
        np.testing.assert_allclose(reference_inverse(pose, z),
                                   lmlib.inverse_range_bearing(pose, z), atol=1e-12)


def test_circle_distance():
    assert circle_distance(np.pi, -np.pi) < 1e-15
    np.testing.assert_allclose(circle_distance(0.1, 2 * np.pi - 0.1), 0.2, atol=1e-12)
    np.testing.assert_allclose(circle_distance(0.0, np.pi), np.pi)


def test_the_course_wraps_into_the_half_open_interval():
    """lmlib and the tests' reference wrap agree that pi and -pi both wrap to -pi: [-pi, pi)."""
    from lmgrade.exercises._checks import wrap

    a = np.array([np.pi, -np.pi])
    np.testing.assert_array_equal(lmlib.wrap_angle(a), [-np.pi, -np.pi])
    np.testing.assert_array_equal(wrap(a), [-np.pi, -np.pi])
    assert np.arctan2(np.sin(np.pi), np.cos(np.pi)) == np.pi       # what the convention test catches
