"""Exercise 1: the range-bearing measurement model, its inverse, and angle wrapping.

Expected values are computed here, in the grading process, by routes independent
of lmlib's code: complex numbers for range and bearing (``|m - p|`` and the
argument of ``(m - p) e^{-i theta}``), and the circle distance between angles,
so that a correct answer written differently (``atan2(sin, cos)`` for the wrap,
say) passes, and only the mathematics is graded.
"""

from __future__ import annotations

import numpy as np

from ..spec import (
    BAD_INPUT,
    Exercise,
    as_result_array,
    expect_close,
    expect_raises,
    expect_true,
    seeded,
    show,
)

EXERCISE = Exercise(
    id="ex01",
    notebook="ex01_measurement_model.ipynb",
    title="The range-bearing measurement model",
    functions=("wrap_angle", "range_bearing", "inverse_range_bearing"),
    forbidden=(
        "lmlib.wrap_angle", "lmlib.angles.wrap_angle",
        "lmlib.range_bearing", "lmlib.sensor.range_bearing",
        "lmlib.inverse_range_bearing", "lmlib.sensor.inverse_range_bearing",
    ),
)

WRAP_HINT = "subtract the whole number of turns: a - 2 pi * floor((a + pi) / (2 pi))"
BEARING_HINT = ("bearing = atan2(m_y - y, m_x - x) - theta, then wrapped into [-pi, pi) "
                "with wrap_angle")


# --- independent references (grader side) ---------------------------------------------

def circle_distance(a, b) -> np.ndarray:
    """Smallest absolute angle between ``a`` and ``b``, in [0, pi], elementwise."""
    return np.abs(np.angle(np.exp(1j * (np.asarray(a, float) - np.asarray(b, float)))))


def reference_range_bearing(pose, landmarks) -> np.ndarray:
    """``(r, bearing)`` of each landmark from complex arithmetic; shape of ``landmarks``."""
    m = np.asarray(landmarks, float)
    rel = (m[..., 0] - pose[0]) + 1j * (m[..., 1] - pose[1])
    turned = rel * np.exp(-1j * pose[2])        # the landmark in the robot's frame
    return np.stack([np.abs(turned), np.angle(turned)], axis=-1)


def reference_inverse(pose, z) -> np.ndarray:
    """The point at range ``z[0]`` and bearing ``z[1]`` from ``pose``, via a complex exponential."""
    p = complex(pose[0], pose[1]) + z[0] * np.exp(1j * (pose[2] + z[1]))
    return np.array([p.real, p.imag])


def _random_case(rng):
    pose = np.array([rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-np.pi, np.pi)])
    r, b = rng.uniform(0.5, 12.0), rng.uniform(-np.pi, np.pi)
    landmark = reference_inverse(pose, (r, b))
    return pose, landmark


DEGREES_HINT = ("these are degrees: angles are in radians throughout (np.arctan2 returns radians); "
                "do not convert with np.degrees")


def _expect_bearings(got, want, what, inputs, hint):
    """``got``'s bearings equal ``want``'s on the circle and lie in [-pi, pi) (+pi is let
    through here; ``wrap_angle_half_open_at_pi`` holds the half-open end)."""
    got = np.asarray(got, dtype=float)
    if np.any(np.abs(got) > np.pi) and np.all(circle_distance(np.deg2rad(got), want) < 1e-8):
        hint = DEGREES_HINT
    expect_true(np.all(circle_distance(got, want) < 1e-8),
                f"{what}: expected {show(want)}, got {show(got)}", inputs=inputs, hint=hint)
    expect_true(np.all(np.abs(got) <= np.pi + 1e-12),
                f"{what}: every bearing must lie in [-pi, pi), got {show(got)}",
                inputs=inputs, hint=hint)


def _check_measurement(got, pose, landmark, shape):
    inputs = dict(pose=pose, landmark=landmark)
    arr = as_result_array(got, "range_bearing(pose, landmark)", None, inputs)
    if arr.shape != tuple(shape):
        if len(shape) == 2 and arr.shape == shape[::-1]:
            hint = ("one row (r, bearing) per landmark: stack along the last axis, "
                    "np.stack([r, bearing], axis=-1); the list [r, bearing] is two rows of N")
        else:
            hint = ("index the coordinates as m[..., 0] and m[..., 1]: that works for one "
                    "landmark (2,) and for a stack (N, 2) alike")
        expect_true(False, f"range_bearing(pose, landmark): expected shape {tuple(shape)}, got "
                    f"shape {arr.shape}", inputs=inputs, hint=hint)
    want = reference_range_bearing(pose, landmark)
    expect_close(arr[..., 0], want[..., 0], what="range r", inputs=inputs, atol=1e-9,
                 hint="r is the Euclidean distance sqrt((m_x - x)^2 + (m_y - y)^2)")
    _expect_bearings(arr[..., 1], want[..., 1], "bearing", inputs, BEARING_HINT)


