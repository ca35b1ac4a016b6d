"""Tests of lmlib.robust: each option on a case built so that it must (or must not) matter,
the defaults against the lesson's mapper, and the issue's targets on seeded worlds."""

import itertools
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

import lmlib
import lmlib.data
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

def test_defaults_are_the_lesson_settings():
    o = MapperOptions()
    assert o.gate == lmlib.LESSON_GATE and o.sigma0 == lmlib.LESSON_SIGMA0
    assert o.max_range is None and o.fov is None  # not given: the lesson's sensor for a matrix R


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


@pytest.mark.parametrize("options", [
    ROBUST, replace(ROBUST, association="jcbb"),
    MapperOptions(merge=True, tentative=True, prune_sigma=0.5),
    MapperOptions(association="assignment", merge=True, gate=20.0, sigma0=3.0),
], ids=["robust", "robust-jcbb", "sigma0-merge-prune", "wide"])
def test_the_index_loses_nothing(monkeypatch, options):
    # The grid index, the proven gate radius and the merge radius only skip landmarks that
    # cannot matter: with every live landmark as a candidate the map is the same, bit for bit.
    w = lmlib.make_world(120, 0.05, seed=13, detection_prob=0.85, clutter_rate=1.0)
    got = map_landmarks_robust(w.poses, w.measurements, w.R, options)

    def everything(self, x, y, radius):
        ids = np.arange(self.n)
        return ids[self.status[ids] != -1]
    monkeypatch.setattr(lmlib.robust._State, "near", everything)
    ref = map_landmarks_robust(w.poses, w.measurements, w.R, options)
    assert np.array_equal(got.means, ref.means) and np.array_equal(got.covs, ref.covs)
    assert np.array_equal(got.counts, ref.counts)
    assert all(np.array_equal(a, b) for a, b in zip(got.associations, ref.associations))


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


def jcbb_table(rng, m, c, scale):
    """A random d^2 table; a third of the tables have exact zeros and repeated values
    (exact measurements and symmetric layouts give both)."""
    d2 = rng.exponential(scale * 5.0, (m, c))
    if rng.random() < 1 / 3:
        d2 = np.round(d2 / 2.0) * 2.0
    return d2


@pytest.mark.parametrize("scale", [0.3, 1.0, 2.0, 5.0])
@pytest.mark.parametrize("confidence", [0.95, 0.99])
def test_jcbb_is_the_joint_compatibility_optimum(scale, confidence):
    # Against enumeration of every one-to-one pairing, on 50 seeded tables per setting
    # (400 in all): the most pairings, then the least joint d^2.
    rng = np.random.default_rng(int(100 * scale) + int(1000 * confidence))
    for _ in range(50):
        m, c = rng.integers(1, 6), rng.integers(1, 6)
        d2 = jcbb_table(rng, m, c, scale)
        pick = _jcbb(d2, 9.21, confidence)
        paired = pick[pick >= 0]
        assert len(set(paired.tolist())) == len(paired)
        assert all(d2[j, i] <= 9.21 for j, i in enumerate(pick) if i >= 0)
        total = sum(d2[j, i] for j, i in enumerate(pick) if i >= 0)
        k, best_total = brute_force_jcbb(d2, 9.21, confidence)
        assert len(paired) == k
        assert total == pytest.approx(best_total, rel=1e-12, abs=1e-12)
        if k:
            assert total <= stats.chi2.ppf(confidence, 2 * k)


def all_partial_matchings(m, c):
    """Every one-to-one pairing of rows 0..m-1 with columns 0..c-1 (as column-per-row lists)."""
    def rec(j, used):
        if j == m:
            yield []
            return
        for tail in rec(j + 1, used):
            yield [-1] + tail
        for i in range(c):
            if i not in used:
                for tail in rec(j + 1, used | {i}):
                    yield [i] + tail
    return rec(0, frozenset())


