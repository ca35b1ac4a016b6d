"""The indexed mapper (numpy, readable) gives the map and associations of the scan and the loop.

* On many seeded random worlds (dense and sparse, three path shapes, clutter,
  missed detections, a full-circle sensor whose bearings wrap, a correlated R):
  bit-for-bit equal to ``method="scan"``; equal associations and counts, and
  means to round-off, against the lesson's loop (whose d^2 and update go through
  lmlib.ekf).
* On measurements constructed to land just inside and just outside the gate of
  a landmark, and on an exact tie between two landmarks.
* Bad input fails with the same message on every path.
"""

import numpy as np
import pytest

from lmlib import LESSON_R, landmark_jacobian, make_world, map_landmarks, range_bearing
from lmlib.angles import wrap_angle
from lmlib.robust import MapperOptions, map_landmarks_robust


def assert_bitwise_equal(a, b):
    assert a.counts.tolist() == b.counts.tolist()
    assert len(a.associations) == len(b.associations)
    for x, y in zip(a.associations, b.associations):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a.means, b.means)
    np.testing.assert_array_equal(a.covs, b.covs)


def assert_same_up_to_roundoff(a, b):
    assert a.counts.tolist() == b.counts.tolist()
    for x, y in zip(a.associations, b.associations):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_allclose(a.means, b.means, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.covs, b.covs, rtol=0, atol=1e-12)


WORLDS = [  # (n_landmarks, density, path, extra make_world arguments)
    (150, 0.05, "lawnmower", {}),
    (150, 0.05, "arc", dict(clutter_rate=0.5, detection_prob=0.8)),
    (150, 0.05, "random_walk", dict(clutter_rate=1.0)),
    (120, 0.005, "lawnmower", dict(detection_prob=0.7)),
    (400, 0.005, "arc", {}),
    (120, 0.005, "random_walk", dict(clutter_rate=0.3, detection_prob=0.9)),
    (200, 0.2, "lawnmower", dict(clutter_rate=2.0)),  # very dense: many candidates per query
    (100, 0.03, "random_walk", dict(fov=2 * np.pi, clutter_rate=0.5)),  # bearings all round
    (100, 0.03, "arc", dict(R=np.array([[0.04, 0.004], [0.004, 0.002]]))),  # correlated noise
]


@pytest.mark.parametrize("seed", range(2))
@pytest.mark.parametrize("n, density, path, extra", WORLDS)
def test_indexed_equals_scan_bit_for_bit(n, density, path, extra, seed):
    w = make_world(n, density, path, seed=100 + seed, **extra)
    a = map_landmarks(w.poses, w.measurements, w.R, method="indexed")
    b = map_landmarks(w.poses, w.measurements, w.R, method="scan")
    assert a.n_landmarks > 10 and w.n_measurements > 100
    assert_bitwise_equal(a, b)


@pytest.mark.parametrize("gate, sigma0", [(9.21, 1.5), (2.0, 0.3), (40.0, 3.0)])
def test_indexed_equals_scan_for_other_gates_and_initial_spreads(gate, sigma0):
    w = make_world(150, 0.05, "random_walk", seed=3, clutter_rate=0.5)
    a = map_landmarks(w.poses, w.measurements, w.R, gate, sigma0, method="indexed")
    b = map_landmarks(w.poses, w.measurements, w.R, gate, sigma0, method="scan")
    assert_bitwise_equal(a, b)


LOOP_WORLDS = [  # small: the loop costs O(map size) Python steps per measurement
    (60, 0.05, "arc", dict(clutter_rate=0.5, detection_prob=0.8)),
    (60, 0.005, "lawnmower", dict(detection_prob=0.7)),
    (40, 0.03, "random_walk", dict(fov=2 * np.pi, clutter_rate=0.5, n_poses=120)),
    (50, 0.03, "arc", dict(R=np.array([[0.04, 0.004], [0.004, 0.002]]))),
]


@pytest.mark.parametrize("n, density, path, extra", LOOP_WORLDS)
def test_indexed_equals_the_lessons_loop(n, density, path, extra):
    w = make_world(n, density, path, seed=5, **extra)
    a = map_landmarks(w.poses, w.measurements, w.R, method="indexed")
    b = map_landmarks(w.poses, w.measurements, w.R, method="loop")
    assert a.n_landmarks > 5
    assert_same_up_to_roundoff(a, b)


# --- constructed measurements at the gate's edge ----------------------------------------

