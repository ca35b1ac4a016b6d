"""The shared scenario and map files (lmlib.scenario): exact round trips, strict parsing.

Expected values come from files written out by hand here, not from lmlib's output.
"""

from __future__ import annotations

import numpy as np
import pytest

import lmlib
from lmlib.scenario import (
    Scenario,
    compare_maps,
    map_from_csv,
    map_to_csv,
    read_map,
    read_scenario,
    run_scenario,
    scenario_from_csv,
    scenario_from_world,
    scenario_to_csv,
    write_map,
    write_scenario,
)

HAND_SCENARIO = """\
# two scans, the second empty, the third with two measurements
format,lmlib-scenario,1
R,0.0225,0,0,0.001
gate,9.21
sigma0,1.5
pose,0,0,0,0
pose,1,1,0,0.5
pose,2,2,0,1e-1
z,0,5,0.25,0
z,2,4.5,-0.1,0
z,2,3,0.7,-1
"""


def test_a_hand_written_scenario_reads_as_written():
    sc = scenario_from_csv(HAND_SCENARIO)
    np.testing.assert_array_equal(sc.poses, [[0, 0, 0], [1, 0, 0.5], [2, 0, 0.1]])
    assert [len(z) for z in sc.measurements] == [1, 0, 2]
    np.testing.assert_array_equal(sc.measurements[2], [[4.5, -0.1], [3.0, 0.7]])
    assert [i.tolist() for i in sc.ids] == [[0], [], [0, -1]]
    np.testing.assert_array_equal(sc.R, [[0.0225, 0.0], [0.0, 0.001]])
    assert (sc.gate, sc.sigma0, sc.n_measurements) == (9.21, 1.5, 3)


def test_the_hand_scenario_maps_as_worked_out_by_hand():
    """Scan 0 starts landmark 0 at g = (5 cos .25, 5 sin .25); scan 2's first measurement
    is 0.5 m short of it (d^2 small against sigma0 = 1.5 m): an update; the second
    points elsewhere: a new landmark at (2 + 3 cos .8, 3 sin .8)."""
    m = run_scenario(scenario_from_csv(HAND_SCENARIO))
    assert m.counts.tolist() == [2, 1]
    assert [a.tolist() for a in m.associations] == [[0], [], [0, 1]]
    np.testing.assert_allclose(m.means[1], [2 + 3 * np.cos(0.8), 3 * np.sin(0.8)], atol=1e-12)
    np.testing.assert_allclose(m.covs[1], 2.25 * np.eye(2), atol=1e-12)


def test_write_then_read_is_exact_for_the_lesson_world(tmp_path):
    w = lmlib.simulate_lesson_world(4)
    sc = scenario_from_world(w)
    write_scenario(sc, tmp_path / "s.csv")
    back = read_scenario(tmp_path / "s.csv")
    np.testing.assert_array_equal(back.poses, w.poses)
    for a, b, i, j in zip(back.measurements, w.measurements, back.ids, w.ids):
        np.testing.assert_array_equal(a, b)  # bit for bit: repr round-trips doubles
        np.testing.assert_array_equal(i, j)
    np.testing.assert_array_equal(back.R, w.R)
    assert scenario_to_csv(back) == scenario_to_csv(sc)


def test_map_round_trip_is_exact_and_lesson_counts_hold(tmp_path):
    m = run_scenario(scenario_from_world(lmlib.simulate_lesson_world(4)))
    assert m.counts.tolist() == [43, 16, 36, 1, 6, 3, 1]  # printed by the lesson's lab
    write_map(m, tmp_path / "m.csv")
    back = read_map(tmp_path / "m.csv")
    np.testing.assert_array_equal(back.means, m.means)
    np.testing.assert_array_equal(back.covs, m.covs)
    d = compare_maps(m, back)
    assert d.same_structure and d.max_mean_diff == 0.0 and d.max_cov_diff == 0.0


def test_a_hand_written_map_reads_as_written():
    text = ("format,lmlib-map,1\nscans,3\n"
            "landmark,0,1.5,-2,0.1,0.01,0.02,0.2,2\n"
            "landmark,1,0,3,1,0,0,1,1\n"
            "assoc,0,0,0\nassoc,2,0,1\nassoc,2,1,0\n")
    m = map_from_csv(text)
    np.testing.assert_array_equal(m.means, [[1.5, -2.0], [0.0, 3.0]])
    np.testing.assert_array_equal(m.covs[0], [[0.1, 0.01], [0.02, 0.2]])  # kept asymmetric
    assert m.counts.tolist() == [2, 1]
    assert [a.tolist() for a in m.associations] == [[0], [], [1, 0]]
    assert map_from_csv(map_to_csv(m)).counts.tolist() == [2, 1]


