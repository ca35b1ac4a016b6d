"""The flat form of a run: one (M, 2) array and scan offsets in, flat associations out.

* ``map_landmarks(poses, Z, R, scan_offsets=offsets)`` gives the map of the list of
  scans for every method, and when continuing from a map (``initial=``).
* A result's ``assignments`` and ``scan_offsets`` are its ``associations`` in one
  array, whichever form the map was built from; the per-scan list is made on
  first read and is a list of arrays.
* Bad offsets and bad measurements get a ValueError/TypeError naming the argument;
  the one-concatenate check of a list of scans still refuses what it refused.
* ``LandmarkMap`` stays read-only and survives copy and pickle in either form.
"""

import copy
import dataclasses
import pickle

import numpy as np
import pytest
from test_mapper_indexed import assert_bitwise_equal, assert_same_up_to_roundoff

from lmlib import LandmarkMap, make_world, map_landmarks
from lmlib.mapper import FlatScans, flatten_scans


@pytest.fixture(scope="module")
def world():
    # clutter and misses: scans of every size, empty ones included
    w = make_world(120, 0.01, "random_walk", seed=3, clutter_rate=0.3, detection_prob=0.5)
    assert any(len(s) == 0 for s in w.measurements)
    return w


def independent_offsets(scans):
    # the offsets by hand, not by the library's helper
    out = [0]
    for s in scans:
        out.append(out[-1] + len(s))
    return np.array(out)


def test_flatten_scans_is_the_scans_end_to_end(world):
    flat = flatten_scans(world.measurements)
    assert isinstance(flat, FlatScans)
    np.testing.assert_array_equal(flat.scan_offsets, independent_offsets(world.measurements))
    for k, s in enumerate(world.measurements):
        np.testing.assert_array_equal(
            flat.measurements[flat.scan_offsets[k]:flat.scan_offsets[k + 1]], np.reshape(s, (-1, 2)))


@pytest.mark.parametrize("method", ["compiled", "indexed", "scan", None])
def test_the_flat_form_gives_the_map_of_the_scans(world, method):
    scans = world.measurements
    Z = np.concatenate([np.reshape(s, (-1, 2)) for s in scans])
    off = independent_offsets(scans)
    want = map_landmarks(world.poses, scans, world.R, method=method or "scan")
    got = map_landmarks(world.poses, Z, world.R, method=method, scan_offsets=off)
    assert_bitwise_equal(got, want)
    assert type(got.associations) is list and len(got.associations) == len(scans)
    np.testing.assert_array_equal(got.scan_offsets, off)
    np.testing.assert_array_equal(got.assignments, np.concatenate(want.associations))
    # the map built from a list gives the same flat form
    np.testing.assert_array_equal(want.assignments, got.assignments)
    np.testing.assert_array_equal(want.scan_offsets, off)


def test_the_flat_form_against_the_loop(world):
    Z, off = flatten_scans(world.measurements[:40])
    want = map_landmarks(world.poses[:40], world.measurements[:40], world.R, method="loop")
    got = map_landmarks(world.poses[:40], Z, world.R, method="loop", scan_offsets=off)
    assert_same_up_to_roundoff(got, want)


@pytest.mark.parametrize("method", ["compiled", "scan"])
def test_continuing_in_flat_form_is_one_run(world, method):
    scans, k = world.measurements, len(world.measurements) // 2
    whole = map_landmarks(world.poses, scans, world.R, method=method)
    Z0, off0 = flatten_scans(scans[:k])
    first = map_landmarks(world.poses[:k], Z0, world.R, method=method, scan_offsets=off0)
    Z, off = flatten_scans(scans[k:])
    rest = map_landmarks(world.poses[k:], Z, world.R, method=method, initial=first,
                         scan_offsets=off)
    assert_bitwise_equal(rest, whole)
    np.testing.assert_array_equal(rest.scan_offsets, independent_offsets(scans))