def near_gate_run(pose1, z1, pose2, direction, target, sigma0=1.5, R=LESSON_R, method="indexed"):
    """Two scans: z1 starts a landmark, z2 has d^2 = target against it along ``direction``.

    z2 is built from the landmark's mean mu = g(pose1, z1) and S = H Sigma0 H^T + R at
    pose2 (Sigma0 = sigma0^2 I): y = sqrt(target) L u / |u| with L L^T = S, so that
    y^T S^-1 y = target; z2 = h(pose2, mu) + y, bearing wrapped.
    """
    mu = pose1[:2] + z1[0] * np.array([np.cos(pose1[2] + z1[1]), np.sin(pose1[2] + z1[1])])
    H = landmark_jacobian(pose2, mu)
    S = sigma0**2 * H @ H.T + R
    u = np.asarray(direction, float) / np.linalg.norm(direction)
    y = np.sqrt(target) * np.linalg.cholesky(S) @ u
    assert abs(y[1]) < np.pi  # else the wrapped innovation would not be y
    z2 = range_bearing(pose2, mu) + y
    z2[1] = wrap_angle(z2[1])
    assert z2[0] > 0
    poses = np.array([pose1, pose2])
    return map_landmarks(poses, [z1[None], z2[None]], R, 9.21, sigma0, method=method), mu, z2


POSES = [  # (pose1, z1, pose2, sigma0)
    (np.array([0.0, 0.0, 0.0]), np.array([6.0, 0.3]), np.array([1.0, -0.5, 0.2]), 1.5),
    (np.array([0.0, 0.0, 0.0]), np.array([7.5, -0.6]), np.array([0.0, 0.0, -0.6]), 1.5),
    (np.array([0.0, 0.0, 0.0]), np.array([5.0, 0.0]), np.array([10.0, 0.01, 0.0]), 1.5),  # wrap
    (np.array([3.0, 2.0, 1.0]), np.array([2.0, 1.2]), np.array([3.5, 2.0, 1.8]), 0.3),  # short
]
DIRECTIONS = [(1, 0), (0, 1), (-1, 0), (0, -1), (1, 1), (-1, 2), (2, -1), (-3, -1)]


@pytest.mark.parametrize("case", range(len(POSES)))
@pytest.mark.parametrize("direction", DIRECTIONS)
def test_measurements_just_inside_and_just_outside_the_gate(case, direction):
    pose1, z1, pose2, sigma0 = POSES[case]
    for factor, associated in [(1 - 1e-9, True), (1 + 1e-9, False)]:
        runs = [near_gate_run(pose1, z1, pose2, direction, 9.21 * factor, sigma0, method=m)[0]
                for m in ("indexed", "scan", "loop", "compiled")]
        for m in runs:
            assert m.n_landmarks == (1 if associated else 2)
            assert m.associations[1].tolist() == ([0] if associated else [1])
        assert_bitwise_equal(runs[0], runs[1])
        assert_same_up_to_roundoff(runs[0], runs[2])
        assert_bitwise_equal(runs[3], runs[1])


def test_the_wrap_case_really_straddles_plus_minus_pi():
    # case 2 sees the landmark behind it, at a predicted bearing just above -pi; a
    # negative bearing innovation carries the measurement across -pi to near +pi
    pose1, z1, pose2, sigma0 = POSES[2]
    _, mu, z2 = near_gate_run(pose1, z1, pose2, (0, -1), 9.21 * (1 - 1e-9), sigma0)
    zhat = range_bearing(pose2, mu)
    assert zhat[1] < -3.1 and z2[1] > 2.0


R_TIE, B_TIE = np.hypot(5.0, 1.0), np.arctan2(1.0, 5.0)


def tie_run(first, method, n_scans=3):
    """Landmarks at (5, 1) and (5, -1) (mirror images, ``first`` says which comes first),
    then a measurement straight ahead, as far from both."""
    scans = [np.array([[R_TIE, first * B_TIE]]), np.array([[R_TIE, -first * B_TIE]]),
             np.array([[R_TIE, 0.0]])][:n_scans]
    return map_landmarks(np.zeros((n_scans, 3)), scans, LESSON_R, 9.21, 0.3, method=method)


@pytest.mark.parametrize("first", [1, -1])
def test_an_exact_tie_goes_to_the_lowest_index_on_every_path(first):
    from lmlib.association import innovations

    # precondition: after two scans the map holds the two mirror images, and their
    # d^2 for the third measurement are equal bit for bit and pass the gate
    start = tie_run(first, "scan", n_scans=2)
    assert start.n_landmarks == 2 and start.means[0, 1] == -start.means[1, 1]
    _, _, d2 = innovations(np.zeros(3), np.array([R_TIE, 0.0]), start.means, start.covs, LESSON_R)
    assert d2[0] == d2[1] and d2[0] <= 9.21
    for method in ("compiled", "indexed", "scan", "loop"):
        m = tie_run(first, method)
        assert m.associations[2].tolist() == [0]
        assert m.counts.tolist() == [2, 1]


