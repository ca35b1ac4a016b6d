"""The lesson's mapper: the lesson lab's printed map, and the two search methods agreeing."""

import numpy as np
import pytest
from _helpers import exact_ekf_update

from lmlib import LESSON_R, make_world, map_landmarks, simulate_lesson_world

# Printed by the lesson's own Python lab (re-indented, run unchanged with seed 4): the map's
# means and observation counts.  These are the lab's numbers, not lmlib's.
LAB_MEANS = np.array([
    [4.96797962886928, 3.971471088039348],
    [12.044082917797647, 1.0693130226382241],
    [10.002342126661949, 8.011311311224075],
    [11.690470094103855, 0.49354610703294277],
    [10.187701533842727, 8.043194881224737],
    [15.108349816802757, 6.118252210740226],
    [14.514004868302532, 6.356145561643597],
])
LAB_COUNTS = [43, 16, 36, 1, 6, 3, 1]


@pytest.fixture(scope="module")
def lesson():
    world = simulate_lesson_world(seed=4)
    return world, map_landmarks(world.poses, world.measurements, world.R)


def test_reproduces_the_lesson_labs_map(lesson):
    _, m = lesson
    assert m.counts.tolist() == LAB_COUNTS
    np.testing.assert_allclose(m.means, LAB_MEANS, atol=1e-9)


def test_lesson_map_structure(lesson):
    world, m = lesson
    assert m.means.shape == (7, 2) and m.covs.shape == (7, 2, 2)
    assert len(m.associations) == len(world.poses)
    assert [len(a) for a in m.associations] == [len(z) for z in world.measurements]
    assert sum(m.counts) == world.n_measurements == 106
    # every landmark's count is the number of measurements associated with it
    flat = np.concatenate(m.associations)
    np.testing.assert_array_equal(np.bincount(flat, minlength=7), m.counts)
    # no measurement went to a landmark built from another true landmark
    true_of = {}
    for a, ids in zip(m.associations, world.ids):
        for j, i in zip(a, ids):
            true_of.setdefault(int(j), set()).add(int(i))
    assert all(len(s) == 1 for s in true_of.values())
    # the 3 extra landmarks are duplicates of true landmarks 1, 2 and 4
    assert sorted(next(iter(s)) for s in true_of.values()) == [0, 1, 1, 2, 2, 4, 4]


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("path", ["arc", "lawnmower", "random_walk"])
def test_scan_and_loop_give_the_same_map(seed, path):
    w = make_world(60, density=0.03, path=path, seed=seed, clutter_rate=0.3, detection_prob=0.9)
    a = map_landmarks(w.poses, w.measurements, w.R, method="scan")
    b = map_landmarks(w.poses, w.measurements, w.R, method="loop")
    assert a.counts.tolist() == b.counts.tolist()
    for x, y in zip(a.associations, b.associations):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_allclose(a.means, b.means, atol=1e-12)
    np.testing.assert_allclose(a.covs, b.covs, atol=1e-14)


def test_covariances_are_symmetric_positive_definite(lesson):
    _, m = lesson
    np.testing.assert_array_equal(m.covs, np.swapaxes(m.covs, 1, 2))
    assert np.linalg.eigvalsh(m.covs).min() > 0


def test_empty_run():
    m = map_landmarks(np.zeros((3, 3)), [np.zeros((0, 2))] * 3, LESSON_R)
    assert m.n_landmarks == 0 and m.means.shape == (0, 2) and len(m.associations) == 3


def test_result_is_independent_of_later_runs(lesson):
    world, m = lesson
    before = m.means.copy()
    map_landmarks(world.poses, world.measurements, world.R, gate=1.0)
    np.testing.assert_array_equal(m.means, before)


@pytest.mark.parametrize("change, name", [
    (dict(poses=np.zeros((140, 2))), "poses"),
    (dict(measurements=[np.zeros((0, 2))] * 3), "measurements"),
    (dict(measurements="scans"), "measurements"),  # TypeError: not a list
    (dict(R=np.eye(3)), "R"),
    (dict(R=[[1.0, 0.0], [0.0, 0.0]]), "R"),
    (dict(gate=0.0), "gate"),
    (dict(sigma0=-1.0), "sigma0"),
    (dict(method="kdtree"), "method"),
])
def test_bad_input(lesson, change, name):
    world, _ = lesson
    args = dict(poses=world.poses, measurements=world.measurements, R=world.R)
    args.update(change)
    with pytest.raises((ValueError, TypeError), match=name):
        map_landmarks(**args)


def test_bad_measurement_row_is_named(lesson):
    world, _ = lesson
    scans = list(world.measurements)
    scans[5] = np.array([[np.nan, 0.0]])
    with pytest.raises(ValueError, match=r"measurements\[5\]"):
        map_landmarks(world.poses, scans, world.R)
    scans[5] = np.array([[-2.0, 0.0]])
    with pytest.raises(ValueError, match=r"measurements\[5\]"):
        map_landmarks(world.poses, scans, world.R)


