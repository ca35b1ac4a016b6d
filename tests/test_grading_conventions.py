"""The grading rules themselves: conventions cost points, points are earned, feedback re-runs.

* Each convention of the course has a mutant in ``tests/mutants/`` that breaks only it
  and names the test it must fail (``TARGET = ...``; ``tests/test_mutants.py`` checks
  that it does, in-process and in the grader).  Here: that those mutants exist.
* ex04's spread test: its false-alarm rate for a correct Monte Carlo, measured by
  simulating the binomial counts, is what its docstring states; a closed-form fake
  always fails it.
* ``requires=``: a test whose required tests fail earns nothing.
* Feedback: plain literals (ints as ints, significant digits, no ``array(...)``),
  every input of the failing case, a repeated failure printed once.
"""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest
from mutants._harness import LocalStudent, graded_source, run_exercise

from lmgrade import runner
from lmgrade.exercises import EXERCISES
from lmgrade.exercises import ex04_gating as ex04
from lmgrade.runner import ExerciseResult, format_table, run_tests
from lmgrade.spec import Exercise, Failure, _describe_inputs, show

ROOT = Path(__file__).resolve().parents[1]
MUTANTS = ROOT / "tests" / "mutants"

#: (exercise, test) of each convention the course states, which a mutant must break.
CONVENTIONS = {
    ("ex01", "wrap_angle_half_open_at_pi"),        # wrap into [-pi, pi): pi -> -pi
    ("ex04", "acceptance_rate_spread_is_binomial"),  # the Monte Carlo draws, not a formula
    ("ex05", "covariance_is_a_covariance"),         # no Sigma with a negative variance passes
    ("ex05", "rejects_a_covariance_with_a_negative_variance"),   # nor an R or pose_cov with one
    ("ex06", "gate_is_inclusive"),                  # d2 <= gate
    ("ex07", "gate_is_inclusive"),
    ("ex08", "merge_closest_pair_first"),
    ("ex10", "mean_band_values"),                   # the chi-square band is two-sided
}


def _target(path: Path):
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", None) == "TARGET":
            return ast.literal_eval(node.value)
    return None


def test_every_convention_has_a_test_with_points_and_a_mutant():
    targets = {(p.name[:4], _target(p)) for p in MUTANTS.glob("ex[0-9][0-9]_*.py")}
    for ex_id, name in CONVENTIONS:
        tests = {t.name: t for t in EXERCISES[ex_id].tests}
        assert name in tests and tests[name].points >= 1, (ex_id, name)
        assert (ex_id, name) in targets, f"no mutant in tests/mutants targets {ex_id} {name}"


# --- ex04: the spread of the Monte Carlo --------------------------------------------------

def test_spread_test_false_alarm_rate_is_as_stated():
    """Binomial counts (what a correct Monte Carlo gives) fail at a rate <= 2 ALPHA."""
    p, n = ex04.SPREAD["p"], ex04.SPREAD["n"]
    k = len(ex04.SPREAD["seeds"])
    lo, hi, v_lo, v_hi = ex04.spread_bounds(k, n, p)
    rng = np.random.default_rng(20261216)
    trials = 400_000
    counts = rng.binomial(n, p, size=(trials, k)).astype(float)
    total = counts.sum(axis=1)
    s2 = counts.var(axis=1, ddof=1)
    fail_mean = np.mean((total < lo) | (total > hi))
    fail_var = np.mean((s2 < v_lo) | (s2 > v_hi))
    # Each check is meant to fail a correct answer once in 1/ALPHA = 10,000 runs.  The
    # binomial's discreteness and the normal approximation of s^2 make the true rate
    # differ a little; 3 ALPHA per check bounds it well above the sampling noise
    # (40 expected failures in 400,000, standard deviation about 6).
    assert fail_mean <= 3 * ex04.ALPHA, fail_mean
    assert fail_var <= 3 * ex04.ALPHA, fail_var
    assert fail_mean + fail_var > 0.0             # the bounds are not vacuous either


def test_spread_test_fails_closed_form_fakes():
    p, n = ex04.SPREAD["p"], ex04.SPREAD["n"]
    seeds = np.array(list(ex04.SPREAD["seeds"]))
    lo, hi, v_lo, v_hi = ex04.spread_bounds(len(seeds), n, p)
    for fake in (np.minimum(n, np.round(p * n) + seeds % 2),
                 np.full(len(seeds), round(p * n)),
                 np.round(p * n) + (seeds % 7) - 3):
        assert not (v_lo <= fake.var(ddof=1) <= v_hi), fake


# --- requires ------------------------------------------------------------------------------

def _tiny_exercise(values_pass: bool):
    ex = Exercise(id="ex99", notebook="ex99.ipynb", title="tiny", functions=("f",))

    @ex.test(points=2)
    def values(student):
        if not values_pass:
            raise Failure("f(1): expected 2, got 3")

    @ex.test(points=1, requires=("values",))
    def rejects_bad_input(student):
        pass

    return ex


