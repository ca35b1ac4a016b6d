"""Tests of lmlib.metrics on hand-made worlds and maps whose scores are worked out by hand."""

import numpy as np
import pytest

import lmlib
from lmlib.mapper import LandmarkMap
from lmlib.metrics import landmark_labels, map_metrics, oracle_map

L = np.array([[5.0, 0.0], [0.0, 5.0], [10.0, 10.0]])


def hand_world(ids):
    """A World with the given true ids per scan; poses and measurements are placeholders."""
    K = len(ids)
    meas = [np.tile([3.0, 0.1], (len(i), 1)) for i in ids]
    return lmlib.World(np.zeros((K, 3)), L.copy(), meas, [np.array(i, np.int64) for i in ids],
                       lmlib.LESSON_R.copy(), 8.0, np.deg2rad(140.0))


def hand_map(means, covs, assoc):
    assoc = [np.array(a, np.int64) for a in assoc]
    n = len(means)
    flat = np.concatenate(assoc)
    counts = np.bincount(flat[flat >= 0], minlength=n)
    return LandmarkMap(np.array(means, float), np.array(covs, float), counts, assoc)


# scan by scan: the true id of each measurement, and the estimated landmark it went to
IDS = [[0, 1, -1], [0, 1, -1], [0, 0, -1], [2, -1]]
ASSOC = [[0, 3, 2], [0, 0, 2], [0, 1, 3], [-1, -1]]
# e0: true 0 x3 + true 1 x1 -> label 0 (one wrong); e1: true 0 x1 -> duplicate of 0;
# e2: clutter x2 -> clutter landmark; e3: true 1 x1 + clutter x1 -> tie, goes to 1.
MEANS = [L[0] + [0.3, 0.4], L[0] + [1.0, 0.0], [20.0, 20.0], L[1] + [0.0, -0.2]]
COVS = [0.01 * np.eye(2), np.eye(2), np.eye(2), np.diag([0.04, 0.01])]


def test_labels_by_majority_with_ties_to_the_true_landmark():
    w, m = hand_world(IDS), hand_map(MEANS, COVS, ASSOC)
    assert landmark_labels(m, w).tolist() == [0, 0, -1, 1]


def test_ties_between_true_landmarks_go_to_the_smaller_id_and_empty_landmarks_are_minus_two():
    w = hand_world([[1, 0]])
    m = hand_map([[0, 0], [1, 1]], [np.eye(2)] * 2, [[0, 0]])
    assert landmark_labels(m, w).tolist() == [0, -2]


def test_hand_made_counts():
    r = map_metrics(hand_map(MEANS, COVS, ASSOC), hand_world(IDS))
    assert (r.n_observable, r.n_landmarks, r.n_found, r.n_missing) == (3, 4, 2, 1)
    assert (r.n_duplicates, r.n_clutter_landmarks) == (1, 1)
    assert (r.n_real_measurements, r.n_wrong, r.n_rejected) == (7, 1, 1)
    assert r.wrong_rate == pytest.approx(1 / 7)
    assert (r.n_clutter_measurements, r.n_clutter_absorbed, r.n_clutter_in_real) == (4, 3, 1)
    assert r.duplicate_rate == pytest.approx(1 / 3)


def test_hand_made_errors_and_nees():
    r = map_metrics(hand_map(MEANS, COVS, ASSOC), hand_world(IDS))
    # primaries: e0 (error (0.3, 0.4), 0.5 m) and e3 (error (0, -0.2), 0.2 m)
    assert r.mean_error == pytest.approx(0.35)
    assert r.p95_error == pytest.approx(0.2 + 0.95 * 0.3)  # linear interpolation of 2 values
    # NEES: 0.25 / 0.01 = 25 and 0.04 / 0.01 = 4
    assert r.nees == pytest.approx(14.5)
    # the average of n = 2 chi2(2) is chi2(4) / 2; chi2(4) has CDF 1 - exp(-x/2)(1 + x/2)
    lo, hi = r.nees_bounds

    def cdf(x):
        return 1 - np.exp(-x / 2) * (1 + x / 2)
    assert cdf(2 * lo) == pytest.approx(0.025, abs=1e-9)
    assert cdf(2 * hi) == pytest.approx(0.975, abs=1e-9)