def test_the_per_scan_list_is_views_of_the_flat_assignments(world):
    Z, off = flatten_scans(world.measurements)
    m = map_landmarks(world.poses, Z, world.R, method="compiled", scan_offsets=off)
    assert m._associations is None  # nothing made yet
    a = m.associations
    assert m.associations is a and all(x.dtype == np.int64 for x in a)
    assert [len(x) for x in a] == [len(s) for s in world.measurements]


@pytest.mark.parametrize("offsets, match", [
    ([1, 2], "start at 0"),
    ([0, 5], "end at len"),
    ([0, 3, 1, 4], "never decrease"),
    ([0, 4], r"shape \(4,\)"),
])
def test_bad_offsets_are_named(offsets, match):
    P = np.zeros((len(offsets) - 1 if match != r"shape \(4,\)" else 3, 3))
    Z = np.ones((4, 2))
    with pytest.raises(ValueError, match=match):
        map_landmarks(P, Z, np.eye(2) * 0.01, scan_offsets=offsets)


def test_bad_flat_measurements_are_named():
    P, R = np.zeros((2, 3)), np.eye(2) * 0.01
    with pytest.raises(TypeError, match="scan_offsets must be integers"):
        map_landmarks(P, np.ones((2, 2)), R, scan_offsets=[0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match=r"measurements must have shape \(N, 2\)"):
        map_landmarks(P, np.ones((2, 3)), R, scan_offsets=[0, 1, 2])
    with pytest.raises(ValueError, match=r"measurements\[1\] has a range <= 0"):
        map_landmarks(P, np.array([[1.0, 0.0], [0.0, 0.1]]), R, scan_offsets=[0, 1, 2])
    with pytest.raises(ValueError, match="only finite numbers, got row 1"):
        map_landmarks(P, np.array([[1.0, 0.0], [np.nan, 0.1]]), R, scan_offsets=[0, 1, 2])


def test_the_list_check_still_refuses_what_it_refused():
    P, R = np.zeros((2, 3)), np.eye(2) * 0.01
    good = np.array([[1.0, 0.1]])
    with pytest.raises(TypeError, match=r"measurements\[1\] must be numeric, got booleans"):
        map_landmarks(P, [good, np.array([[True, False]])], R)
    with pytest.raises(ValueError, match=r"measurements\[1\] must have shape"):
        map_landmarks(P, [good, np.array([1.0, 0.1, 2.0])], R)
    with pytest.raises(ValueError, match=r"measurements\[0\] has a range <= 0"):
        map_landmarks(P, [np.array([[-1.0, 0.1]]), good], R)
    # integers and nested lists are numbers: accepted, and the same map as floats
    a = map_landmarks(P, [good, np.array([[2, 0]])], R)
    b = map_landmarks(P, [[[1.0, 0.1]], [[2.0, 0.0]]], R)
    c = map_landmarks(P, [good, np.array([[2.0, 0.0]])], R)
    assert_bitwise_equal(a, c)
    assert_bitwise_equal(b, c)


def test_a_landmark_map_is_read_only_and_copies_in_either_form(world):
    Z, off = flatten_scans(world.measurements)
    flat = map_landmarks(world.poses, Z, world.R, method="compiled", scan_offsets=off)
    listed = LandmarkMap(flat.means, flat.covs, flat.counts, list(flat.associations))
    for m in (flat, listed):
        with pytest.raises(dataclasses.FrozenInstanceError):
            m.means = None
        for other in (copy.deepcopy(m), pickle.loads(pickle.dumps(m))):
            assert_bitwise_equal(other, flat)
            np.testing.assert_array_equal(other.scan_offsets, flat.scan_offsets)
    with pytest.raises(TypeError, match="needs associations"):
        LandmarkMap(flat.means, flat.covs, flat.counts)
    with pytest.raises(TypeError, match="not both"):
        LandmarkMap(flat.means, flat.covs, flat.counts, [], assignments=flat.assignments,
                    scan_offsets=flat.scan_offsets)