def test_a_test_pays_only_with_the_tests_it_requires():
    ex = _tiny_exercise(values_pass=False)
    results = {r.name: r for r in run_tests(ex, LocalStudent({}))}
    r = results["rejects_bad_input"]
    assert not r.passed and r.score == 0 and "values" in r.message
    ex = _tiny_exercise(values_pass=True)
    assert sum(r.score for r in run_tests(ex, LocalStudent({}))) == 3
    # A required test that was not run counts as not passed.
    only = [t for t in ex.tests if t.name == "rejects_bad_input"]
    assert run_tests(ex, LocalStudent({}), tests=only)[0].score == 0


# --- feedback --------------------------------------------------------------------------------

def test_values_are_shown_as_plain_literals():
    assert show(np.array([3, 1, 7])) == "[3, 1, 7]"
    assert show(np.diag([0.15**2, 0.0])) == "[[0.0225, 0.0], [0.0, 0.0]]"
    assert show(np.deg2rad(2.0) ** 2) == "0.0012184697"
    assert show(1e-7) == "1e-07"
    assert show((np.int64(2), np.float32(0.5), None, "x")) == "(2, 0.5, None, 'x')"
    assert show([np.zeros(2), np.full((1, 2), np.nan), np.inf]) == "[[0.0, 0.0], [[nan, nan]], inf]"
    assert show(np.zeros((0, 2))) == "[]"

    class Hostile:
        def __repr__(self):
            raise RuntimeError("no")

    assert "Hostile" in show([Hostile()])
    assert "array(" not in show({"a": np.arange(3)})


def test_inputs_are_listed_one_per_line_when_long():
    text = _describe_inputs(dict(means=np.arange(40.0).reshape(20, 2), confidence=0.99))
    assert text.splitlines()[1:] == ["  inputs:", f"    means={show(np.arange(40.0).reshape(20, 2), 10)}",
                                     "    confidence=0.99"]
    assert _describe_inputs(dict(pose=[0, 0, 0.5])) == "\n  inputs: pose=[0, 0, 0.5]"


def test_a_repeated_failure_is_printed_once():
    message = "your code raised NameError: name 'np' is not defined\n  traceback ..."
    tests = [runner.TestResult(f"t{k}", 1.0, 0.0, False, message) for k in range(4)]
    tests.insert(2, runner.TestResult("other", 1.0, 0.0, False, "y: expected 1, got 2"))
    table = format_table(ExerciseResult("ex99", "tiny", tests=tests))
    assert table.count("NameError") == 1
    assert table.count("the same failure as t0 (above)") == 3
    assert "y: expected 1, got 2" in table


@pytest.mark.parametrize("mutant, needed", [
    ("ex06_R_missing_from_S.py", ("pose=", "z=", "means=", "covs=", "R=", "gate=")),
    ("ex06_strict_gate.py", ("pose=", "z=", "means=", "covs=", "R=", "gate=")),
    ("ex08_merge_first_compatible_counts_summed.py", ("means=", "covs=", "counts=", "confidence=")),
    # ex07: a world is given by the code that rebuilds it, or (small ones) by its arrays.
    ("ex07_counts_start_at_zero.py", (("world=w = lmlib.", "poses="),
                                      ("call=map_landmarks(", "measurements="))),
    ("ex07_strict_gate.py", ("poses=", "measurements=", "R=", "gate=", "sigma0=")),
    ("ex03_R_missing_from_S.py", ("mu=", "Sigma=", "pose=", "z=", "R=")),
    ("ex05_pose_term_subtracted.py", ("pose=", "z=", "R=")),      # pose_cov= when there is one
    ("ex10_band_one_sided.py", ("dof=", "confidence=")),
    ("ex10_residual_bearing_in_degrees.py", (("poses=", "data="), ("ids=", "call="))),
])
def test_failures_list_every_input_as_plain_numbers(mutant, needed):
    """Each failure a mutant causes names every argument of the failing call, without
    ``array(...)`` wrappers or numbers rounded to zero.  An entry of ``needed`` that is a
    tuple is satisfied by any one of its strings."""
    ex = EXERCISES[mutant[:4]]
    source = graded_source(ROOT / "solutions" / ex.notebook) + "\n\n" + (MUTANTS / mutant).read_text()
    _, results = run_exercise(ex, LocalStudent.from_source(source))
    messages = [m for m in results.values() if m]
    assert messages
    for m in messages:
        if m.startswith("the check itself passed"):
            continue                              # a requires= verdict: no call of its own
        assert "array(" not in m and "0., 0." not in m, m
        for name in needed:
            options = name if isinstance(name, tuple) else (name,)
            assert any(o in m for o in options), f"{mutant}: {name!r} missing from:\n{m}"