def test_a_robust_map_with_pruned_landmarks_round_trips():
    # lmlib.robust marks a measurement whose landmark was pruned with -1.
    w = lmlib.make_world(60, 0.02, seed=3, detection_prob=0.8, clutter_rate=1.0)
    m = lmlib.map_landmarks_robust(w.poses, w.measurements, w.R, lmlib.ROBUST)
    assert any(np.any(a == -1) for a in m.associations)
    back = map_from_csv(map_to_csv(m))
    assert compare_maps(m, back).agrees(0.0)
    assert all(np.array_equal(a, b) for a, b in zip(m.associations, back.associations))
    with pytest.raises(ValueError, match="-1 stands for a pruned landmark"):
        map_from_csv(map_to_csv(m).replace(",-1\n", ",-2\n", 1))


def test_compare_maps_reports_structure_and_size_of_differences():
    a = map_from_csv("format,lmlib-map,1\nscans,1\nlandmark,0,1,2,1,0,0,1,1\nassoc,0,0,0\n")
    b = map_from_csv("format,lmlib-map,1\nscans,1\nlandmark,0,1,2.5,1,0,0,1.25,1\nassoc,0,0,0\n")
    d = compare_maps(a, b)
    assert d.same_structure and d.max_mean_diff == 0.5 and d.max_cov_diff == 0.25
    assert not d.agrees(1e-9) and d.agrees(0.5)
    c = map_from_csv("format,lmlib-map,1\nscans,1\nlandmark,0,1,2,1,0,0,1,2\nassoc,0,0,0\n")
    assert not compare_maps(a, c).same_structure  # a different count
    with pytest.raises(TypeError, match="b must be a LandmarkMap"):
        compare_maps(a, "map.csv")


@pytest.mark.parametrize("edit, message", [
    (("format,lmlib-scenario,1", "format,lmlib-scenario,2"), "must start with"),
    (("gate,9.21\n", ""), "no 'gate' record"),
    (("gate,9.21", "gate,nine"), "line 4: expected a number"),
    (("sigma0,1.5", "sigma0,inf"), "finite"),
    (("pose,1,1,0,0.5", "pose,4,1,0,0.5"), "line 7: pose records must be numbered"),
    (("pose,1,1,0,0.5", "pose,1,1,0"), "needs 5 fields"),
    (("z,2,3,0.7,-1", "z,9,3,0.7,-1"), "scan index"),
    (("z,2,3,0.7,-1", "z,0,3,0.7,-1"), "non-decreasing"),
    (("z,0,5,0.25,0", "q,0,5,0.25,0"), "unknown record 'q'"),
    (("z,2,3,0.7,-1", "z,2,-3,0.7,-1"), "range"),
    (("R,0.0225,0,0,0.001", "R,0.0225,0,1,0.001"), "R must be symmetric"),
    (("gate,9.21", "gate,-1"), "gate"),
    (("z,2,3,0.7,-1", "z,2,3,0.7,-4"), "ids"),
])
def test_malformed_scenarios_are_rejected_with_a_reason(edit, message):
    old, new = edit
    assert old in HAND_SCENARIO
    with pytest.raises(ValueError, match=message):
        scenario_from_csv(HAND_SCENARIO.replace(old, new, 1))


@pytest.mark.parametrize("text, message", [
    ("format,lmlib-map,1\nlandmark,0,1,2,1,0,0,1,1\n", "no 'scans' record"),
    ("format,lmlib-map,1\nscans,1\nlandmark,1,1,2,1,0,0,1,1\n", "numbered"),
    ("format,lmlib-map,1\nscans,1\nlandmark,0,1,2,1,0,0,1,0\n", "count must be >= 1"),
    ("format,lmlib-map,1\nscans,1\nlandmark,0,1,2,1,0,0,1,1\nassoc,0,0,3\n", "map has 1"),
    ("format,lmlib-map,1\nscans,1\nlandmark,0,1,2,1,0,0,1,1\nassoc,0,1,0\n", "j = 0, 1"),
    ("format,lmlib-map,1\nscans,1\nlandmark,0,1,2,1,0,0,1\n", "needs 9 fields"),
    ("", "empty file"),
])
def test_malformed_maps_are_rejected_with_a_reason(text, message):
    with pytest.raises(ValueError, match=message):
        map_from_csv(text)


def test_scenario_validates_its_fields():
    with pytest.raises(ValueError, match="measurements must hold one scan per pose"):
        Scenario(np.zeros((2, 3)), [np.zeros((0, 2))], None, lmlib.LESSON_R)
    sc = Scenario(np.zeros((1, 3)), [[[5.0, 0.0]]], None, lmlib.LESSON_R)
    assert sc.ids[0].tolist() == [-1]  # unknown identities are written as -1
    with pytest.raises(TypeError, match="world must be an lmlib.World"):
        scenario_from_world(object())
    with pytest.raises(TypeError, match="ids must be a list"):
        Scenario(np.zeros((1, 3)), [[[5.0, 0.0]]], np.array([[0]]), lmlib.LESSON_R)
    with pytest.raises(ValueError, match="ids must be a list with one array per scan"):
        Scenario(np.zeros((1, 3)), [[[5.0, 0.0]]], [[0], [1]], lmlib.LESSON_R)
    with pytest.raises(TypeError, match="path must be a file path"):
        write_scenario(sc, 3)
    with pytest.raises(TypeError, match="scenario must be a Scenario"):
        run_scenario("s.csv")
