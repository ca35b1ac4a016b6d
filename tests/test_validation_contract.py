"""The validation contract of the formula modules and the mapper, in one table.

Every public function rejects ragged input with a ValueError that names the
argument, and wrong types (strings, bools, None where a number is expected) with a
TypeError that names it.  (The TypeError is also a ValueError, so that code written
against the earlier ValueError keeps working: ``lmlib._validation.ArgumentTypeError``.)
"""

import numpy as np
import pytest

import lmlib
from lmlib.spatial_index import GridIndex, gate_radius

POSE, Z, MU, SIG, R = [0.0, 0.0, 0.1], [5.0, 0.2], [4.0, 1.0], np.eye(2), lmlib.LESSON_R
W = lmlib.make_world(30, 0.05, "arc", seed=1)

CALLS = {  # name -> (function, good keyword arguments)
    "wrap_angle": (lmlib.wrap_angle, dict(a=[0.1, 0.2])),
    "range_bearing": (lmlib.range_bearing, dict(pose=POSE, landmark=MU)),
    "inverse_range_bearing": (lmlib.inverse_range_bearing, dict(pose=POSE, z=Z)),
    "landmark_jacobian": (lmlib.landmark_jacobian, dict(pose=POSE, landmark=MU)),
    "inverse_jacobians": (lmlib.inverse_jacobians, dict(pose=POSE, z=Z)),
    "ekf_update": (lmlib.ekf_update, dict(mu=MU, Sigma=SIG, pose=POSE, z=Z, R=R)),
    "mahalanobis2": (lmlib.mahalanobis2, dict(y=[0.1, 0.2], S=SIG)),
    "chi2_gate": (lmlib.chi2_gate, dict(confidence=0.99, dof=2)),
    "init_landmark": (lmlib.init_landmark, dict(pose=POSE, z=Z, R=R)),
    "init_landmark_isotropic": (lmlib.init_landmark_isotropic, dict(pose=POSE, z=Z, sigma0=1.5)),
    "innovations": (lmlib.innovations, dict(pose=POSE, z=Z, means=[MU, MU], covs=[SIG, SIG], R=R)),
    "associate": (lmlib.associate, dict(pose=POSE, z=Z, means=[MU], covs=[SIG], R=R, gate=9.21)),
    "map_landmarks": (lmlib.map_landmarks, dict(poses=W.poses, measurements=W.measurements, R=W.R)),
    "gate_radius": (gate_radius, dict(r=8.0, lam=2.25, gate=9.21, R=R)),
    "make_world": (lmlib.make_world, dict(n_landmarks=20, density=0.05, clutter_rate=0.5)),
}

RAGGED = [  # (function, argument, a ragged value)
    ("range_bearing", "landmark", [[1.0, 2.0], [3.0]]),
    ("ekf_update", "Sigma", [[1.0, 0.0], [0.0]]),
    ("mahalanobis2", "S", [[1.0], [0.0, 1.0]]),
    ("innovations", "means", [[4.0, 1.0], [4.0]]),
    ("innovations", "covs", [np.eye(2), [[1.0, 0.0]]]),
    ("associate", "means", [[4.0, 1.0, 2.0], [4.0]]),
    ("map_landmarks", "measurements", [[[5.0, 0.1], [4.0]]] + list(W.measurements[1:])),
    ("wrap_angle", "a", [[0.1, 0.2], [0.3]]),
]

WRONG_TYPES = [  # (function, argument, a value of the wrong type)
    ("wrap_angle", "a", "0.1"),
    ("wrap_angle", "a", True),
    ("range_bearing", "pose", "pose"),
    ("inverse_range_bearing", "z", np.array([True, False])),
    ("ekf_update", "R", "R"),
    ("chi2_gate", "confidence", "0.99"),
    ("chi2_gate", "confidence", True),
    ("chi2_gate", "dof", 2.0),
    ("chi2_gate", "dof", True),
    ("init_landmark_isotropic", "sigma0", "1.5"),
    ("init_landmark_isotropic", "sigma0", True),
    ("associate", "gate", "9.21"),
    ("associate", "gate", False),
    ("map_landmarks", "gate", "9.21"),
    ("map_landmarks", "sigma0", True),
    ("map_landmarks", "measurements", "scans"),
    ("map_landmarks", "method", 3),
    ("gate_radius", "r", "8"),
    ("make_world", "clutter_rate", "1"),
    ("make_world", "clutter_rate", True),
    ("make_world", "n_landmarks", True),
    ("make_world", "density", None),
]