def test_jcbb_is_exact_where_a_node_limited_search_was_not():
    # 7 returns, 7 landmarks, every pairing inside the gate: about 130 000 partial
    # pairings, more than the 20 000 nodes after which the old branch and bound
    # stopped and returned the best pairing found so far.
    rng = np.random.default_rng(3)
    d2 = rng.uniform(0.5, 9.0, (7, 7))
    limits = stats.chi2.ppf(0.99, 2 * np.arange(8).clip(min=1))
    best = (0, 0.0)
    for cols in all_partial_matchings(7, 7):
        k = sum(x >= 0 for x in cols)
        total = sum(d2[j, x] for j, x in enumerate(cols) if x >= 0)
        if k and total > limits[k]:
            continue
        if k > best[0] or (k == best[0] and total < best[1]):
            best = (k, total)
    pick = _jcbb(d2, 9.21, 0.99)
    assert (pick >= 0).sum() == best[0]
    assert sum(d2[j, i] for j, i in enumerate(pick) if i >= 0) == pytest.approx(best[1])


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


TENT = MapperOptions(tentative=True, confirm_hits=3, confirm_chances=5, jacobian_init=True)
# The lesson's initial covariance sigma0^2 I: the "in view" test must count misses with it
# too (its margin once needed r > 4.52 m and r <= 3.48 m at once, so no miss ever counted).
TENT_SIGMA0 = replace(TENT, jacobian_init=False)


@pytest.mark.parametrize("options", [TENT, TENT_SIGMA0], ids=["jacobian", "sigma0"])
@pytest.mark.parametrize("pattern, kept", [
    ([1, 1, 1], True),              # 3 of 3
    ([1, 0, 1, 0, 1], True),        # 3 of 5
    ([1, 0, 0, 1, 0, 1], False),    # only 2 in its 5 chances, pruned before the 3rd
    ([1, 0, 0, 0, 0, 0, 0], False),
    ([1, 1], False),                # still tentative when the run ends
    ([1, 1, 1] + [0] * 60, True),   # confirmed, then missed 60 times: never pruned
])
def test_m_of_n_confirmation(pattern, kept, options):
    poses, scans = detection_run(pattern)
    m = map_landmarks_robust(poses, scans, R, options)
    assert m.n_landmarks == (1 if kept else 0)
    seen = np.concatenate([a for a in m.associations if len(a)])
    assert np.all(seen == (0 if kept else -1))
    # without the option every pattern keeps the landmark
    assert map_landmarks_robust(poses, scans, R, replace(options, tentative=False)).n_landmarks == 1


def test_a_miss_is_charged_under_the_default_initialisation():
    # Seen once at 5 m, then 4 scans facing it without a detection: 5 chances, 1 hit.
    poses, scans = detection_run([1, 0, 0, 0, 0, 1, 1, 1])
    m = map_landmarks_robust(poses, scans, R, TENT_SIGMA0)
    # the first landmark is pruned after scan 4; the one born at scan 5 is confirmed
    assert m.n_landmarks == 1
    assert m.associations[0].tolist() == [-1] and m.associations[5].tolist() == [0]


@pytest.mark.parametrize("where, counted", [
    ((5.0, 0.0), True), ((7.3, 0.0), True),     # inside the range by more than 0.64 m
    ((7.5, 0.0), False), ((8.5, 0.0), False),   # too close to the range limit, or beyond
    (("bearing", 60.0), True), (("bearing", 63.0), False),  # 70 deg - 8.5 deg margin
    ((0.3, 0.0), False),                        # on top of the sensor
])
def test_the_view_test_margin(where, counted):
    # One sighting, then one scan without detection: does that scan count as a chance?
    # With confirm_chances = 2 and 2 hits needed, a counted miss prunes at once.
    if where[0] == "bearing":
        a = np.deg2rad(where[1])
        point = 5.0 * np.array([np.cos(a), np.sin(a)])
    else:
        point = np.array(where)
    pose = np.zeros(3)
    first = np.array([[np.hypot(*point), np.arctan2(point[1], point[0])]])
    opts = replace(TENT_SIGMA0, confirm_hits=2, confirm_chances=2)
    scans = [first, np.zeros((0, 2)), first]
    m = map_landmarks_robust(np.tile(pose, (3, 1)), scans, R, opts)
    assert m.associations[0].tolist() == ([-1] if counted else [0])