def test_primary_is_the_landmark_with_most_measurements():
    # e1 now takes three measurements of landmark 0 and e0 one: e1 is the primary
    w = hand_world([[0, 0, 0, 0]])
    m = hand_map([L[0] + [0.1, 0.0], L[0] + [0.0, 0.3]], [np.eye(2)] * 2, [[0, 1, 1, 1]])
    r = map_metrics(m, w)
    assert r.n_duplicates == 1 and r.mean_error == pytest.approx(0.3)


def test_empty_map():
    w = hand_world([[0, -1]])
    r = map_metrics(LandmarkMap(np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0, np.int64),
                                [np.array([-1, -1])]), w)
    assert (r.n_landmarks, r.n_found, r.n_missing, r.n_rejected) == (0, 0, 1, 1)
    assert np.isnan(r.mean_error) and np.isnan(r.nees)


def test_oracle_on_exact_measurements_is_the_information_form_posterior():
    m_true = np.array([5.0, 3.0])
    poses = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.3]])
    R = lmlib.LESSON_R
    z = [lmlib.range_bearing(p, m_true) for p in poses]
    clutter = np.array([4.0, -0.5])
    w = lmlib.World(poses, m_true[None], [np.array([z[0], clutter]), z[1][None]],
                    [np.array([0, -1]), np.array([0])], R.copy(), 8.0, np.deg2rad(140))
    m = oracle_map(w)
    assert m.n_landmarks == 1 and m.counts.tolist() == [2]
    assert [a.tolist() for a in m.associations] == [[0, -1], [0]]
    np.testing.assert_allclose(m.means[0], m_true, atol=1e-12)

    def jac(f, x, eps=1e-6):
        return np.column_stack([(f(x + e) - f(x - e)) / (2 * eps) for e in eps * np.eye(len(x))])
    G = jac(lambda zz: lmlib.inverse_range_bearing(poses[0], zz), z[0])
    H = jac(lambda mm: lmlib.range_bearing(poses[1], mm), m_true)
    info = np.linalg.inv(G @ R @ G.T) + H.T @ np.linalg.solve(R, H)
    np.testing.assert_allclose(m.covs[0], np.linalg.inv(info), rtol=1e-6)


def test_oracle_scores_perfect_association_on_the_lesson_world():
    w = lmlib.simulate_lesson_world()
    r = map_metrics(oracle_map(w), w)
    assert (r.n_landmarks, r.n_observable, r.n_duplicates, r.n_wrong) == (4, 4, 0, 0)


def test_lesson_mapper_scores_the_labs_printed_counts():
    # The lab prints 7 landmarks for the 4 it can see, no wrong association.
    w = lmlib.simulate_lesson_world()
    r = map_metrics(lmlib.map_landmarks(w.poses, w.measurements, w.R), w)
    assert (r.n_landmarks, r.n_duplicates, r.n_wrong) == (7, 3, 0)


def test_as_dict_is_plain():
    d = map_metrics(hand_map(MEANS, COVS, ASSOC), hand_world(IDS)).as_dict()
    assert d["n_wrong"] == 1 and len(d["nees_bounds"]) == 2 and "duplicate_rate" in d


def test_bad_input_names_the_argument():
    w, m = hand_world(IDS), hand_map(MEANS, COVS, ASSOC)
    with pytest.raises(TypeError, match="world"):
        map_metrics(m, "world")
    with pytest.raises(TypeError, match="landmap"):
        map_metrics({"means": MEANS}, w)
    with pytest.raises(ValueError, match=r"landmap\.associations"):
        map_metrics(hand_map(MEANS, COVS, ASSOC[:3]), w)
    with pytest.raises(ValueError, match=r"landmap\.associations\[1\]"):
        map_metrics(hand_map(MEANS, COVS, [[0, 3, 2], [0, 0], [0, 1, 3], [-1, -1]]), w)
    bad = hand_map(MEANS, COVS, ASSOC)
    bad.associations[0][0] = 7
    with pytest.raises(ValueError, match=r"landmap\.associations"):
        map_metrics(bad, w)
    with pytest.raises(TypeError, match="world"):
        oracle_map(None)