def test_hint_points_at_d2_when_S_is_wrong():
    """ex06 gate_boundary with R missing from S: the hint is about d^2, not the gate comparison."""
    ex = EXERCISES["ex06"]
    source = (graded_source(ROOT / "solutions" / ex.notebook) + "\n\n"
              + (MUTANTS / "ex06_R_missing_from_S.py").read_text())
    _, results = run_exercise(ex, LocalStudent.from_source(source))
    message = results["gate_boundary"]
    assert message.startswith("d2:") and "S = H Sigma H^T + R" in message, message
    assert "accept when d2 <= gate" not in message


def test_closed_form_monte_carlo_earns_none_of_the_monte_carlo_points():
    """The fake min(n, round(p n) + seed % 2) / n used to take all of ex04's Monte Carlo points;
    now every test of gate_acceptance_rate fails for it (they require the spread test)."""
    ex = EXERCISES["ex04"]
    source = (graded_source(ROOT / "solutions" / ex.notebook) + "\n\n"
              + (MUTANTS / "ex04_monte_carlo_closed_form.py").read_text())
    _, results = run_exercise(ex, LocalStudent.from_source(source))
    monte_carlo = [name for name in results if name.startswith("acceptance_rate")]
    assert len(monte_carlo) >= 5
    assert [name for name in monte_carlo if results[name] is None] == []


def test_hidden_test_requiring_an_unknown_test_is_reported(tmp_path):
    from lmgrade.exercises import load_hidden

    (tmp_path / "needs_unknown.py").write_text(
        "from lmgrade.exercises import EXERCISES\n"
        "@EXERCISES['ex01'].test(points=1, requires=('no_such_test',))\n"
        "def held_out_needs_unknown(student):\n"
        "    pass\n")
    before = list(EXERCISES["ex01"].tests)
    try:
        problems = load_hidden(tmp_path)
        assert any("no_such_test" in p for p in problems), problems
    finally:
        EXERCISES["ex01"].tests[:] = before      # leave the registry as the other tests expect


def test_merge_hint_names_a_wrong_difference_d2():
    """ex08: when the merge goes wrong because difference_d2 is wrong, the hint says so."""
    ex = EXERCISES["ex08"]
    source = (graded_source(ROOT / "solutions" / ex.notebook) + "\n\n"
              + (MUTANTS / "ex08_d2_one_covariance.py").read_text())
    _, results = run_exercise(ex, LocalStudent.from_source(source))
    merge = [m for name, m in results.items() if name.startswith("merge") and m
             and not m.startswith("the check itself passed")]
    assert merge and all("your difference_d2" in m for m in merge), merge


def test_terminal_check_names_a_helper_defined_in_an_ungraded_cell(tmp_path):
    """``python -m lmgrade check`` says, as the notebook's check cell does, that the graded
    cells use a name only another cell defines (here the ``numpy`` import of ex01)."""
    import json
    import os
    import subprocess
    import sys

    from lmgrade.local import CHECK_CELL_ENV
    from lmgrade.notebook import GRADED_LINE

    ex = EXERCISES["ex01"]
    nb = json.loads((ROOT / "solutions" / ex.notebook).read_text())
    number, cell = next((k + 1, c) for k, c in enumerate(nb["cells"])
                        if "".join(c["source"]) == f"{GRADED_LINE}\nimport numpy as np")
    cell["source"], cell["metadata"] = "import numpy as np", {}
    path = tmp_path / ex.notebook
    path.write_text(json.dumps(nb))
    note = f"! `np` is used in the graded cells but defined only in cell {number}, which is not graded"
    env = {k: v for k, v in os.environ.items() if k != CHECK_CELL_ENV}
    run = subprocess.run([sys.executable, "-m", "lmgrade", "check", str(path)], cwd=ROOT,
                         capture_output=True, text=True, timeout=300, env=env)
    assert run.returncode == 1 and note in run.stdout, run.stdout
    # Run by the check cell (which prints the remark itself), the grader does not repeat it.
    run = subprocess.run([sys.executable, "-m", "lmgrade", "check", str(path)], cwd=ROOT,
                         capture_output=True, text=True, timeout=300,
                         env=dict(env, **{CHECK_CELL_ENV: "1"}))
    assert note not in run.stdout, run.stdout


# --- inputs are never modified ----------------------------------------------------------------