def test_scans_that_cannot_see_the_landmark_are_not_chances():
    # Seen once, then 8 scans facing away, then seen twice: 3 hits in 3 chances.
    pattern = [1] + [0] * 8 + [1, 1]
    for options in (TENT, TENT_SIGMA0):
        poses, scans = detection_run(pattern, facing_away=set(range(1, 9)))
        m = map_landmarks_robust(poses, scans, R, options)
        assert m.n_landmarks == 1 and m.associations[0].tolist() == [0]
        # The same misses while facing it use up its chances: pruned at scan 4; the one
        # born again at scan 9 has only 2 hits when the run ends.
        poses, scans = detection_run(pattern)
        assert map_landmarks_robust(poses, scans, R, options).n_landmarks == 0


def test_tentative_prunes_clutter_and_keeps_real_landmarks_despite_misses():
    # (With sigma0 = 1.5 m instead, a tentative false alarm's gate is about 65 m^2 wide and
    # at 2 false alarms per scan it catches others that confirm it: the propagated
    # covariance is what makes the M-of-N rule selective, as chapter 12's table shows.)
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


def test_clutter_alone_is_pruned_under_the_default_initialisation():
    # A static robot that sees nothing but a false alarm every 6th scan, never twice in the
    # same place: each one must be pruned after its 5 chances, with sigma0 = 1.5 m as with
    # G_z R G_z^T.  (False alarms closer in time than N scans can fall in each other's gate,
    # which with sigma0 covers most of the view.)
    rng = np.random.default_rng(21)
    K = 60
    poses = np.zeros((K, 3))
    scans = [np.array([[rng.uniform(2.0, 7.0), rng.uniform(-1.0, 1.0)]]) if k % 6 == 0
             else np.zeros((0, 2)) for k in range(K)]
    assert map_landmarks_robust(poses, scans, R).n_landmarks >= 5  # the lesson keeps them
    for options in (TENT, TENT_SIGMA0):
        for association in ("nearest", "assignment"):
            m = map_landmarks_robust(poses, scans, R, replace(options, association=association))
            assert m.n_landmarks == 0
            assert all(np.all(a == -1) for a in m.associations)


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


def test_merge_never_fuses_distinct_landmarks_through_a_fresh_sigma0_covariance():
    # Exact measurements of A = (5, 0) five times and then of B = (5, 2.5) three times, from
    # the origin.  B's first estimate carries sigma0^2 I, so A and B are at d^2 = 2.8, far
    # inside the merge gate of 13.8; they were fused into one landmark.
    pose = np.zeros(3)
    A, B = np.array([5.0, 0.0]), np.array([5.0, 2.5])
    scans = [exact_scan(pose, A)] * 5 + [exact_scan(pose, B)] * 3
    poses = np.tile(pose, (8, 1))
    fresh_B = (lmlib.range_bearing(pose, B), 1.5**2 * np.eye(2))
    A_after_5 = map_landmarks_robust(poses[:5], scans[:5], R)
    d2 = lmlib.difference_d2(A_after_5.means[0], A_after_5.covs[0],
                             lmlib.inverse_range_bearing(pose, fresh_B[0]), fresh_B[1])
    assert d2 < MapperOptions().merge_gate
    for options in (MapperOptions(merge=True), MapperOptions(merge=True, jacobian_init=True),
                    ROBUST):
        m = map_landmarks_robust(poses, scans, R, options)
        assert m.n_landmarks == 2, options.describe()
        np.testing.assert_allclose(m.means, [A, B], atol=1e-9)
        assert [a.tolist() for a in m.associations] == [[0]] * 5 + [[1]] * 3


