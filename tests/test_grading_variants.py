"""A variant of the exercises per term (lmgrade.variants): the term's answers are right, lmlib's
are not, and the statement, the check and the grade agree on the term.

Three groups:

* the transformations against independent routes: the measurement from a direct formula
  (complex numbers, the mount rotated by hand), Jacobians by central finite differences,
  the EKF update from the information form, initialisation by finite-difference propagation;
* in-process proofs on the exercises' own tests (``tests/mutants/_harness.LocalStudent``):
  lmlib's code (what a student pasting it hands in) fails every covered exercise under a
  term, and the reference solutions adapted to the term by hand
  (``tests/data/variants/adapted_solutions.py``) earn full marks;
* the command line end to end, on ex01 in the sandbox: the notebook ``make_exercises
  --term`` writes states the term, ``check`` prints byte for byte the table ``grade``
  writes, the same term gives the same notebooks and grades twice, and a notebook stating
  another term is reported.
"""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import nbformat
import numpy as np
import pytest

from lmgrade import variants as V
from lmgrade.exercises import EXERCISES
from lmgrade.runner import run_tests

sys.path.insert(0, str(Path(__file__).resolve().parent))
from mutants._harness import LocalStudent, graded_source  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ADAPTED = Path(__file__).resolve().parent / "data" / "variants" / "adapted_solutions.py"

#: Three terms: term.example.toml (every family changed); the other units and the mount on
#: the other side, asking the lesson's questions; and a seed alone (which picks the rest).
TERMS = {
    # the instructor's example: every family changed, what is asked included
    "example": None,                # read from ROOT / "term.example.toml" (TOML: Python 3.11+)
    "radians_mm": dict(name="radians mm", mount_forward=0.4, mount_left=0.2, range_unit="mm",
                       confidence_unit="percent"),
    "seed_7": dict(seed=7),
}


EXAMPLE = ROOT / "term.example.toml"


def _term(key) -> V.Term:
    if key == "example":
        if sys.version_info < (3, 11):
            pytest.skip("term.example.toml is TOML, which Python reads from 3.11 on")
        return V.read_term(EXAMPLE)
    return V.parse_term(TERMS[key])


@pytest.fixture(autouse=True)
def _no_term_from_outside(monkeypatch):
    monkeypatch.delenv(V.TERM_ENV, raising=False)


def _in_force(monkeypatch, term: V.Term):
    monkeypatch.setattr(V, "active_term", lambda: term)


# --- independent routes -----------------------------------------------------------------

