import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import perturb

from lmlib import (
    LESSON_FOV,
    LESSON_LANDMARKS,
    LESSON_MAX_RANGE,
    LESSON_R,
    make_world,
    range_bearing,
    simulate_lesson_world,
    wrap_angle,
)

sys.path.insert(0, str(Path(__file__).with_name("data")))
from make_seeded_worlds import CASES, flatten  # noqa: E402

sys.path.pop(0)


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


@pytest.mark.parametrize("kwargs, name", [
    (dict(clutter_rate="1"), "clutter_rate"),
    (dict(clutter_rate=True), "clutter_rate"),
    (dict(n_landmarks=True), "n_landmarks"),
    (dict(n_landmarks=10.0), "n_landmarks"),
    (dict(density="0.05"), "density"),
    (dict(detection_prob=None), "detection_prob"),
    (dict(path=3), "path"),
    (dict(seed=1.5), "seed"),
    (dict(seed=True), "seed"),
    (dict(step=[1.0]), "step"),
    (dict(vectorised="yes"), "vectorised"),
])
def test_wrong_types_raise_type_error(kwargs, name):
    with pytest.raises(TypeError, match=name):
        make_world(**kwargs)


def _digest(w):
    """SHA-256 of the world's bytes: for two code paths on this machine, never across machines."""
    import hashlib

    h = hashlib.sha256()
    for a in [w.poses, w.landmarks, *w.measurements, *w.ids]:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


#: How far a seeded world may move between machines, in metres and radians: a thousand times
#: below any digit the book prints, 10^5 times above what another CPU's last bits add up to
#: (the worlds are sums of at most a few thousand steps, each off by an ulp or so).
WORLD_TOL = 1e-9

_SEEDED = np.load(Path(__file__).with_name("data") / "seeded_worlds.npz")


def _nudged(kwargs: dict) -> dict:
    # perturbation mode: the fingerprinted inputs move by an ulp, as another CPU's would
    if not perturb.enabled():
        return kwargs
    return {k: float(np.nextafter(v, np.inf)) if type(v) is float else v for k, v in kwargs.items()}


def assert_world_matches(w, name):
    """``w`` against the stored reference world ``name``: floats within WORLD_TOL, integers exact.

    The ids and counts are decisions (in range or not, detected or not) taken on floats far
    from their thresholds, so they are the same on every machine.
    """
    ref = {k.split("/", 1)[1]: _SEEDED[k] for k in _SEEDED.files if k.startswith(name + "/")}
    got = flatten(w)
    np.testing.assert_array_equal(got["counts"], ref["counts"], err_msg="measurements per pose")
    np.testing.assert_array_equal(got["ids"], ref["ids"], err_msg="ids")
    np.testing.assert_allclose(got["poses"][:, :2], ref["poses"][:, :2], rtol=0, atol=WORLD_TOL)
    np.testing.assert_allclose(wrap_angle(got["poses"][:, 2] - ref["poses"][:, 2]), 0, atol=WORLD_TOL)
    np.testing.assert_allclose(got["landmarks"], ref["landmarks"], rtol=0, atol=WORLD_TOL)
    dz = got["measurements"] - ref["measurements"]
    dz[:, 1] = wrap_angle(dz[:, 1])  # a bearing at +-pi may come out on the other side
    np.testing.assert_allclose(dz, 0, atol=WORLD_TOL, err_msg="measurements")


@pytest.mark.parametrize("name", [k for k, v in CASES.items() if v is not None])
def test_small_seeded_worlds_are_unchanged(name):
    # The worlds as the per-pose generator drew them before the vectorised one existed
    # (commit c028c75, stored by tests/data/make_seeded_worlds.py): the book's and the
    # tests' seeded worlds must not move, on any machine.
    assert_world_matches(make_world(**_nudged(CASES[name])), name)


def test_the_lesson_world_is_unchanged():
    assert_world_matches(simulate_lesson_world(4), "lesson")


def test_a_moved_world_fails_the_comparison():
    # the tolerance is tight enough to see a changed draw or a changed step
    w = make_world(**CASES["walk120"])
    assert_world_matches(w, "walk120")
    for mutate in (lambda w: w.measurements[5].__iadd__(1e-8), lambda w: w.poses.__iadd__(1e-8),
                   lambda w: w.ids[7].__setitem__(0, w.ids[7][0] + 1)):
        moved = make_world(**CASES["walk120"])
        mutate(moved)
        with pytest.raises(AssertionError):
            assert_world_matches(moved, "walk120")
    other = make_world(**{**CASES["walk120"], "seed": 3})
    with pytest.raises(AssertionError):
        assert_world_matches(other, "walk120")


@pytest.mark.parametrize("extra", [{}, dict(detection_prob=0.7, clutter_rate=2.0)])
def test_the_vectorised_generator_draws_the_same_law(extra):
    # same landmarks and path (drawn first), other noise: the same sensor footprint,
    # the same noise law, the same detection and clutter rates, ids that match ranges
    a = make_world(3000, 0.05, "lawnmower", seed=8, **extra)
    b = make_world(3000, 0.05, "lawnmower", seed=8, vectorised=True, **extra)
    np.testing.assert_array_equal(a.landmarks, b.landmarks)
    np.testing.assert_array_equal(a.poses, b.poses)
    assert len(b.measurements) == len(b.ids) == len(b.poses)
    for w in (a, b):
        assert all(z.shape == (len(i), 2) and i.dtype == np.int64 for z, i in zip(w.measurements, w.ids))
    real = [sum(int(np.sum(i >= 0)) for i in w.ids) for w in (a, b)]
    fake = [sum(int(np.sum(i < 0)) for i in w.ids) for w in (a, b)]
    assert real[1] == pytest.approx(real[0], rel=0.03)
    assert fake[1] == pytest.approx(fake[0], rel=0.1, abs=1)
    res = np.vstack([z[i >= 0] - range_bearing(p, b.landmarks[i[i >= 0]])
                     for p, z, i in zip(b.poses, b.measurements, b.ids) if np.any(i >= 0)])
    res[:, 1] = (res[:, 1] + np.pi) % (2 * np.pi) - np.pi
    assert res.std(axis=0)[0] == pytest.approx(0.15, rel=0.05)
    assert res.std(axis=0)[1] == pytest.approx(np.deg2rad(2.0), rel=0.05)
    assert abs(res.mean(axis=0)[0]) < 0.01


def test_large_worlds_default_to_the_vectorised_generator():
    from lmlib.worlds import VECTORISED_FROM

    w = make_world(VECTORISED_FROM, 0.05, "arc", seed=1)
    assert _digest(w) == _digest(make_world(VECTORISED_FROM, 0.05, "arc", seed=1, vectorised=True))