# --- bad input, and delegation to the robust mapper ---------------------------------------

GOOD = dict(poses=np.zeros((2, 3)), measurements=[np.array([[5.0, 0.1]]), np.zeros((0, 2))],
            R=LESSON_R)
BAD = [
    dict(poses=np.zeros((2, 2))),
    dict(poses=[[0, 0, np.nan], [0, 0, 0]]),
    dict(measurements=[np.array([[5.0, 0.1]])]),
    dict(measurements=[np.array([[-5.0, 0.1]]), np.zeros((0, 2))]),
    dict(measurements=[np.array([[5.0, 0.1, 1.0]]), np.zeros((0, 2))]),
    dict(measurements="scans"),
    dict(R=np.diag([1.0, 0.0])),
    dict(R=np.array([[1.0, 0.5], [0.0, 1.0]])),
    dict(gate=0.0),
    dict(gate="9.21"),
    dict(sigma0=-1.0),
]


@pytest.mark.parametrize("bad", BAD)
def test_bad_input_fails_the_same_way_on_every_path(bad):
    messages = []
    for method in ("compiled", "indexed", "scan", "loop"):
        with pytest.raises((ValueError, TypeError)) as err:
            map_landmarks(**(GOOD | bad), method=method)
        messages.append(str(err.value))
    assert len(set(messages)) == 1
    assert any(name in messages[0] for name in ("poses", "measurements", "R", "gate", "sigma0"))


@pytest.mark.parametrize("method, error", [("kdtree", ValueError), ("", ValueError),
                                           (3, TypeError), (b"scan", TypeError)])
def test_unknown_method_is_rejected(method, error):
    with pytest.raises(error, match="method must be"):
        map_landmarks(**GOOD, method=method)


def test_options_delegate_to_the_robust_mapper():
    w = make_world(80, 0.05, "lawnmower", seed=2, clutter_rate=0.5)
    opts = MapperOptions(association="assignment", merge=True)
    a = map_landmarks(w.poses, w.measurements, w.R, options=opts)
    b = map_landmarks_robust(w.poses, w.measurements, w.R, opts)
    assert_bitwise_equal(a, b)
    # the lesson's options give the lesson's map
    c = map_landmarks(w.poses, w.measurements, w.R, options=MapperOptions())
    assert_same_up_to_roundoff(c, map_landmarks(w.poses, w.measurements, w.R))


@pytest.mark.parametrize("extra", [dict(gate=5.0), dict(sigma0=1.0), dict(method="scan"),
                                   dict(gate=9.21), dict(method="compiled")])
def test_options_with_conflicting_arguments_are_rejected(extra):
    with pytest.raises(ValueError, match="with options"):
        map_landmarks(**GOOD, options=MapperOptions(), **extra)


def test_the_d2_kernel_agrees_with_innovations():
    from _helpers import random_spd

    from lmlib.association import innovations
    from lmlib.mapper import _d2_kernel

    rng = np.random.default_rng(11)
    for _ in range(50):
        pose = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi)])
        means = pose[:2] + rng.uniform(-10, 10, (40, 2))
        means[0] = pose[:2]  # a mean exactly at the sensor: d^2 = inf on both routes
        covs = np.array([random_spd(rng, scale=10 ** rng.uniform(-3, 0.5), cond=50)
                         for _ in range(40)])
        R = random_spd(rng, scale=0.01, cond=20)
        # bearings all round, including next to +-pi
        z = np.array([rng.uniform(0.5, 9.0), rng.choice([rng.uniform(-np.pi, np.pi), np.pi - 1e-9])])
        _, _, expected = innovations(pose, z, means, covs, R)
        got = _d2_kernel(pose, z, means, covs, R)
        assert np.isinf(got[0]) and np.isinf(expected[0])
        np.testing.assert_allclose(got[1:], expected[1:], rtol=1e-9)


