"""Tests of lmlib.robust: each option on a case built so that it must (or must not) matter,
the defaults against the lesson's mapper, and the issue's targets on seeded worlds."""

import itertools
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

import lmlib
from lmlib.metrics import landmark_labels, map_metrics, oracle_map
from lmlib.robust import ROBUST, MapperOptions, _assign, _jcbb, map_landmarks_robust

R = lmlib.LESSON_R
SIGMA_R = 0.15


def exact_scan(pose, points):
    """Noise-free (r, bearing) of ``points`` from ``pose``: an (M, 2) array."""
    return np.atleast_2d(lmlib.range_bearing(pose, np.atleast_2d(points))).reshape(-1, 2)


def same_map(a, b):
    """Same landmarks and associations; estimates equal up to round-off (the lesson's
    mapper may write the 2x2 update out differently)."""
    return (a.means.shape == b.means.shape
            and np.allclose(a.means, b.means, rtol=1e-12, atol=1e-12)
            and np.allclose(a.covs, b.covs, rtol=1e-10, atol=1e-15)
            and np.array_equal(a.counts, b.counts)
            and all(np.array_equal(x, y) for x, y in zip(a.associations, b.associations)))


# ---------------------------------------------------------------- defaults = the lesson's mapper

def test_restated_constants_match_the_lesson_mapper():
    o = MapperOptions()
    assert o.gate == lmlib.LESSON_GATE and o.sigma0 == lmlib.LESSON_SIGMA0
    assert o.max_range == lmlib.LESSON_MAX_RANGE and o.fov == pytest.approx(lmlib.LESSON_FOV)


@pytest.mark.parametrize("world", [
    lambda: lmlib.simulate_lesson_world(),
    lambda: lmlib.make_world(150, 0.01, seed=5),
    lambda: lmlib.make_world(150, 0.05, seed=6, detection_prob=0.8, clutter_rate=1.5),
    lambda: lmlib.make_world(60, 0.05, path="random_walk", seed=7),
], ids=["lesson", "sparse", "dense-clutter", "random-walk"])
def test_default_options_give_the_lesson_mappers_map(world):
    # The lesson's mapper searches the whole map; the robust one only landmarks near
    # the measurement.  The maps must be identical, bit for bit.
    w = world()
    ref = lmlib.map_landmarks(w.poses, w.measurements, w.R)
    assert same_map(map_landmarks_robust(w.poses, w.measurements, w.R), ref)
    assert same_map(map_landmarks_robust(w.poses, w.measurements, w.R, MapperOptions()), ref)


def test_candidate_search_is_exact_with_a_wide_gate_and_prior():
    # A wide initial covariance and a loose gate stress the search radius.
    w = lmlib.make_world(100, 0.05, seed=8)
    ref = lmlib.map_landmarks(w.poses, w.measurements, w.R, gate=25.0, sigma0=4.0)
    got = map_landmarks_robust(w.poses, w.measurements, w.R, MapperOptions(gate=25.0, sigma0=4.0))
    assert same_map(got, ref)


# ---------------------------------------------------------------- exclusive association

def brute_force_assignment_cost(d2, gate):
    """Smallest sum of paired d^2 + gate per unpaired row, by enumerating every pairing."""
    m, c = d2.shape
    best = np.inf
    for cols in itertools.product(range(-1, c), repeat=m):
        paired = [x for x in cols if x >= 0]
        if len(set(paired)) != len(paired):
            continue
        if any(x >= 0 and d2[j, x] > gate for j, x in enumerate(cols)):
            continue
        best = min(best, sum(d2[j, x] if x >= 0 else gate for j, x in enumerate(cols)))
    return best


def test_assignment_is_the_optimal_one_to_one_pairing(rng):
    d2 = np.array([[1.0, 2.0], [1.5, 8.0]])
    # greedy row by row would give row 0 -> 0 and leave row 1 to column 1 (total 9);
    # the optimum swaps them (total 3.5)
    assert _assign(d2, 9.0).tolist() == [1, 0]
    for _ in range(40):
        m, c = rng.integers(1, 5), rng.integers(1, 5)
        d2 = rng.exponential(6.0, (m, c))
        pick = _assign(d2, 9.21)
        cost = sum(d2[j, i] if i >= 0 else 9.21 for j, i in enumerate(pick))
        assert cost == pytest.approx(brute_force_assignment_cost(d2, 9.21))
        paired = pick[pick >= 0]
        assert len(set(paired.tolist())) == len(paired)