# --- wrap_angle -----------------------------------------------------------------------

@EXERCISE.test(points=2)
def wrap_angle_values(student):
    """wrap_angle maps 40 angles in [-20, 20] rad to the same direction, inside [-pi, pi)."""
    a = np.concatenate([seeded("ex01.wrap").uniform(-20.0, 20.0, 36),
                        [0.0, 0.5 * np.pi, -0.5 * np.pi, 7.0]])
    got = as_result_array(student.wrap_angle(a), "wrap_angle(a)", a.shape, dict(a=a))
    turns = (a - got) / (2.0 * np.pi)
    expect_true(np.all(np.abs(turns - np.round(turns)) < 1e-9),
                "wrap_angle(a) must differ from a by a whole number of turns (2 pi k)",
                inputs=dict(a=a), hint=WRAP_HINT)
    expect_true(np.all(np.abs(got) <= np.pi + 1e-12),
                f"wrap_angle(a) must lie in [-pi, pi); largest |value| {np.max(np.abs(got)):.6f}",
                inputs=dict(a=a), hint=WRAP_HINT)


@EXERCISE.test(points=1)
def wrap_angle_near_pi(student):
    """Angles just inside and outside +-pi, and odd multiples of pi, wrap correctly."""
    eps = 1e-6
    a = np.array([np.pi - eps, np.pi + eps, -np.pi + eps, -np.pi - eps, 3 * np.pi, -5 * np.pi])
    want = np.array([np.pi - eps, -np.pi + eps, -np.pi + eps, np.pi - eps, -np.pi, -np.pi])
    got = as_result_array(student.wrap_angle(a), "wrap_angle(a)", a.shape, dict(a=a))
    _expect_bearings(got, want, "wrap_angle(a)", dict(a=a), WRAP_HINT)


@EXERCISE.test(points=1, requires=("wrap_angle_values",),
               why="a function that returns -pi for every angle passes this check alone")
def wrap_angle_half_open_at_pi(student):
    """The interval is [-pi, pi): wrap_angle(pi) and wrap_angle(-pi) are both -pi."""
    # np.pi and -np.pi are the same direction; the course's convention (and lmlib's)
    # keeps the lower end, so that every direction has exactly one wrapped value.
    # atan2(sin a, cos a) returns +pi for a = pi and loses this point.
    a = np.array([np.pi, -np.pi])
    got = as_result_array(student.wrap_angle(a), "wrap_angle(a)", a.shape, dict(a=a))
    expect_true(np.all(np.abs(got + np.pi) < 1e-12),
                f"wrap_angle(a): expected [-pi, -pi] = {show([-np.pi, -np.pi])}, got {show(got)}",
                inputs=dict(a=a),
                hint="the result lies in [-pi, pi): pi itself maps to -pi. atan2(sin a, cos a) "
                     "gives (-pi, pi]; use a - 2 pi floor((a + pi) / (2 pi)) instead")


@EXERCISE.test(points=1)
def wrap_angle_keeps_shape(student):
    """A scalar gives a scalar, a (2, 3) array gives a (2, 3) array."""
    got = as_result_array(student.wrap_angle(4.0), "wrap_angle(4.0)", (), dict(a=4.0))
    expect_true(circle_distance(got, 4.0) < 1e-12 and abs(got) <= np.pi,
                f"wrap_angle(4.0): expected {show(4.0 - 2 * np.pi)}, got {show(got)}",
                inputs=dict(a=4.0), hint=WRAP_HINT)
    a = np.arange(6.0).reshape(2, 3) * 2.5 - 6.0
    got = as_result_array(student.wrap_angle(a), "wrap_angle(a)", (2, 3), dict(a=a))
    _expect_bearings(got, a, "wrap_angle(a)", dict(a=a), WRAP_HINT)


# --- range_bearing --------------------------------------------------------------------

@EXERCISE.test(points=2)
def range_bearing_single(student):
    """range_bearing(pose, landmark) for 8 random poses and landmarks, shape (2,)."""
    rng = seeded("ex01.single")
    for _ in range(8):
        pose, landmark = _random_case(rng)
        _check_measurement(student.range_bearing(pose, landmark), pose, landmark, (2,))