@pytest.mark.parametrize("fname", sorted(CALLS))
def test_the_good_call_works(fname):
    fn, kwargs = CALLS[fname]
    fn(**kwargs)


@pytest.mark.parametrize("fname, arg, value", RAGGED)
def test_ragged_input_is_a_value_error_naming_the_argument(fname, arg, value):
    fn, kwargs = CALLS[fname]
    with pytest.raises(ValueError, match=arg):
        fn(**(kwargs | {arg: value}))


@pytest.mark.parametrize("fname, arg, value", WRONG_TYPES)
def test_a_wrong_type_is_a_type_error_naming_the_argument(fname, arg, value):
    fn, kwargs = CALLS[fname]
    with pytest.raises(TypeError, match=arg):
        fn(**(kwargs | {arg: value}))


def test_grid_index_arguments():
    with pytest.raises(TypeError, match="cell_size"):
        GridIndex("1")
    g = GridIndex(1.0)
    g.insert([0.0, 0.0])
    with pytest.raises(ValueError, match="point"):
        g.insert([[0.0, 0.0], [1.0]])
    with pytest.raises(TypeError, match="radius"):
        g.query_disc([0.0, 0.0], "1")
    with pytest.raises(TypeError, match="radius"):
        g.query_disc([0.0, 0.0], True)


# --- the 2x2 fast path of check_spd decides exactly as the general path -----------------

def _general_check_spd(arr, name):
    from lmlib import _validation

    """check_spd on a stack of one matrix, which never takes the 2x2 fast path."""
    _validation.check_spd(arr.reshape(1, 2, 2), name)


def _verdict(check, arr):
    try:
        check(arr, "S")
    except ValueError as exc:
        return str(exc).replace("S[0]", "S")
    return "ok"


def _boundary_matrices():
    rng = np.random.default_rng(2026)
    yield np.diag([1.0, 1e-3])
    yield np.array([[0.0, 0.0], [0.0, 1.0]])                 # semi-definite
    yield np.array([[-1.0, 0.0], [0.0, 1.0]])                # indefinite
    yield np.array([[1.0, 0.3], [0.3 + 1e-6, 1.0]])          # asymmetric
    yield np.array([[1.0, 0.3], [0.3 * (1 + 1e-10), 1.0]])   # asymmetric below the tolerance
    yield np.array([[1.0, 0.3], [0.3 + 5e-9, 1.0]])          # asymmetric just above it
    yield np.array([[1e-300, 0.0], [0.0, 1e-300]])           # tiny scale
    for _ in range(2000):
        A = rng.standard_normal((2, 2)) * 10.0 ** rng.uniform(-6, 6)
        S = A @ A.T
        yield S
        # push the determinant to (and across) zero at the round-off level
        a, b = S[0, 0], S[0, 1]
        for rel in (-1e-9, -1e-13, -1e-16, 0.0, 1e-16, 1e-13, 1e-11, 1e-9):
            yield np.array([[a, b], [b, b * b / a * (1.0 + rel)]])


def test_the_2x2_fast_path_accepts_and_rejects_exactly_as_the_general_path():
    from lmlib import _validation

    n_fast = 0
    for S in _boundary_matrices():
        assert _verdict(_validation.check_spd, S) == _verdict(_general_check_spd, S), S.tolist()
        n_fast += _validation._clearly_spd_2x2(*S.ravel().tolist())
    assert n_fast > 1000      # the fast path is taken for ordinary covariances, not only rejected


def test_float_arrays_are_copied_like_any_other_input():
    from lmlib import _validation

    value = np.array([1.0, 2.0])
    checked = _validation.as_float_array(value, "v", (2,))
    checked[0] = 99.0
    assert value[0] == 1.0
    with pytest.raises(ValueError, match=r"v must have shape \(3,\)"):
        _validation.as_float_array(value, "v", (3,))
    with pytest.raises(ValueError, match="finite"):
        _validation.as_float_array(np.array([1.0, np.nan]), "v", (2,))