def test_changed_argument_names_the_first_argument_changed():
    from lmgrade._calls import changed_argument

    def f(mu, Sigma, *, scale=None):
        mu += 1.0
        return mu

    args, kw = (np.array([4.0, np.nan]), np.eye(2)), {"scale": [1.0]}
    import copy
    before = copy.deepcopy((args, kw))
    f(*args, **kw)
    assert changed_argument(f, before[0], before[1], args, kw) == "mu"
    # NaN equals NaN, a list stays a list: an untouched call changes nothing.
    same = (np.array([np.nan, 1.0]), [np.zeros(2), {"a": (1, 2)}])
    assert changed_argument(lambda a, b: None, copy.deepcopy(same), {}, same, {}) is None

    def g(x, scale):
        scale.append(2.0)

    args = (np.zeros(1),)
    kw = {"scale": [1.0]}
    before = copy.deepcopy((args, kw))
    g(*args, **kw)
    assert changed_argument(g, before[0], before[1], args, kw) == "scale"


def test_a_function_that_changes_its_argument_fails_with_the_runners_hint():
    """The in-place mutant of ex03 loses every test that calls it, with the runner's own hint
    (not a value comparison: its returned values are right)."""
    ex = EXERCISES["ex03"]
    source = (graded_source(ROOT / "solutions" / ex.notebook) + "\n\n"
              + (MUTANTS / "ex03_in_place_mu_update.py").read_text())
    score, results = run_exercise(ex, LocalStudent.from_source(source))
    assert score == 0
    hint = ("hint: your function changed its argument `mu` in place; copy it first "
            "(mu = np.array(mu, dtype=float))")
    calling = [name for name, m in results.items() if not m.startswith("the check itself")]
    assert calling and all(hint in results[name] for name in calling)


# --- hints are specific to the test ----------------------------------------------------------

def test_the_bad_input_sentence_appears_only_on_bad_input_tests():
    from lmgrade.spec import BAD_INPUT

    for ex in EXERCISES.values():
        for t in ex.tests:
            assert (t.why == BAD_INPUT) == ("reject" in t.name), (ex.id, t.name)
    # ex08: merge_keeps_distinct_landmarks builds on merge_lesson_map but is not about bad input.
    ex = EXERCISES["ex08"]
    source = (graded_source(ROOT / "solutions" / ex.notebook) + "\n\n"
              + (MUTANTS / "ex08_d2_one_covariance.py").read_text())
    _, results = run_exercise(ex, LocalStudent.from_source(source))
    assert "rejecting bad input" not in results["merge_keeps_distinct_landmarks"]
    assert "merge_lesson_map" in results["merge_keeps_distinct_landmarks"]
    ex = EXERCISES["ex01"]
    source = (graded_source(ROOT / "solutions" / ex.notebook) + "\n\n"
              + (MUTANTS / "ex01_no_bearing_wrap.py").read_text())
    _, results = run_exercise(ex, LocalStudent.from_source(source))
    assert results["range_bearing_rejects_landmark_at_sensor"].endswith(BAD_INPUT)


# --- ex09: the stopping rule the notebook states is what the tests need -------------------

def _gauss_newton_iterations(pts, steps=None):
    """Gauss-Newton from Kasa's start (the notebook's recipe): (centre, radius, iterations),
    stopping at a step below 1e-12 m (at most 100) or after exactly ``steps``."""
    from lmgrade.exercises.ex09_features import _algebraic

    c, rho = _algebraic(pts)
    for k in range(steps or 100):
        diff = pts - c
        dist = np.linalg.norm(diff, axis=1)
        J = np.column_stack([-diff / dist[:, None], -np.ones(len(pts))])
        step = np.linalg.lstsq(J, -(dist - rho), rcond=None)[0]
        c, rho = c + step[:2], rho + step[2]
        if steps is None and np.max(np.abs(step)) < 1e-12:
            return c, rho, k + 1
    return c, rho, steps or 100


def test_ex09_stopping_rule_converges_on_the_tests_arcs_and_five_steps_do_not():
    """The notebook says: step below 1e-12 m, at most 100 iterations; the tests' arcs need 7 to
    40, and after 5 the worst centre is still 0.14 m off (the figures in its text)."""
    from lmgrade.exercises import ex09_features as ex09
    from lmgrade.spec import seeded

    rng = seeded("ex09.geometric")          # the arcs of minimises_the_geometric_distances
    iterations, five = [], []
    for _ in range(6):
        pts, _, _ = ex09._arc(rng, n=int(rng.integers(8, 16)), span=rng.uniform(0.8, 1.4),
                              noise=0.01)
        c_opt, rho_opt = ex09._geometric_optimum(pts)
        c, rho, n = _gauss_newton_iterations(pts)
        assert np.max(np.abs(np.r_[c - c_opt, rho - rho_opt])) < 1e-7
        iterations.append(n)
        c5, rho5, _ = _gauss_newton_iterations(pts, steps=5)
        five.append(np.max(np.abs(np.r_[c5 - c_opt, rho5 - rho_opt])))
    # Counts of a threshold crossing: a step more or less on another CPU is allowed.
    assert 6 <= min(iterations) <= 8 and 38 <= max(iterations) <= 42, iterations
    assert 0.1 < max(five) < 0.2, five