def brute_force_jcbb(d2, gate, confidence):
    """Most pairings (then least joint d^2) passing chi2(2k) and the individual gate."""
    m, c = d2.shape
    best = (0, 0.0)
    for cols in itertools.product(range(-1, c), repeat=m):
        paired = [x for x in cols if x >= 0]
        if len(set(paired)) != len(paired):
            continue
        if any(x >= 0 and d2[j, x] > gate for j, x in enumerate(cols)):
            continue
        k = len(paired)
        total = sum(d2[j, x] for j, x in enumerate(cols) if x >= 0)
        if k and total > stats.chi2.ppf(confidence, 2 * k):
            continue
        if k > best[0] or (k == best[0] and total < best[1]):
            best = (k, total)
    return best


@pytest.mark.parametrize("scale", [1.0, 5.0])
def test_jcbb_finds_the_largest_jointly_compatible_pairing(rng, scale):
    for _ in range(40):
        m, c = rng.integers(1, 5), rng.integers(1, 5)
        d2 = rng.exponential(scale * 5.0, (m, c))
        pick = _jcbb(d2, 9.21, 0.95)
        paired = pick[pick >= 0]
        assert len(set(paired.tolist())) == len(paired)
        total = sum(d2[j, i] for j, i in enumerate(pick) if i >= 0)
        k, best_total = brute_force_jcbb(d2, 9.21, 0.95)
        assert len(paired) == k and total == pytest.approx(best_total)


def two_returns_one_landmark():
    """A landmark mapped from 5 exact scans, then a scan with two returns inside its gate."""
    pose = np.array([0.0, 0.0, 0.0])
    m = np.array([5.0, 0.0])
    scans = [exact_scan(pose, m) for _ in range(5)]
    scans.append(np.array([[5.0 + SIGMA_R, 0.0], [5.0 - SIGMA_R, 0.0]]))
    return np.tile(pose, (6, 1)), scans


@pytest.mark.parametrize("association", ["assignment", "jcbb"])
def test_exclusive_association_gives_one_return_per_landmark_per_scan(association):
    poses, scans = two_returns_one_landmark()
    nearest = map_landmarks_robust(poses, scans, R)
    assert nearest.n_landmarks == 1 and nearest.associations[-1].tolist() == [0, 0]
    excl = map_landmarks_robust(poses, scans, R, MapperOptions(association=association))
    assert excl.n_landmarks == 2
    assert sorted(excl.associations[-1].tolist()) == [0, 1]


@pytest.mark.parametrize("association", ["assignment", "jcbb"])
def test_exclusive_association_changes_nothing_when_returns_are_apart(association):
    pose = np.zeros(3)
    pts = np.array([[5.0, -2.0], [6.0, 2.0], [3.0, 0.5]])
    poses = np.tile(pose, (4, 1))
    wobble = np.array([[0.05, 0.0], [0.0, 0.01], [-0.05, 0.0]])
    scans = [exact_scan(pose, pts) + (-1) ** k * wobble for k in range(4)]
    # Jacobian initialisation in both runs, so that no gate spans two of the points
    base = MapperOptions(jacobian_init=True)
    a = map_landmarks_robust(poses, scans, R, base)
    b = map_landmarks_robust(poses, scans, R, replace(base, association=association))
    assert a.n_landmarks == 3 and same_map(a, b)


def test_exclusive_association_on_a_dense_world():
    w = lmlib.make_world(200, 0.05, seed=11)
    nearest = map_landmarks_robust(w.poses, w.measurements, w.R)
    excl = map_landmarks_robust(w.poses, w.measurements, w.R, MapperOptions(association="assignment"))

    def repeats(m):
        return sum(len(a) - len(np.unique(a)) for a in m.associations)
    assert repeats(nearest) > 0  # the lesson's mapper does give one landmark two returns
    assert repeats(excl) == 0


# ---------------------------------------------------------------- Jacobian initialisation

def test_jacobian_init_matches_finite_difference_propagation():
    pose = np.array([1.0, -2.0, 0.4])
    z = np.array([6.0, 0.5])
    got = map_landmarks_robust([pose], [z[None]], R, MapperOptions(jacobian_init=True))
    eps = 1e-6
    G = np.column_stack([(lmlib.inverse_range_bearing(pose, z + e) -
                          lmlib.inverse_range_bearing(pose, z - e)) / (2 * eps)
                         for e in (np.array([eps, 0.0]), np.array([0.0, eps]))])
    np.testing.assert_allclose(got.covs[0], G @ R @ G.T, rtol=1e-6, atol=1e-12)
    lesson = map_landmarks_robust([pose], [z[None]], R)
    np.testing.assert_allclose(lesson.covs[0], 1.5**2 * np.eye(2))
    np.testing.assert_allclose(got.means[0], lesson.means[0])