def test_the_loop_differs_only_where_a_last_bit_decides():
    # The documented exception: "loop" computes d^2 by a linear solve of S, the others
    # by the closed form, so the two can differ in the last bits; a decision differs
    # only for a measurement exactly on the gate or exactly between two mirror images.
    # Here: 120 measurements placed on the gate and 120 mirror-image ties; wherever the
    # loop decides otherwise, the d^2 (of innovations) is within 1e-12 of the gate or
    # of the other landmark's; the compiled, indexed and scan paths agree exactly.
    from lmlib.association import innovations

    rng = np.random.default_rng(11)
    differ = 0
    for t in range(120):
        pose1, z1, pose2, sigma0 = POSES[t % len(POSES)]
        direction = rng.normal(size=2)
        runs = {m: near_gate_run(pose1, z1, pose2, direction, 9.21, sigma0, method=m)
                for m in ("scan", "loop", "compiled", "indexed")}
        scan, mu, z2 = runs["scan"]
        assert_bitwise_equal(scan, runs["compiled"][0])
        assert_bitwise_equal(scan, runs["indexed"][0])
        if scan.associations[1].tolist() != runs["loop"][0].associations[1].tolist():
            differ += 1
            start = map_landmarks(pose1[None], [z1[None]], LESSON_R, 9.21, sigma0)
            d2 = innovations(pose2, z2, start.means, start.covs, LESSON_R)[2][0]
            assert abs(d2 - 9.21) <= 1e-12 * 9.21
    for t in range(120):
        a, b, rho = rng.uniform(2, 6), rng.uniform(0.05, 1.5), rng.uniform(0.5, 1.5)
        first = 1 if t % 2 else -1
        scans = [np.array([[np.hypot(a, b), first * np.arctan2(b, a)]]),
                 np.array([[np.hypot(a, b), -first * np.arctan2(b, a)]]),
                 np.array([[rho * a, 0.0]])]
        runs = {m: map_landmarks(np.zeros((3, 3)), scans, LESSON_R, 9.21, 0.3 + b, method=m)
                for m in ("scan", "loop", "compiled", "indexed")}
        assert_bitwise_equal(runs["scan"], runs["compiled"])
        assert_bitwise_equal(runs["scan"], runs["indexed"])
        if runs["scan"].associations[2].tolist() != runs["loop"].associations[2].tolist():
            differ += 1
            start = map_landmarks(np.zeros((2, 3)), scans[:2], LESSON_R, 9.21, 0.3 + b)
            d2 = innovations(np.zeros(3), scans[2][0], start.means, start.covs, LESSON_R)[2]
            assert abs(d2[0] - d2[1]) <= 1e-12 * max(d2) or abs(min(d2) - 9.21) <= 1e-12 * 9.21
    print(f"the loop decided otherwise on {differ} of 240 last-bit cases")


def test_options_with_every_remedy_off_run_the_fast_path(monkeypatch):
    # MapperOptions() is the lesson's algorithm: it must not go through the robust
    # mapper's Python loop (which it did, about 200 x slower on the lesson's map)
    import lmlib.robust

    w = make_world(80, 0.05, "lawnmower", seed=2, clutter_rate=0.5)
    expected = map_landmarks_robust(w.poses, w.measurements, w.R, MapperOptions(gate=6.0,
                                                                                sigma0=1.0))

    def refuse(*args, **kwargs):
        raise AssertionError("the robust mapper ran")

    monkeypatch.setattr(lmlib.robust, "map_landmarks_robust", refuse)
    for opts in (MapperOptions(), MapperOptions(gate=6.0, sigma0=1.0)):
        got = map_landmarks(w.poses, w.measurements, w.R, options=opts)
        fast = map_landmarks(w.poses, w.measurements, w.R, opts.gate, opts.sigma0)
        assert_bitwise_equal(got, fast)
    assert_same_up_to_roundoff(got, expected)
    with pytest.raises(AssertionError, match="robust mapper ran"):
        map_landmarks(w.poses, w.measurements, w.R, options=MapperOptions(merge=True))


def test_one_result_type_and_one_error_style_across_the_mappers():
    w = make_world(80, 0.05, "arc", seed=2, clutter_rate=0.5)
    runs = [map_landmarks(w.poses, w.measurements, w.R, method=m)
            for m in ("compiled", "indexed", "scan", "loop")]
    runs += [map_landmarks(w.poses, w.measurements, w.R),
             map_landmarks_robust(w.poses, w.measurements, w.R),
             map_landmarks_robust(w.poses, w.measurements, w.R,
                                  MapperOptions(association="jcbb", merge=True))]
    for m in runs:
        assert type(m) is type(runs[0]) and type(m.associations) is list
        assert m.means.dtype == m.covs.dtype == np.float64 and m.counts.dtype == np.int64
        assert all(a.dtype == np.int64 for a in m.associations)
    for bad in BAD[:8]:
        errors = []
        for call in [lambda a: map_landmarks(**a), lambda a: map_landmarks_robust(**a),
                     lambda a: map_landmarks(**a, options=MapperOptions(merge=True))]:
            with pytest.raises((ValueError, TypeError)) as err:
                call(GOOD | bad)
            errors.append((type(err.value), str(err.value)))
        # One type and one message; the robust mapper, which also takes a noise model for R,
        # may add that to the same message.
        assert len({kind for kind, _ in errors}) == 1, errors
        shortest = min((text for _, text in errors), key=len)
        assert all(text.startswith(shortest) for _, text in errors), errors