def _direct_measurement(term, pose, m):
    """The term's (r, bearing) from scratch: the sensor at pose + Rot(theta) mount, complex
    arithmetic for the angle, then the term's units and direction, wrapped."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    sensor = np.array(pose[:2]) + np.array([[c, -s], [s, c]]) @ np.array(term.mount)
    rel = complex(m[0] - sensor[0], m[1] - sensor[1]) * np.exp(-1j * pose[2])
    per_m = {"m": 1.0, "cm": 100.0, "mm": 1000.0}[term.range_unit]
    deg = term.bearing_unit == "degree"
    bearing = np.angle(rel) * (-1 if term.bearing_direction == "clockwise" else 1)
    bearing = np.degrees(bearing) if deg else bearing
    half = 180.0 if deg else np.pi
    bearing = (bearing + half) % (2 * half) - half
    return np.array([abs(rel) * per_m, bearing])


def _direct_inverse(term, pose, z):
    c, s = np.cos(pose[2]), np.sin(pose[2])
    sensor = np.array(pose[:2]) + np.array([[c, -s], [s, c]]) @ np.array(term.mount)
    per_m = {"m": 1.0, "cm": 100.0, "mm": 1000.0}[term.range_unit]
    unit = np.pi / 180.0 if term.bearing_unit == "degree" else 1.0
    phi = z[1] * unit * (-1 if term.bearing_direction == "clockwise" else 1)
    p = complex(*sensor) + z[0] / per_m * np.exp(1j * (pose[2] + phi))
    return np.array([p.real, p.imag])


def _fd(f, x0, eps=1e-6, angle_row=None, half=np.pi):
    x0 = np.asarray(x0, dtype=float)
    cols = []
    for k in range(len(x0)):
        e = np.zeros_like(x0)
        e[k] = eps * max(1.0, abs(x0[k]))
        d = np.asarray(f(x0 + e)) - np.asarray(f(x0 - e))
        if angle_row is not None:
            d[angle_row] = (d[angle_row] + half) % (2 * half) - half
        cols.append(d / (2 * e[k]))
    return np.column_stack(cols)


def _cases(seed, n=6):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        pose = np.array([*rng.uniform(-10, 10, 2), rng.uniform(-np.pi, np.pi)])
        m = pose[:2] + rng.uniform(1.0, 8.0) * np.array(
            [np.cos(a := rng.uniform(-np.pi, np.pi)), np.sin(a)])
        yield rng, pose, m


@pytest.mark.parametrize("key", sorted(TERMS))
def test_measurement_and_its_inverse_match_the_direct_formula(key):
    term = _term(key)
    for _, pose, m in _cases(1):
        z = V.term_range_bearing(term, pose, m)
        np.testing.assert_allclose(z, _direct_measurement(term, pose, m), rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(V.term_inverse_range_bearing(term, pose, z), m, atol=1e-9)
        np.testing.assert_allclose(_direct_inverse(term, pose, z), m, atol=1e-9)
        np.testing.assert_allclose(V.robot_pose(term, V.sensor_pose(term, pose)), pose,
                                   atol=1e-12)


@pytest.mark.parametrize("key", sorted(TERMS))
def test_jacobians_match_finite_differences(key):
    term = _term(key)
    half = 180.0 if term.bearing_unit == "degree" else np.pi
    for _, pose, m in _cases(2):
        H = V.term_landmark_jacobian(term, pose, m)
        want = _fd(lambda mm, pose=pose: _direct_measurement(term, pose, mm), m, angle_row=1,
                   half=half)
        np.testing.assert_allclose(H, want, rtol=1e-5, atol=1e-6)
        z = _direct_measurement(term, pose, m)
        G_x, G_z = V.term_inverse_jacobians(term, pose, z)
        np.testing.assert_allclose(G_x, _fd(lambda p, z=z: _direct_inverse(term, p, z), pose),
                                   rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(G_z, _fd(lambda zz, p=pose: _direct_inverse(term, p, zz), z),
                                   rtol=1e-5, atol=1e-9)
        np.testing.assert_allclose(
            V.mount_jacobian(term, pose), _fd(lambda p: V.sensor_pose(term, p), pose),
            rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("key", sorted(TERMS))
def test_ekf_update_is_the_information_form_posterior_in_the_terms_units(key):
    term = _term(key)
    half = 180.0 if term.bearing_unit == "degree" else np.pi
    for rng, pose, m in _cases(3):
        Sigma = np.diag(rng.uniform(0.05, 0.4, 2) ** 2)
        mu = m + rng.normal(0, 0.2, 2)
        z = _direct_measurement(term, pose, m)
        D = np.diag([{"m": 1.0, "cm": 100.0, "mm": 1000.0}[term.range_unit],
                     (180 / np.pi if term.bearing_unit == "degree" else 1.0)])
        R = D @ np.diag([0.1**2, np.deg2rad(2.0) ** 2]) @ D
        H = _fd(lambda mm, pose=pose: _direct_measurement(term, pose, mm), mu, angle_row=1,
                half=half)
        y = z - _direct_measurement(term, pose, mu)
        y[1] = (y[1] + half) % (2 * half) - half
        P = np.linalg.inv(np.linalg.inv(Sigma) + H.T @ np.linalg.inv(R) @ H)
        got = V.term_ekf_update(term, mu, Sigma, pose, z, R)
        np.testing.assert_allclose(got[2], y, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(got[3], H @ Sigma @ H.T + R, rtol=1e-5)
        np.testing.assert_allclose(got[0], mu + P @ H.T @ np.linalg.inv(R) @ y, atol=1e-6)
        np.testing.assert_allclose(got[1], P, rtol=1e-5, atol=1e-12)


@pytest.mark.parametrize("key", sorted(TERMS))
def test_init_landmark_propagates_robot_pose_and_measurement_noise(key):
    term = _term(key)
    for _rng, pose, m in _cases(4):
        z = _direct_measurement(term, pose, m)
        D = np.diag([{"m": 1.0, "cm": 100.0, "mm": 1000.0}[term.range_unit],
                     (180 / np.pi if term.bearing_unit == "degree" else 1.0)])
        R = D @ np.diag([0.1**2, np.deg2rad(2.0) ** 2]) @ D
        Q = np.diag([0.05**2, 0.03**2, np.deg2rad(1.0) ** 2])
        G_x = _fd(lambda p, z=z: _direct_inverse(term, p, z), pose)
        G_z = _fd(lambda zz, p=pose: _direct_inverse(term, p, zz), z)
        mu, Sigma = V.term_init_landmark(term, pose, z, R, Q)
        np.testing.assert_allclose(mu, m, atol=1e-9)
        np.testing.assert_allclose(Sigma, G_z @ R @ G_z.T + G_x @ Q @ G_x.T, rtol=1e-5)


def test_conversions_around_the_terms_answers_give_the_lessons():
    """TermStudent around a student who answers with the term's references returns, for
    the lesson's arguments, lmlib's lesson values: the conversions invert the references."""
    import lmlib

    term = _term("example")

    class TermAnswers:
        crashed = False

        def has(self, name):
            return True

        def __getattr__(self, name):
            return lambda *a: V.REFERENCES[name](term, *a)

    student = V.TermStudent(TermAnswers(), term)
    for _rng, pose, m in _cases(5, 4):
        z = lmlib.range_bearing(pose, m)
        R = np.diag([0.1**2, 0.03**2])
        Q = np.diag([0.04**2, 0.02**2, 0.01**2])
        np.testing.assert_allclose(student.range_bearing(pose, m)[0], z[0], atol=1e-9)
        assert abs(np.angle(np.exp(1j * (student.range_bearing(pose, m)[1] - z[1])))) < 1e-9
        np.testing.assert_allclose(student.landmark_jacobian(pose, m),
                                   lmlib.landmark_jacobian(pose, m), atol=1e-9)
        for got, want in zip(student.inverse_jacobians(pose, z), lmlib.inverse_jacobians(pose, z)):
            np.testing.assert_allclose(got, want, atol=1e-9)
        for got, want in zip(student.ekf_update(m + 0.1, np.eye(2) * 0.04, pose, z, R),
                             lmlib.ekf_update(m + 0.1, np.eye(2) * 0.04, pose, z, R)):
            np.testing.assert_allclose(got, want, atol=1e-9)
        for got, want in zip(student.init_landmark(pose, z, R, Q),
                             lmlib.init_landmark(pose, z, R, Q)):
            np.testing.assert_allclose(got, want, atol=1e-12)
        assert student.chi2_gate(0.95, 2) == pytest.approx(lmlib.chi2_gate(0.95, 2), rel=1e-12)


def test_what_is_asked_keeps_what_a_function_must_refuse():
    """The information form and the cells-per-unit resolution carry valid inputs to valid
    ones (a symmetric W exactly symmetric, so a strict symmetry check passes) and invalid
    ones to invalid ones: the bad-input tests keep their meaning under a term."""
    term = _term("example")
    rng = np.random.default_rng(3)
    for _ in range(200):
        A = rng.normal(size=(3, 3))
        S = A @ A.T + 0.1 * np.eye(3)
        W = V.to_term_uncertainty(term, S)
        assert np.array_equal(W, W.T)
        np.testing.assert_allclose(W @ S, np.eye(3), atol=1e-8)
        np.testing.assert_allclose(V.from_term_uncertainty(term, W), S, rtol=1e-8)
    indefinite = np.array([[1.0, 2.0], [2.0, 1.0]])
    assert np.linalg.eigvalsh(V.to_term_uncertainty(term, indefinite)).min() < 0
    for kept in (np.ones((2, 2)), np.array([[np.nan, 0.0], [0.0, 1.0]]), np.zeros((0, 2, 2))):
        assert np.array_equal(V.to_term_uncertainty(term, kept), kept, equal_nan=True)
    skew = np.array([[2.0, 1.0], [0.0, 2.0]])
    assert not np.allclose(V.to_term_uncertainty(term, skew), V.to_term_uncertainty(term, skew).T)
    assert V.to_term_resolution(term, 0.25) == pytest.approx(4.0)
    assert [float(V.to_term_resolution(term, d)) for d in (0.0, -2.0)] == [0.0, -2.0]
    assert V.to_term_uncertainty(V.LESSON, S) is S


# --- the term file --------------------------------------------------------------------------

def test_a_seed_picks_the_same_parameters_every_time_and_changes_every_measurement():
    terms = [V.parse_term({"seed": s}) for s in range(12)]
    assert terms == [V.parse_term({"seed": s}) for s in range(12)]
    assert len(set(terms)) > 3
    assert all(t.mount[0] > 0 and t.range_unit != "m" and t.confidence_unit == "percent"
               and t.cell_bytes != 4 and t.landmark_bytes != 56
               # what is asked: never the lesson's question under a seed
               and all(getattr(t, f) != getattr(V.LESSON, f) for f in V.ASKED) for t in terms)
    # an explicit key wins over the seed's choice
    assert V.parse_term({"seed": 7, "range_unit": "m"}).range_unit == "m"


def test_the_example_term_file_reads(tmp_path):
    term = V.read_term(ROOT / "term.example.toml")
    assert not term.is_lesson
    shipped = tmp_path / "term.json"
    shipped.write_text(term.to_json(), encoding="utf-8")
    assert V.read_term(shipped) == term          # what a release ships is the same term


@pytest.mark.parametrize("text, named", [
    ("mount_forwards = 0.2\n", "mount_forwards"),
    ('range_unit = "km"\n', "range_unit"),
    ('bearing_direction = "left"\n', "bearing_direction"),
    ("mount_left = 5.0\n", "mount_left"),
    ('seed = "seven"\n', "seed"),
    ("cell_bytes = 0\n", "cell_bytes"),
    ("landmark_bytes = 2.5\n", "landmark_bytes"),
    ('uncertainty = "precision"\n', "uncertainty"),
    ('circle_size = "radii"\n', "circle_size"),
    ('spread = "mad"\n', "spread"),
    ('grid_resolution = "dpi"\n', "grid_resolution"),
    ("seed = \n", "not valid TOML"),
])
def test_a_bad_term_file_is_refused_by_name(tmp_path, text, named):
    path = tmp_path / "term.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(V.TermError, match=named):
        V.read_term(path)


def test_no_term_runs_the_tests_on_the_student_itself(monkeypatch):
    sentinel = object()
    _in_force(monkeypatch, V.LESSON)
    assert V.for_run(EXERCISES["ex01"], sentinel)[0] is sentinel
    _in_force(monkeypatch, _term("seed_7"))
    for ex_id in ("ex01", "ex08", "ex09"):                            # every one is covered
        assert isinstance(V.for_run(EXERCISES[ex_id], sentinel)[0], V.TermStudent)


# --- proofs on the exercises' own tests --------------------------------------------------

def _adapted_source(term: V.Term) -> str:
    """The hand-adapted solutions with the term's constants, written out from the term's
    fields here (not from lmgrade.variants' helpers)."""
    deg = term.bearing_unit == "degree"
    consts = dict(A=term.mount[0], B=term.mount[1],
                  KR={"m": 1.0, "cm": 100.0, "mm": 1000.0}[term.range_unit],
                  SB=(-1.0 if term.bearing_direction == "clockwise" else 1.0)
                  * (180.0 / np.pi if deg else 1.0),
                  HALF=180.0 if deg else np.pi,
                  PCT=100.0 if term.confidence_unit == "percent" else 1.0,
                  CB=term.cell_bytes, LB=term.landmark_bytes,
                  INFO=term.uncertainty == "information", DIAM=term.circle_size == "diameter",
                  VAR=term.spread == "variance", PER=term.grid_resolution == "cells_per_unit")
    ex09 = graded_source(ROOT / "solutions" / EXERCISES["ex09"].notebook)
    fit_circle = ex09[ex09.index("def fit_circle"):].replace(  # the lesson's, as it stands
        "def fit_circle(", "def _lesson_fit_circle(", 1)
    return ADAPTED.read_text(encoding="utf-8") + "\n" + fit_circle + "\n" + "".join(
        f"{k} = {v!r}\n" for k, v in consts.items())


def _lmlib_student(exercise):
    """The solution's graded code with every graded function lmlib has replaced by lmlib's
    own: what a student who pastes lmlib's code hands in."""
    import lmlib

    student = LocalStudent.from_source(graded_source(ROOT / "solutions" / exercise.notebook))
    for name in exercise.functions:
        if hasattr(lmlib, name):
            student._ns[name] = getattr(lmlib, name)
    return student


#: The tests lmlib's (the lesson's) code passes under a term that changes only units: their
#: functions are scale-free, so the term's length unit changes their inputs and their answers
#: alike.  Each set is keyed by the term's field that asks something else, and fails lmlib.
SCALE_FREE = {
    # ex04's d^2, ex08's fusion, d^2 and Problem 4 (means k, covariances k^2), ex10's NEES
    "uncertainty": {"d2_worked_example", "d2_random_correlated", "d2_stack_of_innovations",
                    "d2_rejects_indefinite_S", "fuse_matches_information_form",
                    "fuse_properties", "difference_d2_values",
                    "map_estimate_equals_kalman_update", "nees_worked_example",
                    "nees_random_correlated"},
    # ex09's fit_circle (points, centre and radius in the term's unit)
    "circle_size": {"noise_free_arcs_come_back_exactly", "minimises_the_geometric_distances",
                    "covariance_from_range_noise", "covariance_matches_monte_carlo",
                    "covariance_estimated_from_residuals", "fit_circle_rejects_degenerate_input"},
    # ex10's sigmas and calibration (residuals and ranges in the term's units)
    "spread": {"robust_sigma_worked_example", "robust_sigma_ignores_outliers_and_bias",
               "robust_sigma_rejects_no_residuals", "calibration_bias_and_pooled_sigma",
               "calibration_range_bins", "calibration_drops_sparse_bins",
               "calibration_rejects_bad_edges"},
    # ex08's Problem 5 with every size given (area k^2, resolution k, density 1/k^2)
    "grid_resolution": {"memory_formulas", "break_even", "problem5_rejects_bad_input"},
}


def _covered(key):
    """The exercises checked under term ``key``: all covered ones under the first term; the
    mapper (ex07, the slowest) only there."""
    # ex10 is the newest exercise: a branch without it checks the others
    present = tuple(e for e in V.COVERED if e in EXERCISES)
    assert present[:9] == tuple(f"ex0{k}" for k in range(1, 10))
    return present if key == "example" else tuple(e for e in present if e != "ex07")


def _score(exercise, student):
    results = run_tests(exercise, student)
    assert not [r.name for r in results if r.grader_error]
    return sum(r.score for r in results), results


@pytest.mark.parametrize("key", sorted(TERMS))
def test_lmlibs_code_fails_every_covered_exercise_under_a_term(monkeypatch, key):
    term = _term(key)
    _in_force(monkeypatch, term)
    asks_the_lessons = {f for f in V.ASKED if getattr(term, f) == getattr(V.LESSON, f)}
    # Problem 5's defaults: the lesson's code passes only a term that keeps 4 and 56 bytes
    lesson_bytes = (term.cell_bytes, term.landmark_bytes) == (4, 56)
    scale_free = set().union(*(SCALE_FREE[f] for f in asks_the_lessons))
    if not lesson_bytes:
        scale_free.discard("memory_formulas")
    total = 0
    for ex_id in _covered(key):
        exercise = EXERCISES[ex_id]
        score, results = _score(exercise, _lmlib_student(exercise))
        passed = {r.name for r in results if r.passed}
        # The only other tests lmlib's code may pass: wrap_angle's in radians (no unit to
        # change) and the round trip h(g(z)) = z (any consistent pair of conventions).
        radians = term.bearing_unit == "radian"
        allowed = {t.name for t in exercise.tests
                   if (t.name.startswith("wrap_angle") and radians)
                   or t.name == "round_trip"} | scale_free
        assert passed <= allowed, (ex_id, sorted(passed - allowed))
        total += score
        if not asks_the_lessons:
            # a term that asks its own questions leaves lmlib nothing beyond ex01's angles
            assert score <= (0.45 * exercise.max_score if ex_id == "ex01" else 0), (ex_id, score)
        elif ex_id != "ex09":
            limit = 0.5 if ex_id in ("ex08", "ex10") else 0.45
            assert score <= limit * exercise.max_score, (ex_id, score)
    if key == "example":            # the README's and the guide's figure: 0 of all 155 points
        assert total == 0 and len(_covered(key)) == len(EXERCISES) == 10


@pytest.mark.parametrize("key", sorted(TERMS))
def test_the_solutions_adapted_by_hand_earn_full_marks(monkeypatch, key):
    term = _term(key)
    _in_force(monkeypatch, term)
    student = LocalStudent.from_source(_adapted_source(term))
    for ex_id in _covered(key):
        score, results = _score(EXERCISES[ex_id], student)
        assert score == EXERCISES[ex_id].max_score, [(r.name, r.message) for r in results
                                                     if not r.passed]


def test_the_adapted_solutions_with_the_lessons_constants_are_the_lessons(monkeypatch):
    """The fixture is the lesson's solution generalised: with no term it earns full marks,
    and the no-term run is today's (no conversion in between)."""
    _in_force(monkeypatch, V.LESSON)
    student = LocalStudent.from_source(_adapted_source(V.LESSON))
    for ex_id in _covered("radians_mm"):
        assert _score(EXERCISES[ex_id], student)[0] == EXERCISES[ex_id].max_score


def test_a_failure_under_a_term_shows_the_call_in_the_terms_units(monkeypatch):
    term = _term("example")
    _in_force(monkeypatch, term)
    results = run_tests(EXERCISES["ex01"], _lmlib_student(EXERCISES["ex01"]),
                        tests=[t for t in EXERCISES["ex01"].tests
                               if t.name == "range_bearing_single"])
    message = results[0].message
    assert "your function's last call, in this term's units: range_bearing(pose=" in message
    assert "this term's answer: " in message and term.fingerprint() in message


def test_a_function_that_raises_under_a_term_shows_the_call_it_received(monkeypatch):
    """The student's exception (not a failed comparison) also carries the term's view of
    the call that raised: the arguments really received."""
    term = _term("example")
    _in_force(monkeypatch, term)
    student = LocalStudent.from_source("def range_bearing(pose, landmark):\n"
                                       "    raise ValueError('no such landmark')\n")
    results = run_tests(EXERCISES["ex01"], student,
                        tests=[t for t in EXERCISES["ex01"].tests
                               if t.name == "range_bearing_single"])
    assert "no such landmark" in results[0].message
    assert "your function's last call, in this term's units: range_bearing(pose=" \
        in results[0].message


# --- the command line, end to end (sandboxed, ex01 only) ---------------------------------

def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "lmgrade", *map(str, args)],
                          capture_output=True, text=True, timeout=600, cwd=cwd)