def test_jacobian_init_stops_a_new_landmark_capturing_a_neighbour():
    # Landmark A first seen at 8 m; B, 1.5 m to its side, first seen in the next scan.
    # With sigma0 = 1.5 m, B's return falls inside A's gate; with G_z R G_z^T it does not.
    pose = np.zeros(3)
    A, B = np.array([8.0, 0.0]), np.array([7.85, 1.5])
    scans = [exact_scan(pose, A), exact_scan(pose, B)]
    poses = np.tile(pose, (2, 1))
    lesson = map_landmarks_robust(poses, scans, R)
    assert lesson.n_landmarks == 1
    jac = map_landmarks_robust(poses, scans, R, MapperOptions(jacobian_init=True))
    assert jac.n_landmarks == 2


def test_jacobian_init_changes_nothing_for_well_separated_landmarks():
    pose = np.zeros(3)
    scans = [exact_scan(pose, [[5.0, -3.0], [4.0, 3.0]])]
    a = map_landmarks_robust([pose], scans, R)
    b = map_landmarks_robust([pose], scans, R, MapperOptions(jacobian_init=True))
    assert a.n_landmarks == b.n_landmarks == 2
    assert np.array_equal(a.associations[0], b.associations[0])


# ---------------------------------------------------------------- tentative landmarks

def detection_run(pattern, facing_away=()):
    """A static robot and one landmark at 5 m; scan k sees it iff pattern[k] == 1.

    Scans listed in ``facing_away`` have the robot turned by 180 degrees.
    """
    m = np.array([5.0, 0.0])
    poses, scans = [], []
    for k, seen in enumerate(pattern):
        pose = np.array([0.0, 0.0, np.pi if k in facing_away else 0.0])
        poses.append(pose)
        scans.append(exact_scan(pose, m) if seen else np.zeros((0, 2)))
    return np.array(poses), scans


# Jacobian initialisation too: with sigma0 = 1.5 m the predicted range is uncertain by
# more than the 3-sigma margin allows, so no scan would count as a chance.
TENT = MapperOptions(tentative=True, confirm_hits=3, confirm_chances=5, jacobian_init=True)


@pytest.mark.parametrize("pattern, kept", [
    ([1, 1, 1], True),              # 3 of 3
    ([1, 0, 1, 0, 1], True),        # 3 of 5
    ([1, 0, 0, 1, 0, 1], False),    # only 2 in its 5 chances, pruned before the 3rd
    ([1, 0, 0, 0, 0, 0, 0], False),
    ([1, 1], False),                # still tentative when the run ends
    ([1, 1, 1] + [0] * 60, True),   # confirmed, then missed 60 times: never pruned
])
def test_m_of_n_confirmation(pattern, kept):
    poses, scans = detection_run(pattern)
    m = map_landmarks_robust(poses, scans, R, TENT)
    assert m.n_landmarks == (1 if kept else 0)
    seen = np.concatenate([a for a in m.associations if len(a)])
    assert np.all(seen == (0 if kept else -1))
    # without the option every pattern keeps the landmark
    assert map_landmarks_robust(poses, scans, R, replace(TENT, tentative=False)).n_landmarks == 1


def test_scans_that_cannot_see_the_landmark_are_not_chances():
    # Seen once, then 8 scans facing away, then seen twice: 3 hits in 3 chances.
    pattern = [1] + [0] * 8 + [1, 1]
    poses, scans = detection_run(pattern, facing_away=set(range(1, 9)))
    m = map_landmarks_robust(poses, scans, R, TENT)
    assert m.n_landmarks == 1 and m.associations[0].tolist() == [0]
    # The same misses while facing it use up its chances: pruned at scan 4; the one
    # born again at scan 9 has only 2 hits when the run ends.
    poses, scans = detection_run(pattern)
    assert map_landmarks_robust(poses, scans, R, TENT).n_landmarks == 0