def test_merge_alone_keeps_duplicates_seen_once():
    # The lesson's world: its duplicates were seen 1, 6 and 1 times.  A duplicate seen once
    # still carries sigma0^2 I and is not merged (its covariance says nothing about its
    # error); the one seen 6 times is.  With the propagated covariance all three merge.
    w = lmlib.simulate_lesson_world()
    alone = map_landmarks_robust(w.poses, w.measurements, w.R, MapperOptions(merge=True))
    r = map_metrics(alone, w)
    assert r.n_landmarks == 6 and r.n_duplicates == 2
    labels = landmark_labels(alone, w)
    counts = {t: sorted(alone.counts[labels == t].tolist()) for t in set(labels.tolist())}
    assert sorted(c[0] for c in counts.values() if len(c) > 1) == [1, 1]
    r = map_metrics(map_landmarks_robust(w.poses, w.measurements, w.R,
                                         MapperOptions(merge=True, jacobian_init=True)), w)
    assert r.n_duplicates == 0 and r.n_landmarks == 4


# ---------------------------------------------------------------- pruning by uncertainty

def test_prune_sigma_removes_a_landmark_that_stays_uncertain():
    # Seen once (covariance sigma0^2 I, sigma = 1.5 m), then in view and missed: after
    # N = 5 chances (the first sighting is the first) its uncertainty has not come down,
    # so it is pruned.  Seen twice, its
    # sigma is about 0.15 m and it stays; facing away, no scan is a chance and it stays.
    o = MapperOptions(prune_sigma=0.5)
    poses, scans = detection_run([1, 0, 0, 0, 0, 0])
    assert map_landmarks_robust(poses, scans, R, o).n_landmarks == 0
    assert map_landmarks_robust(poses[:4], scans[:4], R, o).n_landmarks == 1  # 4 chances
    poses, scans = detection_run([1, 1] + [0] * 10)
    assert map_landmarks_robust(poses, scans, R, o).n_landmarks == 1
    poses, scans = detection_run([1] + [0] * 10, facing_away=set(range(1, 11)))
    assert map_landmarks_robust(poses, scans, R, o).n_landmarks == 1
    # the threshold is on the standard deviation: 1.5 m is not above 1.5 m
    poses, scans = detection_run([1, 0, 0, 0, 0, 0])
    assert map_landmarks_robust(poses, scans, R, replace(o, prune_sigma=1.5)).n_landmarks == 1


def test_prune_sigma_removes_only_never_improved_landmarks():
    # With the lesson's mapper on a world with clutter, the pruned landmarks are false
    # alarms that nothing ever updated: no real landmark is lost, and what goes is clutter.
    # (Most of the lesson's clutter landmarks absorbed a second return in their wide gate,
    # their uncertainty came down, and this rule keeps them: tentative landmarks are the
    # remedy for those.)
    w = lmlib.make_world(150, 0.01, seed=12, detection_prob=0.9, clutter_rate=0.5)
    lesson = map_metrics(map_landmarks_robust(w.poses, w.measurements, w.R), w)
    m = map_landmarks_robust(w.poses, w.measurements, w.R, MapperOptions(prune_sigma=0.5))
    pruned = map_metrics(m, w)
    assert pruned.n_found == lesson.n_found == lesson.n_observable
    assert pruned.n_duplicates == lesson.n_duplicates
    removed = lesson.n_landmarks - pruned.n_landmarks
    assert removed >= 10 and removed == lesson.n_clutter_landmarks - pruned.n_clutter_landmarks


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
    ({"confirm_hits": 6, "confirm_chances": 5}, "options.confirm_hits"),
    ({"merge_gate": float("nan")}, "options.merge_gate"),
    ({"fov": 7.0}, "options.fov"), ({"max_range": -8.0}, "options.max_range"),
    ({"jcbb_confidence": 1.0}, "options.jcbb_confidence"),
    ({"prune_sigma": 0.0}, "options.prune_sigma"),
])
def test_bad_options_raise_naming_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name.replace(".", r"\.")):
        MapperOptions(**kwargs)


