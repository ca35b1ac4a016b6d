import numpy as np
import pytest

from lmlib import (
    LESSON_FOV,
    LESSON_LANDMARKS,
    LESSON_MAX_RANGE,
    LESSON_R,
    make_world,
    range_bearing,
    simulate_lesson_world,
)


def test_lesson_world_shape_and_visibility():
    w = simulate_lesson_world(4)
    assert w.poses.shape == (140, 3)
    assert w.n_measurements == 106
    np.testing.assert_array_equal(w.landmarks, LESSON_LANDMARKS)
    # landmark (2, 9) is never within range and field of view on the lesson's arc
    assert w.observable().tolist() == [0, 1, 2, 4]


def test_lesson_arc_is_the_unicycle_integration():
    w = simulate_lesson_world(4)
    # first pose: one step of 0.15 m along heading 0, then a turn of 0.02 rad
    np.testing.assert_allclose(w.poses[0], [0.15, 0.0, 0.02])
    steps = np.diff(w.poses[:, :2], axis=0)
    np.testing.assert_allclose(np.hypot(steps[:, 0], steps[:, 1]), 0.15, rtol=1e-12)


def test_lesson_world_noise_is_the_lessons_R():
    # Residuals of all measurements against the truth have roughly the lesson's spread.
    w = simulate_lesson_world(4)
    res = np.vstack([z - range_bearing(p, w.landmarks[i]) for p, z, i in
                     zip(w.poses, w.measurements, w.ids) if len(i)])
    assert res.std(axis=0)[0] == pytest.approx(0.15, rel=0.25)
    assert res.std(axis=0)[1] == pytest.approx(np.deg2rad(2.0), rel=0.25)


def test_seeded_worlds_are_reproducible_and_differ_by_seed():
    a, b, c = (make_world(100, 0.02, "random_walk", seed=s) for s in (1, 1, 2))
    np.testing.assert_array_equal(a.landmarks, b.landmarks)
    assert all(np.array_equal(x, y) for x, y in zip(a.measurements, b.measurements))
    assert not np.array_equal(a.landmarks, c.landmarks)


@pytest.mark.parametrize("path", ["arc", "lawnmower", "random_walk"])
def test_measurements_are_within_the_sensor_footprint(path):
    w = make_world(300, 0.05, path, seed=3)
    side = np.sqrt(300 / 0.05)
    assert w.landmarks.min() >= 0 and w.landmarks.max() <= side
    for pose, z, ids in zip(w.poses, w.measurements, w.ids):
        true = range_bearing(pose, w.landmarks[ids]) if len(ids) else np.zeros((0, 2))
        assert np.all(true[:, 0] <= LESSON_MAX_RANGE)
        assert np.all(np.abs(true[:, 1]) <= LESSON_FOV / 2)
        err = z - true
        err[:, 1] = (err[:, 1] + np.pi) % (2 * np.pi) - np.pi
        assert np.all(np.abs(err) <= 6 * np.sqrt(np.diag(LESSON_R)))


def test_lawnmower_sees_almost_every_landmark():
    w = make_world(500, 0.05, "lawnmower", seed=0)
    assert len(w.observable()) >= 0.98 * 500


def test_missed_detections_and_clutter_rates():
    full = make_world(400, 0.05, "lawnmower", seed=5)
    thin = make_world(400, 0.05, "lawnmower", seed=5, detection_prob=0.7, clutter_rate=2.0)
    real = sum(int(np.sum(i >= 0)) for i in thin.ids)
    fake = sum(int(np.sum(i < 0)) for i in thin.ids)
    assert real / full.n_measurements == pytest.approx(0.7, abs=0.02)
    assert fake / len(thin.poses) == pytest.approx(2.0, rel=0.1)


@pytest.mark.parametrize("kwargs, name", [
    (dict(n_landmarks=0), "n_landmarks"),
    (dict(density=-1.0), "density"),
    (dict(path="spiral"), "path"),
    (dict(detection_prob=0.0), "detection_prob"),
    (dict(clutter_rate=-1.0), "clutter_rate"),
    (dict(R=np.eye(3)), "R"),
])
def test_bad_input(kwargs, name):
    with pytest.raises(ValueError, match=name):
        make_world(**kwargs)