def test_tentative_prunes_clutter_and_keeps_real_landmarks_despite_misses():
    w = lmlib.make_world(150, 0.01, seed=12, detection_prob=0.7, clutter_rate=2.0)
    lesson = map_metrics(map_landmarks_robust(w.poses, w.measurements, w.R), w)
    m = map_landmarks_robust(w.poses, w.measurements, w.R, TENT)
    tent = map_metrics(m, w)
    assert lesson.n_clutter_landmarks > 1000
    assert tent.n_clutter_landmarks <= 0.02 * lesson.n_clutter_landmarks
    # 30% of detections are missed, yet every landmark measured 6 times or more is kept;
    # only landmarks glimpsed a few times at the world's edge can be lost.
    true = np.concatenate(w.ids)
    times_seen = np.bincount(true[true >= 0], minlength=len(w.landmarks))
    labels = landmark_labels(m, w)
    found = np.zeros(len(w.landmarks), bool)
    found[labels[labels >= 0]] = True
    assert np.all(found[times_seen >= 6])
    assert tent.n_missing <= 0.05 * tent.n_observable


def test_confirmed_landmarks_take_precedence_over_tentative_ones():
    # A is confirmed by 6 exact returns; in scan 5 a false alarm 0.4 m to its side starts
    # a tentative landmark T.  In scan 6 a return half-way between them is closer to T in
    # d^2 (T's covariance is the wider) but passes A's gate too: it must go to A.
    pose = np.zeros(3)
    A = np.array([5.0, 0.0])
    C = np.array([5.0, 0.4])
    scans = [exact_scan(pose, A) for _ in range(5)]
    scans.append(exact_scan(pose, np.array([A, C])))
    scans.append(exact_scan(pose, np.array([5.0, 0.2])))
    poses = np.tile(pose, (len(scans), 1))
    base = MapperOptions(association="assignment", jacobian_init=True)
    without = map_landmarks_robust(poses, scans, R, base)
    assert without.n_landmarks == 2 and without.associations[-1].tolist() == [1]
    for association in ("assignment", "jcbb", "nearest"):
        got = map_landmarks_robust(poses, scans, R,
                                   replace(base, association=association, tentative=True))
        assert got.n_landmarks == 1  # T is never confirmed
        assert got.associations[-1].tolist() == [0]
        if association != "nearest":  # (nearest gives A the false alarm as well)
            assert got.associations[5].tolist() == [0, -1]


# ---------------------------------------------------------------- merging

def test_merge_fuses_a_duplicate_with_the_exact_information_form():
    # A tight gate makes the second sighting (3 sigma off in range) a duplicate; the
    # looser merge test then finds the two indistinguishable and fuses them.
    pose = np.zeros(3)
    scans = [np.array([[5.0, 0.0]]), np.array([[5.0 + 3 * SIGMA_R, 0.0]])]
    poses = np.tile(pose, (2, 1))
    base = MapperOptions(gate=2.0, jacobian_init=True)
    two = map_landmarks_robust(poses, scans, R, base)
    assert two.n_landmarks == 2
    one = map_landmarks_robust(poses, scans, R, replace(base, merge=True))
    assert one.n_landmarks == 1 and one.counts.tolist() == [2]
    assert [a.tolist() for a in one.associations] == [[0], [0]]
    info = np.linalg.inv(two.covs[0]) + np.linalg.inv(two.covs[1])
    Sigma = np.linalg.inv(info)
    mu = Sigma @ (np.linalg.solve(two.covs[0], two.means[0]) +
                  np.linalg.solve(two.covs[1], two.means[1]))
    np.testing.assert_allclose(one.covs[0], Sigma, rtol=1e-9)
    np.testing.assert_allclose(one.means[0], mu, rtol=1e-12)


def test_merge_never_fuses_two_landmarks_seen_in_one_scan():
    pose = np.zeros(3)
    pts = np.array([[5.0, 0.0], [5.0, 0.25]])  # well inside each other's merge test
    poses = np.tile(pose, (3, 1))
    scans = [exact_scan(pose, pts)] * 3
    o = MapperOptions(association="assignment", jacobian_init=True, merge=True)
    m = map_landmarks_robust(poses, scans, R, o)
    assert m.n_landmarks == 2
    assert lmlib.difference_d2(m.means[0], m.covs[0], m.means[1], m.covs[1]) < o.merge_gate


def test_merge_removes_the_lesson_worlds_duplicates():
    w = lmlib.simulate_lesson_world()
    r = map_metrics(map_landmarks_robust(w.poses, w.measurements, w.R,
                                         MapperOptions(merge=True)), w)
    assert r.n_duplicates == 0 and r.n_landmarks == 4