@pytest.mark.parametrize("kwargs, name", [
    ({"confirm_chances": 2.5}, "options.confirm_chances"),
    ({"max_range": "8"}, "options.max_range"), ({"gate": None}, "options.gate"),
    ({"merge": "yes"}, "options.merge"), ({"tentative": 1}, "options.tentative"),
    ({"association": 2}, "options.association"), ({"prune_sigma": "0.5"}, "options.prune_sigma"),
    ({"jcbb_confidence": True}, "options.jcbb_confidence"), ({"sigma0": True}, "options.sigma0"),
])
def test_options_of_the_wrong_type_raise_type_error(kwargs, name):
    with pytest.raises(TypeError, match=name.replace(".", r"\.")):
        MapperOptions(**kwargs)


def test_bad_arguments_raise_naming_the_argument():
    pose, scan = np.zeros((1, 3)), [np.array([[5.0, 0.0]])]
    with pytest.raises(TypeError, match="options"):
        map_landmarks_robust(pose, scan, R, options={"merge": True})
    with pytest.raises(ValueError, match="R"):
        map_landmarks_robust(pose, scan, -R)
    with pytest.raises(ValueError, match="poses"):
        map_landmarks_robust(np.zeros((1, 2)), scan, R)
    with pytest.raises(ValueError, match="measurements"):
        map_landmarks_robust(pose, [np.array([[-5.0, 0.0]])], R, ROBUST)


@pytest.mark.parametrize("extra", [dict(gate=9.21), dict(sigma0=1.5), dict(gate=5.0),
                                   dict(method="scan")])
def test_map_landmarks_rejects_settings_given_twice(extra):
    # An explicit gate equal to the default used to pass and be silently replaced by
    # options.gate; every explicit setting next to options is now an error.
    pose, scan = np.zeros((1, 3)), [np.array([[5.0, 0.0]])]
    with pytest.raises(ValueError, match="options"):
        lmlib.map_landmarks(pose, scan, R, options=MapperOptions(gate=5.0), **extra)
    m = lmlib.map_landmarks(pose, scan, R, options=MapperOptions(gate=5.0))
    assert m.n_landmarks == 1


def test_describe_names_the_switches():
    assert MapperOptions().describe() == "lesson"
    assert ROBUST.describe() == "assignment+jacobian_init+tentative+merge"
    assert MapperOptions(prune_sigma=0.5).describe() == "prune_sigma=0.5"


# ---------------------------------------------------------------- the comparison table

def test_committed_comparison_table_is_current(tmp_path):
    """The lesson-world rows of the committed table (lmlib/data) match a fresh run."""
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
    committed = lmlib.data.load_json("compare_mappers.json")
    assert committed["scenarios"]["lesson"] == fresh["scenarios"]["lesson"]
    # Options added since the table was written appear in fresh runs at their defaults
    # (None or False: off), which do not change a run; a sensor not given (None) is the
    # lesson's, which the table records as numbers.
    sensor = {"max_range": lmlib.LESSON_MAX_RANGE, "fov": float(lmlib.LESSON_FOV)}
    for name, opts in fresh["mappers"].items():
        if opts is not None:
            added = {k: v for k, v in opts.items() if k not in (committed["mappers"][name] or {})}
            assert all(v in (None, False) for v in added.values()), added
            fresh["mappers"][name] = {k: (sensor[k] if k in sensor and v is None else v)
                                      for k, v in opts.items() if k not in added}
    assert committed["mappers"] == fresh["mappers"]
    assert set(committed["scenarios"]) == {"lesson", "sparse", "dense", "dense+clutter+missed"}