def _filled(notebook: Path, source: str) -> dict:
    """``notebook`` with its first graded cell holding ``source`` and the others emptied."""
    nb = nbformat.read(notebook, as_version=4)
    from lmgrade.notebook import GRADED_LINE, is_graded

    first = True
    for cell in nb.cells:
        if cell.cell_type == "code" and is_graded(cell):
            cell.source = GRADED_LINE + "\n" + (source if first else "pass")
            first = False
    return nb


@pytest.fixture(scope="module")
def variant_run(tmp_path_factory):
    """make_exercises twice with one term file; three submissions graded twice."""
    tmp = tmp_path_factory.mktemp("variant")
    term_file = tmp / "term.toml"
    term = _term("example")
    shutil.copyfile(EXAMPLE, term_file)
    out = tmp / "exercises1"
    out.mkdir()
    done = subprocess.run([sys.executable, "-m", "lmgrade.make_exercises", "--term",
                           term_file, "--exercises", out, "--readme", tmp / "none.md"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    from lmgrade.make_exercises import generate

    texts = [{p.name: p.read_bytes() for p in sorted(out.glob("*.ipynb"))},
             {p.name: t.encode("utf-8") for p, t in generate(
                 ROOT / "solutions", tmp / "again", V.read_term(term_file)).items()}]
    name = EXERCISES["ex01"].notebook
    stated = tmp / "exercises1" / name
    subs = tmp / "subs"
    for who, base, source in (
            ("adapted", stated, _adapted_source(term)),
            ("pasted", stated, graded_source(ROOT / "solutions" / name)),
            ("lesson", ROOT / "exercises" / name, _adapted_source(term))):
        (subs / who).mkdir(parents=True)
        nbformat.write(_filled(base, source), subs / who / name)
    runs = []
    for k in (1, 2):
        done = _cli("grade", subs / "adapted", subs / "pasted", subs / "lesson",
                    "--out", tmp / f"out{k}", "--term", term_file, "--no-similarity")
        assert done.returncode == 0, done.stderr
        runs.append(tmp / f"out{k}")
    check = _cli("check", subs / "adapted" / name, "--term", term_file)
    return dict(term=term, texts=texts, subs=subs, runs=runs, check=check, name=name,
                term_file=term_file)


def test_the_statement_carries_the_term(variant_run):
    nb = json.loads(variant_run["texts"][0][variant_run["name"]])
    term = variant_run["term"]
    assert nb["metadata"][V.METADATA_KEY]["term"] == term.fingerprint()
    cell = next(c for c in nb["cells"] if c.get("id") == "this-term")
    text = "".join(cell["source"])
    assert "0.25 m ahead of and 0.1 m to the right of" in text
    assert "in cm" in text and "degrees, positive clockwise" in text
    # the lesson's exercises are untouched: no term cell, no metadata
    lesson = json.loads((ROOT / "exercises" / variant_run["name"]).read_text("utf-8"))
    assert V.METADATA_KEY not in lesson["metadata"]
    assert all(c.get("id") != "this-term" for c in lesson["cells"])


def test_one_term_file_writes_the_same_notebooks_and_grades_twice(variant_run):
    first, second = variant_run["texts"]
    assert first == second and len(first) == len(list((ROOT / "solutions").glob("ex*.ipynb")))
    out1, out2 = variant_run["runs"]
    for rel in ("grades.csv", "adapted/feedback.txt", "pasted/feedback.txt",
                "lesson/feedback.txt", "adapted/results.json"):
        assert (out1 / rel).read_bytes() == (out2 / rel).read_bytes(), rel


def test_the_graded_scores_follow_the_term(variant_run):
    full = EXERCISES["ex01"].max_score
    with (variant_run["runs"][0] / "grades.csv").open(encoding="utf-8") as f:
        rows = {r["folder"] if "folder" in r else r["name"]: r for r in csv.DictReader(f)}
    score = {who: float(rows[who]["ex01"]) for who in ("adapted", "pasted", "lesson")}
    assert score["adapted"] == full and score["lesson"] == full
    assert score["pasted"] == 0.0                # degrees: lmlib's wrap_angle fails too


def test_check_prints_the_table_grade_writes_byte_for_byte(variant_run):
    check = variant_run["check"]
    assert check.returncode == 0, check.stdout + check.stderr
    feedback = (variant_run["runs"][0] / "adapted" / "feedback.txt").read_text("utf-8")
    table = check.stdout.rstrip("\n")
    assert table.startswith("ex01") and table in feedback


def test_a_notebook_stating_another_term_is_reported(variant_run):
    out = variant_run["runs"][0]
    lesson = (out / "lesson" / "feedback.txt").read_text("utf-8")
    assert "this notebook states the lesson's conventions, but it is graded with this " \
           "term's" in lesson
    assert "states" not in (out / "adapted" / "feedback.txt").read_text("utf-8")
    # graded without the term, the variant's notebook says so too (and the grade is the
    # lesson's: the adapted code fails)
    done = _cli("check", variant_run["subs"] / "adapted" / variant_run["name"],
                "--term", "none")
    assert done.returncode == 1
    assert "but it is graded with the lesson's conventions" in done.stdout


def test_the_release_and_the_gradescope_bundle_carry_the_term(tmp_path, variant_run):
    import zipfile

    from lmgrade.gradescope import write_bundle
    from lmgrade.release import write_release

    term = _term("example")
    bundle = write_bundle(tmp_path / "autograder.zip", term=term)
    with zipfile.ZipFile(bundle) as zf:
        names = zf.namelist()
        assert names.count("course/lmgrade/term.json") == 1
        (tmp_path / "term.json").write_bytes(zf.read("course/lmgrade/term.json"))
        assert V.read_term(tmp_path / "term.json") == term
    with zipfile.ZipFile(write_bundle(tmp_path / "plain.zip")) as zf:
        assert "course/lmgrade/term.json" not in zf.namelist()
    rel = write_release(tmp_path / "release", term=term).path
    assert V.read_term(rel / "lmgrade" / "term.json") == term
    nb = json.loads((rel / "exercises" / EXERCISES["ex03"].notebook).read_text("utf-8"))
    assert nb["metadata"][V.METADATA_KEY]["term"] == term.fingerprint()
    assert any(c.get("id") == "this-term" for c in nb["cells"])
    assert "**This term's conventions.**" in (rel / "README.md").read_text("utf-8")
    # A student's check in the release, with no --term and no environment: the shipped term,
    # and the very table the instructor's grade wrote.
    import os

    env = {k: v for k, v in os.environ.items() if k not in (V.TERM_ENV, "PYTHONPATH")}
    env["PYTHONPATH"] = str(rel)
    done = subprocess.run([sys.executable, "-m", "lmgrade", "check",
                           variant_run["subs"] / "adapted" / variant_run["name"]],
                          capture_output=True, text=True, timeout=600, cwd=rel, env=env)
    assert done.returncode == 0, done.stdout + done.stderr
    feedback = (variant_run["runs"][0] / "adapted" / "feedback.txt").read_text("utf-8")
    assert done.stdout.rstrip("\n") in feedback


def test_the_sandboxed_check_follows_what_is_asked(variant_run, tmp_path):
    """ex10 in the sandbox under the example term: calibrate's result object crosses the
    sandbox and comes back converted from variances; NEES takes information matrices.  The
    adapted solution earns every point, the lesson's code none."""
    name = EXERCISES["ex10"].notebook
    stated = variant_run["texts"][0][name]
    scores = {}
    for who, source in (("adapted", _adapted_source(variant_run["term"])),
                        ("pasted", graded_source(ROOT / "solutions" / name))):
        base = tmp_path / f"stated_{who}.ipynb"
        base.write_bytes(stated)
        (tmp_path / who).mkdir()
        nbformat.write(_filled(base, source), tmp_path / who / name)
        done = _cli("check", tmp_path / who / name, "--term", variant_run["term_file"])
        scores[who] = [line for line in done.stdout.splitlines() if line.startswith("Score:")]
    max_score = EXERCISES["ex10"].max_score
    assert scores == {"adapted": [f"Score: {max_score:g} / {max_score:g}"],
                      "pasted": [f"Score: 0 / {max_score:g}"]}


if __name__ == "__main__":
    # python tests/test_grading_variants.py TERM_FILE: per covered exercise, the score of
    # lmlib's code and of the hand-adapted solutions under that term (in-process, no sandbox).
    term = V.read_term(sys.argv[1])
    V.active_term = lambda: term
    adapted = LocalStudent.from_source(_adapted_source(term))
    print(f"{term.name}: {term.fingerprint()}")
    total = top = 0
    for ex_id in (e for e in V.COVERED if e in EXERCISES):
        exercise = EXERCISES[ex_id]
        pasted = sum(r.score for r in run_tests(exercise, _lmlib_student(exercise)))
        ours = sum(r.score for r in run_tests(exercise, adapted))
        print(f"{ex_id}: lmlib's code {pasted:g} / {exercise.max_score:g}, "
              f"adapted by hand {ours:g} / {exercise.max_score:g}")
        total += pasted
        top += exercise.max_score
    print(f"all: lmlib's code {total:g} / {top:g}")