@pytest.mark.parametrize("method", ["indexed", "scan", "loop"])
def test_landmark_mean_on_a_later_pose_is_skipped_by_every_method(method):
    # Scan 0 starts a landmark exactly where the robot stands at scan 1; at scan 1 that
    # landmark cannot be observed (r = 0), so its d^2 is inf and it is never chosen.
    poses = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    scans = [np.array([[2.0, 0.0]]), np.array([[3.0, 0.0]])]
    m = map_landmarks(poses, scans, LESSON_R, method=method)
    assert m.counts.tolist() == [1, 1]
    assert [a.tolist() for a in m.associations] == [[0], [1]]


@pytest.mark.parametrize("scan", [[[1.0, 0.0], [2.0]], "far", [[1.0, 0.0, 0.0]], {"r": 1.0}])
def test_malformed_scan_is_named(scan):
    poses = np.zeros((2, 3))
    with pytest.raises(ValueError, match=r"measurements\[1\]"):
        map_landmarks(poses, [np.zeros((0, 2)), scan], LESSON_R)


@pytest.mark.parametrize("scale", [1.0, 1e10, 1e20, 1e30])
@pytest.mark.parametrize("method", ["compiled", "scan", "indexed"])
def test_the_mappers_update_is_accurate_for_wide_priors(method, scale):
    # A landmark started with covariance sigma0^2 I = scale I, then updated once: the
    # mappers' update on floats (and the compiled copy) against exact arithmetic.  The
    # difference I - K H lost every digit at 1e30 I (170 %, 1.6e-10 at 1e20 I).
    pose0 = np.array([1.0, -2.0, 0.3])
    z0 = np.array([5.0, 0.4])
    mu0 = pose0[:2] + 5.0 * np.array([np.cos(0.7), np.sin(0.7)])
    pose1 = np.array([2.5, -1.0, -0.2])
    d = mu0 - pose1[:2]
    z1 = np.array([np.hypot(*d) + 0.1, np.arctan2(d[1], d[0]) - pose1[2] + 0.01])
    m = map_landmarks(np.array([pose0, pose1]), [z0[None], z1[None]], LESSON_R,
                      sigma0=np.sqrt(scale), method=method)
    assert m.counts.tolist() == [2]
    start = map_landmarks(pose0[None], [z0[None]], LESSON_R, sigma0=np.sqrt(scale), method=method)
    mu, Sigma = exact_ekf_update(start.means[0], scale * np.eye(2), pose1, z1, LESSON_R)
    np.testing.assert_allclose(m.means[0], mu, rtol=1e-12)
    np.testing.assert_allclose(m.covs[0], Sigma, rtol=1e-12, atol=1e-12 * np.abs(Sigma).max())


@pytest.mark.parametrize("method", ["compiled", "indexed", "scan", "loop"])
@pytest.mark.parametrize("distance", [1e-155, 1e-120, 1e-90, 1e-30])
def test_a_landmark_next_to_the_sensor_gives_a_finite_map_and_no_warning(method, distance):
    # scan 0 starts a landmark `distance` metres from the robot; scans 1 and 2 are taken
    # from the same place.  No warning (warnings are errors here), a finite map; below
    # MIN_RANGE the landmark is unobservable and never chosen, as one exactly on the sensor.
    import warnings

    from lmlib.mapper import MIN_RANGE

    poses = np.zeros((3, 3))
    scans = [np.array([[distance, 0.0]]), np.array([[3.0, 0.0]]), np.array([[distance, 2.0]])]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = map_landmarks(poses, scans, LESSON_R, method=method)
    assert np.isfinite(m.means).all() and np.isfinite(m.covs).all()
    if distance < MIN_RANGE:
        assert [a.tolist() for a in m.associations] == [[0], [1], [2]]


@pytest.mark.parametrize("odd", [np.array([[True, False]]), np.array([[3, 2]]),
                                 np.array([[3.0, 2.0]], dtype=np.float32)])
def test_the_fast_input_check_keeps_the_per_scan_rules(odd):
    # the all-at-once check must not let a scan of booleans through (np.concatenate
    # would turn them into floats); integer and float32 scans are numbers and map
    poses = np.zeros((2, 3))
    scans = [np.array([[5.0, 0.1]]), odd]
    if odd.dtype == bool:
        with pytest.raises(TypeError, match=r"measurements\[1\]"):
            map_landmarks(poses, scans, LESSON_R)
    else:
        m = map_landmarks(poses, scans, LESSON_R)
        assert m.n_landmarks == 2 and all(a.dtype == np.int64 for a in m.associations)