# ---------------------------------------------------------------- real sensors (issue 23)

from lmlib.calibration import map_nees, median_band  # noqa: E402
from lmlib.noise import RangeDependentNoise, TabulatedNoise  # noqa: E402
from lmlib.realistic import make_realistic_world  # noqa: E402
from lmlib.robust import inflation_factor, sensor_options  # noqa: E402

WHITE = np.diag([0.1**2, 0.01**2])


@pytest.mark.parametrize("options", [MapperOptions(), ROBUST, replace(ROBUST, association="jcbb")],
                         ids=["lesson", "robust", "jcbb"])
def test_a_constant_noise_model_gives_the_matrix_map(options):
    # a model whose R is LESSON_R at every range: the same numbers through the model path
    model = RangeDependentNoise(SIGMA_R, 0.0, np.deg2rad(2.0), 0.0)
    w = lmlib.make_world(150, 0.05, seed=6, detection_prob=0.8, clutter_rate=1.5)
    ref = map_landmarks_robust(w.poses, w.measurements, w.R, options)
    got = map_landmarks_robust(w.poses, w.measurements, model, options,
                               max_range=w.max_range, fov=w.fov)
    assert same_map(got, ref)


def test_a_range_dependent_model_is_used_per_measurement():
    # one landmark seen from 1 m and from 6 m: with sigma_r growing 10x, the far sighting
    # must weigh less, so the estimate stays near the near sighting's point
    model = TabulatedNoise([1.0, 6.0], [0.02, 0.2], [0.01, 0.01])
    m = np.array([7.0, 0.0])
    poses = np.array([[6.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    scans = [np.array([[1.0 + 0.01, 0.0]]), np.array([[6.0 - 0.3, 0.0]])]
    got = map_landmarks_robust(poses, scans, model, MapperOptions(jacobian_init=True, gate=50.0))
    # inverse-variance weights by hand: x = (7.01 / 0.02^2 + 6.7 / 0.2^2) / (1/0.02^2 + 1/0.2^2)
    x = (7.01 / 0.02**2 + 6.7 / 0.2**2) / (1 / 0.02**2 + 1 / 0.2**2)
    assert got.n_landmarks == 1 and got.means[0, 0] == pytest.approx(x, abs=1e-3)
    assert abs(got.means[0, 0] - m[0]) < 0.02


def test_a_noise_model_needs_the_sensor_when_chances_are_counted():
    model = RangeDependentNoise(0.05, 0.02, 0.01, 0.0)
    w = lmlib.make_world(30, 0.05, seed=1)
    with pytest.raises(ValueError, match="max_range and fov"):
        map_landmarks_robust(w.poses, w.measurements, model, ROBUST)
    # given explicitly, or through sensor_options, it runs
    map_landmarks_robust(w.poses, w.measurements, model, ROBUST, max_range=8.0, fov=2.4)
    map_landmarks_robust(w.poses, w.measurements, model, sensor_options(model, 2.4, 8.0))
    # without chances to count there is nothing to guess
    map_landmarks_robust(w.poses, w.measurements, model, MapperOptions(association="assignment"))


def test_the_runs_field_of_view_counts_the_chances():
    # A landmark at bearing 30 deg, seen at scans 0 and 4 only.  Through the lesson's 140 deg
    # the sensor could have seen it in scans 1-3: 1 hit in 3 chances fails 2-of-3.  Through a
    # 68 deg camera 30 deg lies outside +-34 deg less the 3-sigma margin of 8.5 deg, so those
    # scans are no chances, and the second sighting confirms it.
    pose = np.zeros(3)
    z = exact_scan(pose, [4.0 * np.cos(np.radians(30)), 4.0 * np.sin(np.radians(30))])
    scans = [z, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), z]
    opts = MapperOptions(tentative=True, confirm_hits=2, confirm_chances=3, jacobian_init=True)
    poses = np.tile(pose, (5, 1))
    assert map_landmarks_robust(poses, scans, R, opts).n_landmarks == 0
    assert map_landmarks_robust(poses, scans, R, opts, fov=np.radians(68)).n_landmarks == 1
    assert map_landmarks_robust(poses, scans, R, replace(opts, fov=np.radians(68))).n_landmarks == 1


def test_inflation_factor_against_the_double_sum():
    # n_eff(n) = n^2 / sum_ij rho^|i-j| (the variance of a mean of n AR(1) values), by brute force
    def n_eff(rho, n):
        i = np.arange(n)
        return n * n / np.sum(rho ** np.abs(i[:, None] - i[None])) if n else 0.0

    for rho in (0.0, 0.7, 0.95):
        for n in (1, 2, 3, 10, 60):
            expected = 1 / (n_eff(rho, n) - n_eff(rho, n - 1))
            assert inflation_factor(rho, n) == pytest.approx(expected, rel=1e-9)
    assert inflation_factor(0.95, 2) == pytest.approx(39.0)
    assert inflation_factor(0.95, 5000) == pytest.approx(39.0, rel=0.02)


def test_the_correlation_safeguard_brings_nees_back_inside_its_band():
    # AR(1) errors (0.95 range, 0.7 bearing), Gaussian, lone landmarks, no walkers: only the
    # correlation is wrong in the EKF's model.  Median NEES of the primaries of two runs.
    nees = {"off": [], "on": []}
    for seed in (22, 23):
        w = make_realistic_world(seed, n_scans=2500, clusters=(1,) * 12, noise=WHITE,
                                 tail_probability=0.0, n_walkers=0)
        base = sensor_options(WHITE, w.fov, w.max_range)
        for name, opts in (("off", base), ("on", replace(base, error_correlation=w.rho))):
            nees[name].extend(map_nees(map_landmarks_robust(w.poses, w.measurements, WHITE, opts), w))
    lo, hi = median_band(len(nees["on"]))
    assert np.median(nees["off"]) > hi        # overconfident without it
    assert lo <= np.median(nees["on"]) <= hi  # consistent with it


def test_walkers_cannot_confirm_with_the_static_check():
    # six walkers at 0.5 m/s; white noise and lone landmarks so that only the walkers matter
    w = make_realistic_world(31, n_scans=2500, clusters=(1,) * 12, noise=WHITE,
                             tail_probability=0.0, rho=(0.0, 0.0), n_walkers=6)
    recipe = sensor_options(WHITE, w.fov, w.max_range)
    runs = {name: map_metrics(map_landmarks_robust(w.poses, w.measurements, WHITE, o), w)
            for name, o in (("m_of_n", replace(recipe, confirm_span=None)), ("span", recipe))}
    assert runs["m_of_n"].n_clutter_landmarks >= 3   # re-seen from nearby poses: confirmed
    assert runs["span"].n_clutter_landmarks == 0
    assert runs["span"].n_found == runs["m_of_n"].n_found == 12


def test_prune_unseen_removes_a_ghost_and_keeps_the_landmark():
    # a ghost B seen 4 times, then the landmark A seen 30 times while B, in view, is missed
    pose = np.zeros(3)
    A, B = [4.0, 0.0], [4.0, 0.6]
    scans = [exact_scan(pose, B)] * 4 + [exact_scan(pose, A)] * 30
    poses = np.tile(pose, (len(scans), 1))
    opts = MapperOptions(tentative=True, jacobian_init=True, confirm_hits=3, confirm_chances=5)
    kept = map_landmarks_robust(poses, scans, R, opts)
    pruned = map_landmarks_robust(poses, scans, R, replace(opts, prune_unseen=True))
    assert kept.n_landmarks == 2
    assert pruned.n_landmarks == 1 and np.allclose(pruned.means[0], A, atol=1e-6)
    # B's four measurements are now rejected, A's are in the map
    assert all(a[0] == -1 for a in pruned.associations[:4])
    assert all(a[0] == 0 for a in pruned.associations[4:])


def test_sensor_options_is_the_recipe():
    model = RangeDependentNoise(0.05, 0.02, 0.01, 0.0)
    o = sensor_options(model, np.radians(68), 6.0, error_correlation=(0.95, 0.7))
    assert (o.association, o.jacobian_init, o.tentative, o.merge, o.prune_unseen) == (
        "assignment", True, True, True, True)
    assert o.fov == pytest.approx(np.radians(68)) and o.max_range == 6.0
    assert o.error_correlation == (0.95, 0.7) and o.confirm_span >= 1
    assert sensor_options(model, 1.0, 5.0).error_correlation is None
    with pytest.raises(ValueError, match="fov"):
        sensor_options(model, 0.0, 5.0)
    with pytest.raises(ValueError, match="NoiseModel"):
        sensor_options("bad", 1.0, 5.0)
    with pytest.raises(ValueError, match="error_correlation"):
        MapperOptions(error_correlation=(1.0, 0.2))
    with pytest.raises(ValueError, match="confirm_span"):
        MapperOptions(confirm_span=0)


@pytest.mark.parametrize("association", ["assignment", "jcbb"])
def test_a_range_dependent_model_gates_each_row_with_its_own_R(association):
    # A landmark born at 1 m, where the model is tight (sigma_r = 2 cm); a return 20 cm off
    # it (d^2 about 50) must start a new landmark, as it would with any R of that range; with
    # the far R (30 cm) it would pass.  The d^2 table must use each row's own R.
    model = TabulatedNoise([1.0, 6.0], [0.02, 0.3], [0.01, 0.01])
    pose = np.zeros(3)
    scans = [np.array([[1.0, 0.0]]), np.array([[1.2, 0.0], [5.0, 1.0]])]
    opts = MapperOptions(jacobian_init=True, association=association)
    got = map_landmarks_robust(np.tile(pose, (2, 1)), scans, model, opts)
    assert got.n_landmarks == 3 and got.associations[1][0] == 1
    far = map_landmarks_robust(np.tile(pose, (2, 1)), scans, model.covariance([6.0, 0.0]), opts)
    assert far.n_landmarks == 2 and far.associations[1][0] == 0


def test_the_static_check_rejects_an_object_that_creeps_away():
    # An object receding 6 cm a scan (0.6 sigma_r) from a still robot: re-associated for
    # nine scans, so M-of-N confirms it (and the track it restarts when the gate finally
    # loses it); 9 scans after its birth it is 0.54 m (d^2 about 14 against the birth
    # estimate) from where it was born, and the static check rejects it.  A still landmark
    # beside it is confirmed.
    R_ = np.diag([0.1**2, 0.01**2])
    pose = np.zeros(3)
    creep = [exact_scan(pose, [3.0 + 0.06 * k, 0.0]) for k in range(15)]
    still = [exact_scan(pose, [3.0, 1.5]) for _ in range(15)]
    poses = np.tile(pose, (15, 1))
    opts = MapperOptions(tentative=True, jacobian_init=True, confirm_span=9)
    no_check = replace(opts, confirm_span=None)
    assert map_landmarks_robust(poses, creep, R_, no_check).n_landmarks >= 1
    assert map_landmarks_robust(poses, creep, R_, opts).n_landmarks == 0
    m = map_landmarks_robust(poses, still, R_, opts)
    assert m.n_landmarks == 1 and np.allclose(m.means[0], [3.0, 1.5], atol=1e-9)
    # the creeping object was tracked: its first nine returns went to one landmark
    track = map_landmarks_robust(poses[:9], creep[:9], R_, no_check)
    assert track.n_landmarks == 1 and track.counts[0] == 9