# ---------------------------------------------------------------- the targets

def test_target_lesson_world_exactly_the_four_observable_landmarks():
    w = lmlib.simulate_lesson_world()
    lesson = map_metrics(lmlib.map_landmarks(w.poses, w.measurements, w.R), w)
    assert lesson.n_landmarks == 7  # the lab's printed result: 4 real + 3 duplicates
    r = map_metrics(map_landmarks_robust(w.poses, w.measurements, w.R, ROBUST), w)
    assert r.n_observable == 4 and r.n_landmarks == 4 and r.n_found == 4
    assert r.n_wrong == 0 and r.n_duplicates == 0


@pytest.fixture(scope="module")
def dense_world():
    return lmlib.make_world(1000, 0.05, seed=0)


@pytest.mark.timeout(60)
def test_target_dense_world(dense_world):
    w = dense_world
    r = map_metrics(map_landmarks_robust(w.poses, w.measurements, w.R, ROBUST), w)
    o = map_metrics(oracle_map(w), w)
    assert r.wrong_rate < 0.01
    assert r.n_duplicates < 0.01 * r.n_observable
    assert r.mean_error <= 1.2 * o.mean_error
    assert r.n_missing <= 0.01 * r.n_observable


def test_target_no_worse_than_the_lesson_on_a_sparse_world():
    w = lmlib.make_world(200, 0.01, seed=1)
    lesson = map_metrics(lmlib.map_landmarks(w.poses, w.measurements, w.R), w)
    r = map_metrics(map_landmarks_robust(w.poses, w.measurements, w.R, ROBUST), w)
    assert r.wrong_rate <= lesson.wrong_rate
    assert r.n_duplicates <= lesson.n_duplicates
    assert r.n_missing <= lesson.n_missing
    assert r.mean_error <= lesson.mean_error
    assert r.p95_error <= lesson.p95_error


# ---------------------------------------------------------------- bad input

@pytest.mark.parametrize("kwargs, name", [
    ({"gate": -1.0}, "options.gate"), ({"sigma0": 0}, "options.sigma0"),
    ({"association": "greedy"}, "options.association"),
    ({"confirm_hits": 0}, "options.confirm_hits"),
    ({"confirm_chances": 2.5}, "options.confirm_chances"),
    ({"confirm_hits": 6, "confirm_chances": 5}, "options.confirm_hits"),
    ({"merge_gate": float("nan")}, "options.merge_gate"),
    ({"fov": 7.0}, "options.fov"), ({"max_range": "8"}, "options.max_range"),
    ({"jcbb_confidence": 1.0}, "options.jcbb_confidence"),
    ({"merge": "yes"}, "options.merge"),
])
def test_bad_options_raise_naming_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name.replace(".", r"\.")):
        MapperOptions(**kwargs)


def test_bad_arguments_raise_naming_the_argument():
    pose, scan = np.zeros((1, 3)), [np.array([[5.0, 0.0]])]
    with pytest.raises(ValueError, match="options"):
        map_landmarks_robust(pose, scan, R, options={"merge": True})
    with pytest.raises(ValueError, match="R"):
        map_landmarks_robust(pose, scan, -R)
    with pytest.raises(ValueError, match="poses"):
        map_landmarks_robust(np.zeros((1, 2)), scan, R)
    with pytest.raises(ValueError, match="measurements"):
        map_landmarks_robust(pose, [np.array([[-5.0, 0.0]])], R, ROBUST)


def test_describe_names_the_switches():
    assert MapperOptions().describe() == "lesson"
    assert ROBUST.describe() == "assignment+jacobian_init+tentative+merge"


# ---------------------------------------------------------------- the comparison table

def test_committed_comparison_table_is_current(tmp_path):
    """The lesson-world rows of benchmarks/compare_mappers.json match a fresh run."""
    import importlib.util
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("compare_mappers",
                                                  root / "tools" / "compare_mappers.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    tool.main(["--quick", "--out", str(tmp_path / "cmp.json")])
    fresh = json.loads((tmp_path / "cmp.json").read_text())
    committed = json.loads((root / "benchmarks" / "compare_mappers.json").read_text())
    assert committed["scenarios"]["lesson"] == fresh["scenarios"]["lesson"]
    assert committed["mappers"] == fresh["mappers"]
    assert set(committed["scenarios"]) == {"lesson", "sparse", "dense", "dense+clutter+missed"}