@EXERCISE.test(points=2)
def range_bearing_wraps_bearing(student):
    """Bearings of landmarks behind the robot cross +-pi and must be wrapped."""
    cases = [
        (np.array([0.0, 0.0, 3.0]), np.array([-4.0, -1.0])),     # raw bearing -5.90 rad
        (np.array([1.0, 2.0, -3.0]), np.array([-3.0, 2.5])),     # raw bearing +6.02 rad
        (np.array([-2.0, 5.0, 2.5]), np.array([-2.5, -1.0])),    # raw bearing -4.15 rad
    ]
    for pose, landmark in cases:
        _check_measurement(student.range_bearing(pose, landmark), pose, landmark, (2,))


@EXERCISE.test(points=2)
def range_bearing_vectorised(student):
    """A stack of N landmarks, shape (N, 2), gives N measurements, shape (N, 2)."""
    rng = seeded("ex01.vector")
    pose = np.array([1.5, -0.5, 2.8])
    landmarks = rng.uniform(-8.0, 8.0, (7, 2))
    _check_measurement(student.range_bearing(pose, landmarks), pose, landmarks, (7, 2))
    one = landmarks[:1]
    _check_measurement(student.range_bearing(pose, one), pose, one, (1, 2))


@EXERCISE.test(points=1, requires=("range_bearing_single",), why=BAD_INPUT)
def range_bearing_rejects_landmark_at_sensor(student):
    """A landmark exactly at the sensor has no bearing: ValueError."""
    pose = np.array([2.0, -1.0, 0.4])
    expect_raises(lambda: student.range_bearing(pose, pose[:2].copy()), "ValueError",
                  what="range_bearing with the landmark at the sensor",
                  inputs=dict(pose=pose, landmark=pose[:2]),
                  hint="check for r == 0 and raise ValueError('landmark ...')")


# --- inverse_range_bearing ------------------------------------------------------------

@EXERCISE.test(points=2)
def inverse_range_bearing_values(student):
    """inverse_range_bearing(pose, z) for 8 random poses and measurements, shape (2,)."""
    rng = seeded("ex01.inverse")
    for _ in range(8):
        pose = np.array([rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-4.0, 4.0)])
        z = np.array([rng.uniform(0.2, 12.0), rng.uniform(-np.pi, np.pi)])
        expect_close(student.inverse_range_bearing(pose, z), reference_inverse(pose, z),
                     what="inverse_range_bearing(pose, z)", inputs=dict(pose=pose, z=z),
                     atol=1e-9, hint="m = (x + r cos(theta + phi), y + r sin(theta + phi))")


@EXERCISE.test(points=2)
def round_trip(student):
    """g(x, h(x, m)) returns m, and h(x, g(x, z)) returns z (bearing modulo 2 pi)."""
    rng = seeded("ex01.round_trip")
    for _ in range(6):
        pose, landmark = _random_case(rng)
        z = as_result_array(student.range_bearing(pose, landmark), "range_bearing(pose, landmark)",
                            (2,), dict(pose=pose, landmark=landmark))
        back = student.inverse_range_bearing(pose, z)
        expect_close(back, landmark, what="inverse_range_bearing(pose, range_bearing(pose, m))",
                     inputs=dict(pose=pose, m=landmark), atol=1e-8,
                     hint="the two functions must be inverses of each other")
        z2 = np.array([rng.uniform(0.5, 10.0), rng.uniform(-3.0 * np.pi, 3.0 * np.pi)])
        m2 = as_result_array(student.inverse_range_bearing(pose, z2), "inverse_range_bearing",
                             (2,), dict(pose=pose, z=z2))
        again = as_result_array(student.range_bearing(pose, m2), "range_bearing", (2,),
                                dict(pose=pose, landmark=m2))
        expect_close(again[0], z2[0], what="range after the round trip",
                     inputs=dict(pose=pose, z=z2), atol=1e-8)
        _expect_bearings(again[1:], z2[1:], "bearing after the round trip",
                         dict(pose=pose, z=z2), BEARING_HINT)


@EXERCISE.test(points=1, requires=("inverse_range_bearing_values",), why=BAD_INPUT)
def inverse_rejects_bad_range(student):
    """A measurement with range r <= 0 is not a measurement: ValueError."""
    pose = np.array([0.0, 0.0, 0.0])
    for z in (np.array([0.0, 0.3]), np.array([-1.0, 0.3])):
        expect_raises(lambda z=z: student.inverse_range_bearing(pose, z), "ValueError",
                      what="inverse_range_bearing with r <= 0", inputs=dict(pose=pose, z=z),
                      hint="check z[0] > 0 and raise ValueError naming z otherwise")
